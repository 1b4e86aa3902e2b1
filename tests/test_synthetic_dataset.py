"""SyntheticStreetDataset / SyntheticDataModule: sample layout, determinism, splits, variety, arguments."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf
from torch.utils.data import DataLoader

from selfsup_geo.data import SyntheticDataModule, SyntheticStreetDataset, SyntheticWorld

H, W = 64, 208
ROOT = Path(__file__).resolve().parents[1]


def small(split="train", n=4, **kwargs):
    return SyntheticStreetDataset(split, n, H, W, **{"sensor_effects": False, **kwargs})


def _views_rendered(dataset, index):
    """How many views ``dataset.render(index)`` asks of ``SyntheticWorld.render``."""
    renders = []
    original = SyntheticWorld.render

    def counting(self, *args, **kwargs):
        renders.append(1)
        return original(self, *args, **kwargs)

    SyntheticWorld.render = counting
    try:
        dataset.render(index)
    finally:
        SyntheticWorld.render = original
    return len(renders)


@pytest.fixture(scope="module")
def sample():
    return small(num_prev_frames=2)[1]


def test_sample_keys_shapes_dtypes(sample):
    expected = {
        "image": (3, H, W), "image_stereo": (3, H, W), "image_prev": (3, H, W), "image_prev_stereo": (3, H, W),
        "K": (3, 3), "T_stereo": (4, 4), "pose_gt": (4, 4), "depth_gt": (1, H, W), "normals_gt": (3, H, W),
        "depth_gt_prev": (1, H, W), "normals_gt_prev": (3, H, W),
        "image_prev_2": (3, H, W), "image_prev_2_stereo": (3, H, W), "pose_gt_2": (4, 4),
        "depth_gt_prev_2": (1, H, W), "normals_gt_prev_2": (3, H, W),
    }  # fmt: skip
    assert {k: tuple(v.shape) for k, v in sample.items()} == expected
    assert all(v.dtype == torch.float32 for v in sample.values())
    for k in ("image", "image_stereo", "image_prev", "image_prev_stereo"):
        assert 0.0 <= sample[k].min() and sample[k].max() <= 1.0


def test_camera_and_poses(sample):
    K = torch.tensor([[0.58 * W, 0, 0.5 * W], [0, 1.92 * H, 0.5 * H], [0, 0, 1]])
    torch.testing.assert_close(sample["K"], K)
    T_stereo = torch.eye(4)
    T_stereo[0, 3] = -0.54
    torch.testing.assert_close(sample["T_stereo"], T_stereo)
    for key, frames in (("pose_gt", 1), ("pose_gt_2", 2)):
        T = sample[key].double()
        R, t = T[:3, :3], T[:3, 3]
        torch.testing.assert_close(R @ R.T, torch.eye(3, dtype=torch.float64), atol=1e-5, rtol=0)
        assert torch.all(T[3] == torch.tensor([0.0, 0, 0, 1], dtype=torch.float64))
        # T_t_to_prev: the previous camera is behind, so points move forward (+z) by 0.5..1.5 m per frame.
        assert 0.5 * frames <= t[2] <= 1.5 * frames and t[:2].abs().max() < 0.2 * frames
        yaw = math.degrees(math.atan2(R[0, 2].item(), R[2, 2].item()))
        assert abs(yaw) < 3.0 * frames


def test_sky_has_no_ground_truth(sample):
    sky = sample["depth_gt"][0] == 0
    assert 0 < sky.float().mean() < 0.5
    assert torch.all(sample["normals_gt"][:, sky] == 0)
    norm = sample["normals_gt"].norm(dim=0)[~sky]
    torch.testing.assert_close(norm, torch.ones_like(norm), atol=1e-5, rtol=0)


def test_variety_slanted_surfaces_and_low_texture():
    """A default sample: a third of valid pixels on surfaces > 30 deg from fronto-parallel; > 10% low texture."""
    ds = SyntheticStreetDataset("train", 3, 128, 416, sensor_effects=False)
    for i in range(3):
        s = ds[i]
        valid = s["depth_gt"][0] > 0
        angle = torch.rad2deg(torch.acos((-s["normals_gt"][2]).clamp(-1, 1)))
        assert (angle[valid] > 30).float().mean() > 1 / 3
        img = s["image"]
        gx = (img[:, :-1, 1:] - img[:, :-1, :-1]).abs().mean(0)
        gy = (img[:, 1:, :-1] - img[:, :-1, :-1]).abs().mean(0)
        low = torch.sqrt(gx**2 + gy**2) < 0.005
        fraction = low[valid[:-1, :-1]].float().mean()
        assert 0.1 < fraction < 0.8  # uniform regions exist, yet most of the world is not blank


def test_same_sample_every_time():
    a, b = small()[2], small()[2]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_same_sample_in_another_process(tmp_path):
    out = tmp_path / "sample.pt"
    code = (
        "import torch; from selfsup_geo.data import SyntheticStreetDataset as D; "
        f"torch.save(D('val', 4, {H}, {W}, seed=3, augment=True)[3], {str(out)!r})"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=120)
    theirs = torch.load(out)
    ours = SyntheticStreetDataset("val", 4, H, W, seed=3, augment=True)[3]
    assert theirs.keys() == ours.keys() and all(torch.equal(theirs[k], ours[k]) for k in ours)


def test_same_batches_with_any_number_of_workers():
    ds = small(n=4, sensor_effects=True, augment=True)
    batches = [list(DataLoader(ds, batch_size=2, num_workers=n)) for n in (0, 2)]
    for a, b in zip(*batches):
        assert all(torch.equal(a[k], b[k]) for k in a)


def test_splits_never_share_scenes():
    keys = {split: {small(split, 50).scene_key(i) for i in range(50)} for split in ("train", "val", "test")}
    assert (
        not keys["train"] & keys["val"]
        and not keys["train"] & keys["test"]
        and not keys["val"] & keys["test"]
    )
    images = [small(split)[0]["image"] for split in ("train", "val", "test")]
    assert not torch.equal(images[0], images[1]) and not torch.equal(images[1], images[2])
    assert not torch.equal(small(seed=1)[0]["image"], images[0])


def test_frames_per_scene_makes_drives():
    ds = small(n=4, frames_per_scene=2)
    assert ds.scene_key(0) == ds.scene_key(1) != ds.scene_key(2)
    a, b = ds[0], ds[1]  # frames 0 and 1 of one drive: b's previous frame is a's current one
    near = (a["depth_gt"] > 0) & (a["depth_gt"] < 80)  # the far end of the generated stretch differs
    assert near.float().mean() > 0.5
    assert torch.equal(b["depth_gt_prev"][near], a["depth_gt"][near])
    assert torch.equal(b["image_prev"][near.expand(3, -1, -1)], a["image"][near.expand(3, -1, -1)])


def test_augmentation_and_sensor_effects_leave_ground_truth_alone():
    clean, noisy = small()[0], small(augment=True, sensor_effects=True)[0]
    for k in ("depth_gt", "normals_gt", "pose_gt", "K", "T_stereo"):
        assert torch.equal(clean[k], noisy[k])
    diff = (clean["image"] - noisy["image"]).abs().mean()
    assert 0 < diff < 0.15


def test_sensor_effects_are_mild():
    clean, noisy = small()[0], small(sensor_effects=True)[0]
    diff = noisy["image"] - clean["image"]
    assert 0.003 < diff.std() < 0.05


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"height": 0}, "height"),
        ({"width": -3}, "width"),
        ({"num_samples": 0}, "num_samples"),
        ({"split": "training"}, "split"),
        ({"noise_std": -0.1}, "noise_std"),
        ({"exposure_jitter": 1.5}, "exposure_jitter"),
        ({"num_prev_frames": 0}, "num_prev_frames"),
        ({"seed": -1}, "seed"),
        ({"prev_stereo": "no"}, "prev_stereo"),
        ({"prev_ground_truth": 1}, "prev_ground_truth"),
        ({"reference_only": None}, "reference_only"),
        ({"ground_truth": "yes"}, "ground_truth"),
        ({"ground_truth": False, "reference_only": True}, "ground_truth=True"),
    ],
)
def test_bad_arguments_name_the_argument(kwargs, name):
    args = {"split": "train", "num_samples": 2, "height": H, "width": W, **kwargs}
    with pytest.raises(ValueError, match=name):
        SyntheticStreetDataset(**args)


@pytest.mark.parametrize("option", ["moving_cars", "plain_share"])
@pytest.mark.parametrize("value", [-0.1, 1.5, "0.5", True, None, float("nan")])
def test_bad_share_options_name_the_key(option, value):
    """The world's two probabilities (moving cars, plain surfaces): the dataset and the world name the key and
    the value."""
    with pytest.raises(ValueError, match=option) as err:
        SyntheticStreetDataset("train", 2, H, W, **{option: value})
    assert repr(value) in str(err.value)
    with pytest.raises(ValueError, match=option):
        SyntheticWorld(0, **{option: value})


def test_index_out_of_range():
    with pytest.raises(IndexError, match="out of range"):
        small(n=2)[2]


def test_datamodule_loaders():
    dm = SyntheticDataModule(
        height=H, width=W, batch_size=2, num_workers=0, num_train=3, num_val=2, num_test=2
    )
    train = dm.train_dataloader()
    assert len(train) == 1 and train.drop_last and not dm.pin_memory  # CPU: nothing to pin for
    batch = next(iter(train))
    assert batch["image"].shape == (2, 3, H, W) and batch["K"].shape == (2, 3, 3)
    assert dm.train_set.augment and not dm.val_set.augment and not dm.test_set.augment
    val = list(dm.val_dataloader())
    assert torch.equal(val[0]["image"][0], dm.val_set[0]["image"])  # not shuffled
    assert SyntheticDataModule(num_workers=2).train_dataloader().persistent_workers
    with pytest.raises(ValueError, match="batch_size"):
        SyntheticDataModule(batch_size=0)
    with pytest.raises(ValueError, match="num_workers"):
        SyntheticDataModule(num_workers=-1)
    with pytest.raises(ValueError, match="num_val"):
        SyntheticDataModule(num_val=0)


def test_training_config_builds_the_datamodule():
    cfg = OmegaConf.load(ROOT / "conf" / "data" / "synthetic.yaml")
    dm = instantiate(cfg, num_workers=0)
    assert isinstance(dm, SyntheticDataModule)
    assert (dm.train_set.height, dm.train_set.width, dm.batch_size) == (128, 416, 4)
    assert dm.train_set.augment and dm.train_set.sensor_effects
    assert (
        len(dm.train_set) == cfg.num_train
        and len(dm.val_set) == cfg.num_val
        and len(dm.test_set) == cfg.num_test
    )
    assert np.isclose(dm.train_set.noise_std, cfg.noise_std)


@pytest.mark.parametrize("deliver_8bit", [False, True])
def test_without_prev_stereo_only_the_previous_right_images_are_missing(deliver_8bit):
    """prev_stereo=False leaves out image_prev_stereo and image_prev_{j}_stereo; every other tensor (the images at t
    and t-1 with their sensor noise and augmentation, the ground truth, the poses) is bit for bit the full sample's,
    and one view fewer per previous frame is rendered."""
    options = {"num_prev_frames": 2, "augment": True, "sensor_effects": True, "deliver_8bit": deliver_8bit}
    full, lean = small(**options), small(prev_stereo=False, **options)
    for i in range(2):
        a, b = full[i], lean[i]
        assert set(a) - set(b) == {"image_prev_stereo", "image_prev_2_stereo"} and set(b) <= set(a)
        for k, x in b.items():
            assert x.dtype == a[k].dtype and torch.equal(x, a[k]), k
    assert _views_rendered(lean, 0) == 4  # left and right at t, left at t-1 and t-2


def test_training_config_leaves_out_prev_stereo_and_a_term_that_needs_it_is_told_how(monkeypatch):
    """conf/data/synthetic.yaml renders no image_prev_stereo (no term of the paper reads it); a loss term that does
    gets a KeyError naming the key and the data option."""
    from selfsup_geo.config import compose
    from selfsup_geo.losses import CompositeLoss, LossTerm, TermOutput, register_term
    from selfsup_geo.losses.base import _REGISTRY

    monkeypatch.setattr("selfsup_geo.losses.base._REGISTRY", dict(_REGISTRY))  # the test's term stays the test's

    @register_term("test_prev_stereo_reader")
    class PrevStereo(LossTerm):
        def forward(self, *, image_prev, image_prev_stereo):
            return TermOutput((image_prev - image_prev_stereo).abs().mean())

    cfg = compose(["paths.output_dir=/tmp/unused", "data.height=32", "data.width=96", "data.cache_dir=null"])
    assert cfg.data.prev_stereo is False
    dm = instantiate(cfg.data)
    assert "image_prev_stereo" not in dm.train_set[0] and "image_prev" in dm.train_set[0]

    loss = CompositeLoss({"test_prev_stereo_reader": {"weight": 1.0}})
    with pytest.raises(KeyError, match=r"image_prev_stereo.*data\.prev_stereo=true"):
        loss({"image_prev": torch.zeros(1, 3, 4, 4)})


@pytest.mark.parametrize("deliver_8bit", [False, True])
def test_without_prev_ground_truth_only_the_previous_depth_and_normals_are_missing(deliver_8bit):
    """prev_ground_truth=False leaves out depth_gt_prev, normals_gt_prev and their _{j} twins; every other tensor (the
    images with their noise and augmentation, the truth at t, the poses) is bit for bit the full sample's."""
    options = {"num_prev_frames": 2, "augment": True, "sensor_effects": True, "deliver_8bit": deliver_8bit,
               "prev_stereo": False}
    full, lean = small(**options), small(prev_ground_truth=False, **options)
    for i in range(2):
        a, b = full[i], lean[i]
        assert set(a) - set(b) == {"depth_gt_prev", "normals_gt_prev", "depth_gt_prev_2", "normals_gt_prev_2"}
        assert set(b) <= set(a) and {"depth_gt", "normals_gt", "pose_gt", "pose_gt_2"} <= set(b)
        for k, x in b.items():
            assert x.dtype == a[k].dtype and torch.equal(x, a[k]), k
    assert set(lean._layout()) == set(lean.render(0))


