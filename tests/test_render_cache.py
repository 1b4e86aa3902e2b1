"""Render cache of the synthetic world: cached == fresh, hits do not render, keys, concurrent writers, corrupt
entries, stale code versions, the data config and DataLoader workers."""

import multiprocessing
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from selfsup_geo.data import SyntheticDataModule, SyntheticStreetDataset
from selfsup_geo.data.synthetic import dataset as dataset_module
from selfsup_geo.data.synthetic.cache import PACKAGE_DIR, RenderCache, RenderCacheWarning, code_version
from selfsup_geo.data.synthetic.world import SyntheticWorld

H, W = 32, 96
ROOT = Path(__file__).resolve().parents[1]


def make(cache_dir=None, split="train", n=3, **kwargs):
    return SyntheticStreetDataset(split, n, H, W, cache_dir=cache_dir, **kwargs)


def assert_same(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k, x in a.items():
        assert x.dtype == b[k].dtype and x.shape == b[k].shape, k
        assert torch.equal(x, b[k]), k


def _no_render(*args, **kwargs):
    raise AssertionError("rendered although the sample is in the cache")


@pytest.mark.parametrize(
    "options",
    [
        {"augment": True},  # the training split's defaults: augmentation and sensor effects
        {"augment": True, "cache_codec": "compressed"},
        {"sensor_effects": False},
        {"frames_per_scene": 2, "num_prev_frames": 2, "augment": True},
        {"num_prev_frames": 2, "augment": True, "prev_stereo": False},
        {"num_prev_frames": 2, "augment": True, "prev_stereo": False, "prev_ground_truth": False},  # training's
        {"prev_ground_truth": False, "cache_codec": "compressed"},
        {"reference_only": True, "moving_cars": 1.0},
    ],
)
def test_cached_sample_equals_fresh_render(tmp_path, options):
    """Every tensor, normals and depth included, is bit for bit the fresh render's: on the miss and on the hit."""
    fresh, cached = make(**options), make(tmp_path, **options)
    for i in range(len(fresh)):
        expected = fresh[i]
        assert_same(cached[i], expected)  # miss: rendered and stored
        assert cached.cache.path(i).is_file()
        assert_same(cached[i], expected)  # hit: decoded from the file
        assert_same(make(tmp_path, **options)[i], expected)  # another dataset object, the same entry


def test_images_are_8_bit_with_or_without_cache(tmp_path):
    for ds in (make(), make(tmp_path), make(tmp_path)):
        s = ds[0]
        for k in ("image", "image_stereo", "image_prev", "image_prev_stereo"):
            assert torch.equal(torch.round(s[k] * 255) / 255, s[k])


def test_hit_does_not_render(tmp_path, monkeypatch):
    ds = make(tmp_path)
    first = [ds[i] for i in range(len(ds))]
    monkeypatch.setattr(SyntheticStreetDataset, "render", _no_render)
    monkeypatch.setattr(SyntheticWorld, "render", _no_render)
    monkeypatch.setattr(SyntheticWorld, "__init__", _no_render)
    for i, expected in enumerate(first):
        assert_same(ds[i], expected)
        assert_same(make(tmp_path)[i], expected)
    with pytest.raises(AssertionError, match="rendered although"):
        make(tmp_path / "elsewhere")[0]  # the patch is live: a miss would render


VARIANTS = {
    "height": {"height": H + 8},
    "width": {"width": W + 8},
    "seed": {"seed": 1},
    "split": {"split": "val"},
    "frames_per_scene": {"frames_per_scene": 2},
    "num_prev_frames": {"num_prev_frames": 2},
    "sensor_effects": {"sensor_effects": False},
    "noise_std": {"noise_std": 0.02},
    "exposure_jitter": {"exposure_jitter": 0.1},
    "prev_stereo": {"prev_stereo": False},
    "prev_ground_truth": {"prev_ground_truth": False},
    "reference_only": {"reference_only": True},
}


def test_key_changes_with_every_option_that_changes_a_stored_sample(tmp_path):
    def key(**kwargs):
        args = {"split": "train", "num_samples": 3, "height": H, "width": W, **kwargs}
        return SyntheticStreetDataset(**args).cache_key

    base = key()
    keys = {name: key(**kwargs) for name, kwargs in VARIANTS.items()}
    assert base not in keys.values() and len(set(keys.values())) == len(keys), keys
    assert key() == base  # deterministic
    # Neither changes a stored entry: sample i does not depend on the length, and augmentation is applied after
    # the cache (so augmented and plain datasets share entries, and both still equal their fresh renders).
    assert key(num_samples=50) == key(augment=True) == base


def test_codecs_have_their_own_entries_and_raw_ones_are_checked(tmp_path):
    """The raw codec (the default): the fresh render's tensors on miss and hit, its own key directory beside the
    compressed one's, larger files, CRC-checked (a flipped byte is re-rendered), and a bad codec named."""
    fresh, raw = make(augment=True), make(tmp_path, augment=True)
    compressed = make(tmp_path, cache_codec="compressed")
    assert raw.cache_codec == raw.cache.codec == "raw" and compressed.cache.codec == "compressed"
    assert raw.cache_key != compressed.cache_key
    for i in range(2):
        assert_same(raw[i], fresh[i])
        assert_same(raw[i], fresh[i])  # the hit
        compressed[i]
    with zipfile.ZipFile(raw.cache.path(0)) as archive:
        assert {info.compress_type for info in archive.infolist()} == {zipfile.ZIP_STORED}
    assert raw.cache.path(0).stat().st_size > 2 * compressed.cache.path(0).stat().st_size
    _flip_a_byte(raw.cache.path(1))
    with pytest.warns(RenderCacheWarning, match=re.escape(str(raw.cache.path(1)))):
        assert_same(raw[1], fresh[1])
    assert_same(raw[1], fresh[1])
    with pytest.raises(ValueError, match="codec.*'lz4'"):
        make(tmp_path, cache_codec="lz4")


def test_augmentation_is_applied_after_the_cache(tmp_path):
    plain, augmented = make(tmp_path), make(tmp_path, augment=True)
    assert plain.cache.directory == augmented.cache.directory
    p = plain[0]  # fills the entry
    a = augmented[0]  # a hit, augmented on read
    assert_same(a, make(augment=True)[0])
    assert not torch.equal(a["image"], p["image"])
    for k in ("depth_gt", "normals_gt", "pose_gt"):
        assert torch.equal(a[k], p[k])


def test_stale_code_version_changes_the_key(tmp_path, monkeypatch):
    copy = tmp_path / "synthetic"
    shutil.copytree(PACKAGE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    version = code_version(copy)
    assert version == code_version(PACKAGE_DIR)  # a hash of the sources, not of their location
    (copy / "preview.py").write_text((copy / "preview.py").read_text() + "\n# not part of a sample\n")
    assert code_version(copy) == version
    (copy / "cache.py").write_text((copy / "cache.py").read_text() + "\n# stores samples, does not make them\n")
    assert code_version(copy) == version
    (copy / "textures.py").write_text((copy / "textures.py").read_text() + "\n# an edit of the renderer\n")
    edited = code_version(copy)
    assert edited != version
    (copy / "new_module.py").write_text("X = 1\n")
    assert code_version(copy) not in (version, edited)
    assert code_version(copy, extra=["numpy 0"]) != code_version(copy)

    old = make(tmp_path / "cache")
    expected = old[0]
    monkeypatch.setattr(dataset_module, "CODE_VERSION", "0" * 64)
    new = make(tmp_path / "cache")
    assert new.cache_key != old.cache_key and new.cache.directory != old.cache.directory
    assert not new.cache.path(0).exists()  # the old entry is never read under the new code
    assert_same(new[0], expected)  # (the patched "version" renders the same, of course)
    assert new.cache.path(0).is_file() and old.cache.path(0).is_file()


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _empty(path: Path) -> None:
    path.write_bytes(b"")


def _garbage(path: Path) -> None:
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())


def _flip_a_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF  # inside a member: the ZIP CRC-32 catches it
    path.write_bytes(bytes(data))


def _wrong_shapes(path: Path) -> None:
    """A well-formed entry of the same key with other shapes (e.g. written by a buggy version)."""
    layout = {"image": ((H, W // 2, 3), "uint8"), "depth_gt": ((1, H, W // 2), "float32")}
    key = path.parent.name
    RenderCache(path.parent.parent, key, layout).store(
        int(path.stem), {"image": np.zeros((H, W // 2, 3), np.uint8), "depth_gt": np.ones((1, H, W // 2), np.float32)}
    )


def _missing_member(path: Path) -> None:
    with zipfile.ZipFile(path) as src:
        members = {name: src.read(name) for name in src.namelist() if name != "normals_gt_prev"}
    with zipfile.ZipFile(path, "w") as dst:
        for name, data in members.items():
            dst.writestr(name, data)


@pytest.mark.parametrize("corrupt", [_truncate, _empty, _garbage, _flip_a_byte, _wrong_shapes, _missing_member])
def test_corrupt_entry_is_rerendered_and_rewritten(tmp_path, corrupt):
    ds = make(tmp_path)
    expected = make()[1]
    ds[1]
    path = ds.cache.path(1)
    corrupt(path)
    with pytest.warns(RenderCacheWarning, match=re.escape(str(path))):
        got = ds[1]
    assert_same(got, expected)
    ds.cache.load(1)  # rewritten: loads cleanly now
    assert_same(ds[1], expected)


def _fill(cache_dir: str, order: list[int], rounds: int, expected: dict) -> None:
    """A sweep job: read the dataset (renders and writes on misses), then hammer the same entries."""
    ds = make(cache_dir, n=4)
    for i in order:
        ds[i]
    for _ in range(rounds):
        for i in order:
            ds.cache.store(i, expected[i])
            got = ds.cache.load(i)  # raises on a torn file
            assert all(np.array_equal(got[k], expected[i][k]) for k in expected[i])


def test_concurrent_writers(tmp_path):
    fresh = make(n=4)
    expected = {i: fresh.render(i) for i in range(4)}
    ctx = multiprocessing.get_context("fork")
    orders = [[0, 1, 2, 3], [3, 2, 1, 0], [1, 3, 0, 2], [2, 0, 3, 1]]
    procs = [ctx.Process(target=_fill, args=(str(tmp_path), order, 15, expected)) for order in orders]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=240)
    assert [p.exitcode for p in procs] == [0] * len(procs)
    ds = make(tmp_path, n=4)
    for i in range(4):
        assert_same(ds[i], fresh[i])
    files = sorted(p.name for p in ds.cache.directory.iterdir())
    assert files == ["0000000.zip", "0000001.zip", "0000002.zip", "0000003.zip", "key.json"]
    assert not list(tmp_path.rglob("*.tmp"))


def test_unwritable_cache_warns_once_and_goes_on(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    ds = make(blocker / "cache")
    with pytest.warns(RenderCacheWarning, match="cannot write") as record:
        samples = [ds[i] for i in range(len(ds))]
    assert len([w for w in record if issubclass(w.category, RenderCacheWarning)]) == 1
    fresh = make()
    for i, s in enumerate(samples):
        assert_same(s, fresh[i])


def test_cache_dir_argument(tmp_path, monkeypatch):
    assert make().cache is None and make("").cache is None
    monkeypatch.chdir(tmp_path)
    ds = make("relative")
    assert ds.cache_dir == tmp_path / "relative"  # absolute: workers or a later chdir do not move it
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert make("~/c").cache_dir == tmp_path / "home" / "c"
    with pytest.raises(ValueError, match="cache_dir"):
        make(3)
    assert not (tmp_path / "relative").exists()  # nothing is written until a sample is read


def test_config_turns_the_cache_on(tmp_path, monkeypatch):
    cfg = OmegaConf.load(ROOT / "conf" / "data" / "synthetic.yaml")
    monkeypatch.setenv("SELFSUP_GEO_CACHE", str(tmp_path))
    dm = instantiate(cfg, num_workers=0)
    for ds in (dm.train_set, dm.val_set, dm.test_set):
        assert ds.cache is not None and ds.cache.directory.parent == tmp_path
    assert instantiate(cfg, num_workers=0, cache_dir=None).train_set.cache is None
    monkeypatch.setenv("SELFSUP_GEO_CACHE", "")
    assert instantiate(cfg, num_workers=0).train_set.cache is None
    monkeypatch.delenv("SELFSUP_GEO_CACHE")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    default = instantiate(cfg, num_workers=0).train_set.cache.directory.parent
    assert default == tmp_path / "home" / ".cache" / "selfsup_geo" / "render"
    assert not default.exists()


def test_persistent_workers_fill_and_read_the_cache(tmp_path):
    """Two persistent DataLoader workers: epoch 1 renders and writes, epoch 2 reads; the same batches as without."""
    kwargs = {"height": H, "width": W, "batch_size": 2, "num_train": 4, "num_val": 2, "num_test": 2}
    # Two epochs of the same loader without the cache (the shuffled order differs between epochs, and with workers
    # the loader draws their seed from the generator first, so the order also depends on num_workers > 0).
    plain_loader = SyntheticDataModule(num_workers=2, **kwargs).train_dataloader()
    plain = [list(plain_loader) for _ in range(2)]
    dm = SyntheticDataModule(num_workers=2, cache_dir=tmp_path, **kwargs)
    loader = dm.train_dataloader()
    assert loader.persistent_workers
    for expected in plain:
        for a, b in zip(loader, expected, strict=True):
            assert_same(a, b)
        assert len(list(dm.train_set.cache.directory.glob("*.zip"))) == 4
    assert not list(tmp_path.rglob("*.tmp"))


def test_cache_admin_prunes_only_stale_key_directories(tmp_path, capsys):
    import json

    from selfsup_geo.data.cache_admin import key_directories, main, prune_stale
    from selfsup_geo.data.synthetic.cache import FORMAT_VERSION
    from selfsup_geo.data.synthetic.dataset import CODE_VERSION

    def make(name, meta):
        d = tmp_path / name
        d.mkdir()
        (d / "0000000.zip").write_bytes(b"x" * 100)
        if meta is not None:
            (d / "key.json").write_text(json.dumps(meta))
        return d

    current = make("train-8x8-aaa", {"code_version": CODE_VERSION, "format": FORMAT_VERSION})
    old_code = make("train-8x8-bbb", {"code_version": "0" * 64, "format": FORMAT_VERSION})
    old_format = make("train-8x8-ccc", {"code_version": CODE_VERSION, "format": FORMAT_VERSION + 1})
    unknown = make("train-8x8-ddd", None)
    status = {d.path.name: d.status for d in key_directories(tmp_path, CODE_VERSION, FORMAT_VERSION)}
    assert status == {"train-8x8-aaa": "current", "train-8x8-bbb": "stale", "train-8x8-ccc": "stale",
                      "train-8x8-ddd": "unknown"}
    assert len(prune_stale(tmp_path, CODE_VERSION, FORMAT_VERSION, dry_run=True)) == 2 and old_code.exists()
    assert main(["--root", str(tmp_path), "--prune"]) == 0
    assert "2 stale directories, freed" in capsys.readouterr().out
    assert current.exists() and unknown.exists() and not old_code.exists() and not old_format.exists()