def test_training_config_leaves_out_the_previous_truth_and_a_term_that_needs_it_is_told_how(monkeypatch):
    """conf/data/synthetic.yaml delivers no depth_gt_prev / normals_gt_prev (nothing in training reads them); a loss
    term that does gets a KeyError naming the key and the data option, in every split."""
    from selfsup_geo.config import compose
    from selfsup_geo.losses import CompositeLoss, LossTerm, TermOutput, register_term
    from selfsup_geo.losses.base import _REGISTRY

    monkeypatch.setattr("selfsup_geo.losses.base._REGISTRY", dict(_REGISTRY))

    @register_term("test_prev_truth_reader")
    class PrevTruth(LossTerm):
        def forward(self, *, inv_depth_prev, depth_gt_prev):
            return TermOutput((inv_depth_prev - 1 / depth_gt_prev.clamp(min=1)).abs().mean())

    cfg = compose(["paths.output_dir=/tmp/unused", "data.height=32", "data.width=96", "data.cache_dir=null"])
    assert cfg.data.prev_ground_truth is False
    dm = instantiate(cfg.data)
    for split in (dm.train_set, dm.val_set, dm.test_set):
        keys = set(split[0])
        assert not keys & {"depth_gt_prev", "normals_gt_prev"} and {"depth_gt", "normals_gt"} <= keys

    loss = CompositeLoss({"test_prev_truth_reader": {"weight": 1.0}})
    with pytest.raises(KeyError, match=r"depth_gt_prev.*data\.prev_ground_truth=true"):
        loss({"inv_depth_prev": torch.ones(1, 1, 4, 4)})


@pytest.mark.parametrize("deliver_8bit", [False, True])
def test_without_ground_truth_only_the_depth_and_normals_at_t_are_missing(deliver_8bit, tmp_path):
    """ground_truth=False leaves out depth_gt and normals_gt; every other tensor (the images with their noise and
    augmentation, the poses, the moving cars' keys) is bit for bit the full sample's, also through the render cache,
    whose entries are keyed apart."""
    options = {"augment": True, "sensor_effects": True, "deliver_8bit": deliver_8bit, "prev_stereo": False,
               "prev_ground_truth": False, "moving_cars": 0.5, "cache_dir": tmp_path}
    full, lean = small(**options), small(ground_truth=False, **options)
    assert full.cache_key != lean.cache_key
    for i in range(2):
        a = full[i]
        for b in (lean[i], lean[i]):  # rendered, then read back from the cache
            assert set(a) - set(b) == {"depth_gt", "normals_gt"} and set(b) <= set(a)
            for k, x in b.items():
                assert x.dtype == a[k].dtype and torch.equal(x, a[k]), k
    assert set(lean._layout()) == set(lean.render(0))
    saved = full.cache.path(0).stat().st_size - lean.cache.path(0).stat().st_size
    assert saved == pytest.approx(4 * 4 * H * W, rel=0.01)  # four float32 values a pixel, stored raw


class _Reads:
    """A model as the datamodule sees it: what its training step reads."""

    def __init__(self, training_inputs):
        self.training_inputs = training_inputs


@pytest.mark.parametrize("setting, inputs, expected", [
    ("auto", {"image", "image_stereo", "inv_depth", "K"}, False),
    ("auto", {"image", "inv_depth", "depth_gt"}, True),
    ("auto", {"image", "normals", "normals_gt"}, True),
    ("auto", None, True),  # a model that cannot tell
    (True, {"image"}, True),
    (False, {"depth_gt"}, False),
])
def test_the_training_split_has_the_truth_at_t_only_where_the_model_reads_it(setting, inputs, expected):
    dm = SyntheticDataModule(height=H, width=W, num_workers=0, num_train=2, num_val=1, num_test=1,
                             train_ground_truth=setting)
    assert dm.train_set.ground_truth is (setting is not False)  # without a trainer: the truth unless told not to
    dm.adapt_to_model(_Reads(inputs))
    assert dm.train_set.ground_truth is expected
    assert ("depth_gt" in dm.train_set[0]) is expected and "depth_gt" in dm.val_set[0] and "depth_gt" in dm.test_set[0]
    assert dm.train_set.augment and len(dm.train_set) == 2
    dm.adapt_to_model(object())  # no training_inputs: the truth, under auto
    assert dm.train_set.ground_truth is (setting is True or (setting == "auto"))
    with pytest.raises(ValueError, match="train_ground_truth"):
        SyntheticDataModule(train_ground_truth="yes")


def test_a_term_that_needs_the_truth_at_t_is_told_how():
    from selfsup_geo.losses import CompositeLoss

    loss = CompositeLoss({"supervised_depth": {"weight": 1.0}})
    with pytest.raises(KeyError, match=r"depth_gt.*data\.train_ground_truth=true"):
        loss({"inv_depth": torch.ones(1, 1, 4, 4)})


def test_the_module_says_what_its_training_step_reads():
    """SelfSupGeoModule.training_inputs: the loss's inputs, or None where a subclass adds losses of its own."""
    from selfsup_geo.config import compose
    from selfsup_geo.lightning import SelfSupGeoModule

    def model(loss, cls=SelfSupGeoModule):
        cfg = compose(["paths.output_dir=/tmp/unused", f"loss={loss}"])
        return instantiate(cfg.model, _target_=f"{cls.__module__}.{cls.__qualname__}", loss=instantiate(cfg.loss))

    assert not model("full").training_inputs & {"depth_gt", "normals_gt"}
    assert {"depth_gt", "normals_gt"} <= model("supervised").training_inputs
    assert model("full", _ExtraPrior).training_inputs is None


def test_sensor_noise_is_gaussian_with_its_std_keyed_and_independent_per_camera():
    """The noise is drawn as normal quantiles (``photometry.normal_quantiles``): a Gaussian of std noise_std (kurtosis 3),
    the same draw for the same (scene, frame, camera), independent between cameras and frames."""
    ds = small(sensor_effects=True, noise_std=0.02)
    grey = np.full((3, H, W), 0.5, np.float32)  # far from the clip at 0 and 1
    key = ds.scene_key(0)
    draws = [ds._sensor(grey, key, frame, cam) for frame, cam in ((0, 0), (0, 1), (-1, 0))]
    for x in draws:
        n = (x - x.mean()).astype(np.float64).ravel()
        assert abs(n.std() / 0.02 - 1) < 0.02
        assert abs((n**4).mean() / n.var() ** 2 - 3) < 0.15
        assert abs(x.mean() - 0.5) <= 0.5 * ds.exposure_jitter + 1e-3  # the gain, within its range
    for a, b in ((0, 1), (0, 2), (1, 2)):
        assert abs(np.corrcoef(draws[a].ravel(), draws[b].ravel())[0, 1]) < 0.03
    assert np.array_equal(ds._sensor(grey, key, 0, 0), draws[0])


@pytest.mark.parametrize("moving_cars", [0.0, 1.0])
def test_reference_only_delivers_the_scored_view_bit_for_bit_and_renders_one_view(moving_cars):
    """reference_only=True: the left image at t, its truth (and the moving-car keys), bit for bit the full sample's;
    one view rendered."""
    full, lean = small("test", moving_cars=moving_cars), small("test", moving_cars=moving_cars, reference_only=True)
    expected = {"image", "depth_gt", "normals_gt", "K", "T_stereo"} | (
        {"moving_mask", "moving_id", "scene_flow"} if moving_cars else set())
    for i in range(2):
        a, b = full[i], lean[i]
        assert set(b) == expected
        for k, x in b.items():
            assert x.dtype == a[k].dtype and torch.equal(x, a[k]), k
    assert _views_rendered(lean, 0) == 1


def test_training_config_scores_the_test_split_without_its_loss(tmp_path):
    """conf/data/synthetic.yaml: test_loss false, so the test split renders the scored view only and the test logs
    the metrics without test/loss; data.test_loss=true brings the loss back."""
    from selfsup_geo.config import compose

    cfg = compose(["paths.output_dir=/tmp/unused", "data.height=32", "data.width=96", "data.cache_dir=null"])
    assert cfg.data.test_loss is False
    dm = instantiate(cfg.data)
    assert "image_prev" not in dm.test_set[0] and "image_prev" in dm.val_set[0]
    with_loss = instantiate(compose(["paths.output_dir=/tmp/unused", "data.height=32", "data.width=96",
                                     "data.cache_dir=null", "data.test_loss=true"]).data)
    assert "image_prev" in with_loss.test_set[0]
    with pytest.raises(ValueError, match="test_loss"):
        SyntheticDataModule(test_loss="no")


from selfsup_geo.lightning import SelfSupGeoModule  # noqa: E402


class _ExtraPrior(SelfSupGeoModule):
    """A subclass adding a loss of its own (which might read anything in the batch)."""

    def extra_losses(self, inputs):
        return {"extra": inputs["inv_depth"].mean() * 0}
