"""KittiRawDataset / KittiDataModule on a KITTI-format fixture: the stereo pair and the previous frame warp onto the
reference with the sample's K and T_stereo (and fail with the sign flipped), for 'l' and 'r' lines and flipped
samples; depth_gt; errors naming split line and file; skipping bad files; the Hydra config; export_gt."""

import logging
import shutil

import cv2
import numpy as np
import pytest
import torch
from hydra.utils import instantiate

from selfsup_geo.config import compose
from selfsup_geo.data.kitti import (
    KittiDataModule,
    KittiFormatError,
    KittiRawDataset,
    collate_skip_bad,
    generate_depth_map,
    raw_image_path,
    velodyne_path,
    write_kitti_fixture,
)
from selfsup_geo.data.kitti.export_gt import export_gt_depths
from selfsup_geo.data.kitti.export_gt import main as export_main
from selfsup_geo.data.kitti.raw import _downsample_sparse
from selfsup_geo.geometry import inverse_warp, resize_intrinsics
from selfsup_geo.train import train

SIZE = (94, 310)  # fixture images
NET = (64, 192)  # network input


@pytest.fixture(scope="module")
def info(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti")
    yield write_kitti_fixture(root, drives=2, frames_per_drive=4, image_size=SIZE, odometry_frames=0,
                              stereo2015_images=0)  # fmt: skip
    shutil.rmtree(root, ignore_errors=True)


def _dataset(info, split="eigen_zhou_train", **kwargs):
    return KittiRawDataset(info.root, info.splits[split], *NET, **kwargs)


def _error(target, source, depth, T, K):
    """Mean photometric error of ``source`` warped onto ``target`` (3,H,W) where it lands and depth is known."""
    warped, valid = inverse_warp(source[None].double(), depth[None].double(), T[None].double(), K[None].double())
    mask = valid[0, 0] & (depth[0] > 0)
    return float((warped[0] - target.double()).abs().mean(0)[mask].mean())


def _index(dataset, side):
    return next(i for i, e in enumerate(dataset.entries) if e.side == side)


@pytest.mark.parametrize("side", ["l", "r"])
def test_stereo_and_previous_frame_warp_onto_the_reference(info, side):
    dataset = _dataset(info)
    i = _index(dataset, side)
    entry, sample = dataset.entries[i], dataset[i]
    ref = 2 if side == "l" else 3
    b = info.calibration.baseline
    assert {k: tuple(v.shape) for k, v in sample.items()} == {
        "image": (3, *NET), "image_stereo": (3, *NET), "image_prev": (3, *NET), "image_prev_stereo": (3, *NET),
        "K": (3, 3), "T_stereo": (4, 4)}  # fmt: skip
    # K: the date's P_rect intrinsics resized from S_rect to the network size; T_stereo from the P_rect offsets.
    K = resize_intrinsics(torch.from_numpy(info.calibration.K(ref))[None], SIZE, NET)[0].float()
    torch.testing.assert_close(sample["K"], K)
    T = torch.eye(4)
    T[0, 3] = -b if side == "l" else b
    torch.testing.assert_close(sample["T_stereo"], T)

    depth = torch.from_numpy(info.render(entry.folder, entry.frame, ref, NET).depth)[None]
    K, T_stereo = sample["K"], sample["T_stereo"]
    good = _error(sample["image"], sample["image_stereo"], depth, T_stereo, K)
    flipped = T_stereo.clone()
    flipped[0, 3] *= -1
    bad = _error(sample["image"], sample["image_stereo"], depth, flipped, K)
    assert good < 0.04 and bad > 2.5 * good, (good, bad)
    # t-1 with the true motion of the reference camera (T_t_to_prev), and with its inverse.
    T_prev = torch.from_numpy(info.pose_t_to_prev(entry.folder, entry.frame, ref))
    good = _error(sample["image"], sample["image_prev"], depth, T_prev, K)
    bad = _error(sample["image"], sample["image_prev"], depth, torch.linalg.inv(T_prev), K)
    assert good < 0.04 and bad > 2 * good, (good, bad)


def test_flip_is_geometrically_right(info):
    plain, flipping = _dataset(info), _dataset(info, flip=True)
    i = _index(plain, "l")
    reference = plain[i]
    for seed in range(20):  # find a seed that flips this sample
        torch.manual_seed(seed)
        sample = flipping[i]
        if torch.equal(sample["image"], reference["image"].flip(-1)):
            break
    else:
        pytest.fail("flip=True never mirrored the sample in 20 draws")
    W = NET[1]
    assert sample["K"][0, 2] == pytest.approx(W - 1 - reference["K"][0, 2].item())
    assert sample["T_stereo"][0, 3] == pytest.approx(-reference["T_stereo"][0, 3].item())
    entry = plain.entries[i]
    depth = torch.from_numpy(info.render(entry.folder, entry.frame, 2, NET).depth[:, ::-1].copy())[None]
    good = _error(sample["image"], sample["image_stereo"], depth, sample["T_stereo"], sample["K"])
    bad = _error(sample["image"], sample["image_stereo"], depth, reference["T_stereo"], sample["K"])
    assert good < 0.04 and bad > 2.5 * good, (good, bad)


def test_photometric_jitter_is_one_colour_map_per_sample(info):
    plain, jittered = _dataset(info)[0], _dataset(info, augment=True)[0]
    x = plain["image"].reshape(3, -1).T.double()
    y = jittered["image"].reshape(3, -1).T.double()
    inside = ((y > 0.01) & (y < 0.99)).all(1)
    A, *_ = torch.linalg.lstsq(torch.cat([x[inside], torch.ones(int(inside.sum()), 1, dtype=x.dtype)], 1), y[inside])
    assert not torch.allclose(x, y, atol=0.01)  # it did change the colours
    for key in ("image_stereo", "image_prev", "image_prev_stereo"):
        xs = plain[key].reshape(3, -1).T.double()
        ys = jittered[key].reshape(3, -1).T.double()
        predicted = torch.cat([xs, torch.ones(len(xs), 1, dtype=xs.dtype)], 1) @ A
        assert torch.allclose(predicted.clamp(0, 1), ys, atol=2e-4), key


def test_depth_gt_from_the_velodyne(info):
    dataset = _dataset(info, "eigen_zhou_val", load_depth_gt=True)
    entry, sample = dataset.entries[0], dataset[0]
    depth_gt = sample["depth_gt"][0].numpy()
    valid = depth_gt > 0
    assert depth_gt.shape == NET and 0.05 < valid.mean() < 0.9
    # It is the Eigen ground truth (full size, velodyne x) carried to the network size ...
    full = generate_depth_map(info.root / info.date, velodyne_path(info.root, entry.folder, entry.frame))
    np.testing.assert_array_equal(depth_gt, _downsample_sparse(full, NET))
    # ... so ~0.27 m (the LiDAR sits behind the camera; +-0.1 m with the beam's direction) more than the camera
    # z-depth rendered there, up to the full-size pixel shift of monodepth2's rounding (2/3 px here).
    rendered = info.render(entry.folder, entry.frame, 2, NET).depth
    ok = valid & (rendered > 0)
    rel = np.abs(depth_gt[ok] - (rendered[ok] + 0.27)) / rendered[ok]
    assert np.median(rel) < 0.03 and np.mean(rel < 0.1) > 0.85


def test_downsample_sparse_keeps_the_nearest_point_per_network_pixel():
    full = np.zeros((4, 6), np.float32)
    full[0, 0], full[1, 1] = 5.0, 3.0  # both in network pixel (0, 0) of a 2x3 grid: the nearest stays
    full[3, 5] = 7.0  # -> (1, 2)
    full[2, 3] = 9.0  # (2 + 1/2) / 2 = 1.25 -> row 1, (3 + 1/2) / 2 = 1.75 -> column 1
    out = _downsample_sparse(full, (2, 3))
    np.testing.assert_array_equal(out, [[3.0, 0.0, 0.0], [0.0, 9.0, 7.0]])


def test_errors_name_the_split_line_and_file(info, tmp_path):
    folder = info.drives[0]
    with pytest.raises(KittiFormatError, match=r"nowhere: KITTI raw-data root not found"):
        KittiRawDataset(tmp_path / "nowhere", info.splits["eigen_test"])
    empty = tmp_path / "empty.txt"
    empty.write_text("")
    with pytest.raises(KittiFormatError, match=r"empty.txt: split file is empty"):
        KittiRawDataset(info.root, empty)
    no_calib = tmp_path / "no_calib.txt"
    no_calib.write_text(f"{folder} 1 l\n2011_09_29/2011_09_29_drive_0004_sync 3 l\n")
    with pytest.raises(KittiFormatError, match=r"2011_09_29: calibration folder not found .*needed by .*no_calib.txt:2"):
        KittiRawDataset(info.root, no_calib)
    missing = tmp_path / "missing.txt"
    missing.write_text(f"{folder} 1 l\n{folder} 0000000099 l\n{folder} 0 l\n")
    dataset = KittiRawDataset(info.root, missing, *NET)  # files are checked lazily
    dataset[0]
    with pytest.raises(KittiFormatError, match=r"missing.txt:2 .*image_02/data/0000000099.png: frame not found"):
        dataset[1]
    with pytest.raises(KittiFormatError, match=r"missing.txt:3 .*frame 0 has no previous frame"):
        dataset[2]


def test_wrong_size_and_corrupt_files_error_or_skip(info, tmp_path, caplog):
    root = tmp_path / "copy"
    shutil.copytree(info.root, root)
    folder, other = info.drives
    wrong = raw_image_path(root, folder, 3, 3)  # image_stereo of line "3 l"
    cv2.imwrite(str(wrong), np.zeros((90, 300, 3), np.uint8))
    corrupt = raw_image_path(root, folder, 1, 2)  # image_prev of line "2 l"
    corrupt.write_bytes(corrupt.read_bytes()[:200])
    split = tmp_path / "split.txt"
    split.write_text(f"{folder} 2 l\n{folder} 3 l\n{other} 2 l\n")
    strict = KittiRawDataset(root, split, *NET)
    with pytest.raises(KittiFormatError, match=r"split.txt:1 .*image_02/data/0000000001.png: image is truncated"):
        strict[0]
    with pytest.raises(KittiFormatError, match=r"split.txt:2 .*image_03/data/0000000003.png: image is 90x300 "
                                               r"\(HxW\), expected 94x310 from S_rect_02 of .*calib_cam_to_cam.txt"):
        strict[1]

    lenient = KittiRawDataset(root, split, *NET, on_bad_file="skip")
    with caplog.at_level(logging.WARNING, logger="selfsup_geo.data.kitti.raw"):
        samples = [lenient[i] for i in range(3)]
    assert samples[0] is None and samples[1] is None and samples[2] is not None
    assert "0000000001.png: image is truncated" in caplog.text and "0000000003.png: image is 90x300" in caplog.text
    batch = collate_skip_bad(samples)
    assert batch["image"].shape == (1, 3, *NET) and int(batch["skipped"]) == 2
    assert collate_skip_bad([None, None]) is None

    # Training keeps its batch size (DDP: every rank must take every step): each bad line gives the next good one.
    replacing = KittiRawDataset(root, split, *NET, on_bad_file="replace")
    samples = [replacing[i] for i in range(3)]
    assert [int(s["skipped"]) for s in samples] == [1, 1, 0]
    assert all(torch.equal(s["image"], samples[2]["image"]) for s in samples)
    batch = collate_skip_bad(samples)
    assert batch["image"].shape == (3, 3, *NET) and int(batch["skipped"]) == 2 and batch["skipped"].dim() == 0
    all_bad = tmp_path / "all_bad.txt"
    all_bad.write_text(f"{folder} 2 l\n{folder} 3 l\n")
    with pytest.raises(KittiFormatError, match=r"all_bad.txt: none of its 2 lines loads"):
        KittiRawDataset(root, all_bad, *NET, on_bad_file="replace")[1]


def test_datamodule_batches_and_hydra_config(info):
    cfg = compose([f"paths.output_dir={info.root}/out", "data=kitti_eigen", f"data.root={info.root}",
                   f"data.height={NET[0]}", f"data.width={NET[1]}", "data.batch_size=2", "data.num_workers=0"])  # fmt: skip
    datamodule = instantiate(cfg.data)
    assert isinstance(datamodule, KittiDataModule)
    assert datamodule.train_set.split_file == info.splits["eigen_zhou_train"]
    train_batch = next(iter(datamodule.train_dataloader()))
    # the config loads no other camera at t-1 (no term reads it); the dataset's own default does, and equals it
    assert train_batch["image_prev"].shape == (2, 3, *NET) and int(train_batch["skipped"]) == 0
    assert "image_prev_stereo" not in train_batch
    lean = datamodule.train_set
    full = KittiRawDataset(info.root, lean.split_file, *NET)
    a, b = full[0], KittiRawDataset(info.root, lean.split_file, *NET, prev_stereo=False)[0]
    assert set(a) - set(b) == {"image_prev_stereo"} and all(torch.equal(v, a[k]) for k, v in b.items())
    val_batch = next(iter(datamodule.val_dataloader()))
    assert {"image_stereo", "image_prev", "depth_gt"} <= set(val_batch)
    test_batch = next(iter(datamodule.test_dataloader()))
    assert {"image", "K", "T_stereo", "depth_gt"} <= set(test_batch) and "image_stereo" not in test_batch
    with pytest.raises(Exception, match="root"):
        instantiate(compose(["data=kitti_eigen"]).data)  # root: ??? must be set


class _Reads:
    def __init__(self, training_inputs):
        self.training_inputs = training_inputs


def test_the_training_split_loads_the_velodyne_depth_only_for_a_model_that_reads_it(info):
    cfg = compose([f"paths.output_dir={info.root}/out", "data=kitti_eigen", f"data.root={info.root}",
                   f"data.height={NET[0]}", f"data.width={NET[1]}", "data.batch_size=2", "data.num_workers=0",
                   "data.flip=false"])  # fmt: skip
    assert cfg.data.train_ground_truth == "auto"
    dm = instantiate(cfg.data)
    assert "depth_gt" not in dm.train_set[0]  # without a trainer: as before, no scan decoded
    for inputs in ({"image", "inv_depth"}, None):
        dm.adapt_to_model(_Reads(inputs))
        assert "depth_gt" not in dm.train_set[0]
    dm.adapt_to_model(_Reads({"image", "inv_depth", "depth_gt"}))
    sample = dm.train_set[0]
    assert sample["depth_gt"].shape == (1, *NET) and (sample["depth_gt"] > 0).any()
    assert dm.train_set.split_file == info.splits["eigen_zhou_train"] and dm.train_set.augment
    reference = KittiRawDataset(info.root, dm.train_set.split_file, *NET, load_depth_gt=True, prev_stereo=False)[0]
    assert torch.equal(sample["depth_gt"], reference["depth_gt"])
    fixed = instantiate(cfg.data, train_ground_truth=True)
    assert "depth_gt" in fixed.train_set[0]
    with pytest.raises(Exception, match="train_ground_truth must be true, false or auto, got 'sometimes'"):
        instantiate(cfg.data, train_ground_truth="sometimes")  # hydra wraps the ValueError


@pytest.mark.slow
def test_a_short_training_on_kitti_logs_depth_metrics(info, tmp_path):
    overrides = [f"paths.output_dir={tmp_path}", "data=kitti_eigen", f"data.root={info.root}",
                 "data.height=32", "data.width=96", "data.batch_size=2", "data.num_workers=0",
                 "callbacks.progress_bar=null", "callbacks.model_summary=null", "++callbacks.visualization=null",
                 "logger=none",
                 "trainer.max_steps=2", "trainer.val_check_interval=2", "test=false", "validate_untrained=false"]  # fmt: skip
    metrics = train(compose(overrides))
    assert np.isfinite(metrics["val/abs_rel"]) and (tmp_path / "checkpoints" / "last.ckpt").is_file()


def test_export_gt_round_trips_through_np_load(info, tmp_path, capsys):
    split, out = info.splits["eigen_test"], tmp_path / "gt_depths.npz"
    maps = export_gt_depths(info.root, split, out, progress=False)
    data = np.load(out, allow_pickle=True)["data"]
    assert data.dtype == object and len(data) == len(maps) == 3
    for (folder, frame), depth in zip([(info.drives[-1], f) for f in (1, 2, 3)], data):
        assert depth.shape == SIZE and depth.dtype == np.float32
        np.testing.assert_array_equal(depth, generate_depth_map(info.root / info.date, velodyne_path(info.root, folder, frame)))
    assert export_main(["--root", str(info.root), "--split", str(split), "--out", str(out), "--no-progress"]) == 0
    assert export_main(["--root", str(tmp_path / "none"), "--split", str(split), "--out", str(out)]) == 2
    assert "none: KITTI raw-data root not found" in capsys.readouterr().err


def test_resize_image_averages_when_shrinking_and_interpolates_when_growing():
    import numpy as np

    from selfsup_geo.data.kitti.io import resize_image

    checker = (np.indices((8, 12)).sum(0) % 2).astype(np.float32)[..., None].repeat(3, 2)
    small = resize_image(checker, (4, 6))
    assert small.shape == (4, 6, 3) and np.allclose(small, 0.5)  # INTER_AREA: the mean of each 2x2 block
    ramp = np.arange(6, dtype=np.float32)[None, :, None].repeat(4, 0).repeat(3, 2)
    big = resize_image(ramp, (8, 12))
    assert np.allclose(big[:, 1:-1, 0], (np.arange(1, 11) + 0.5) / 2 - 0.5)  # INTER_LINEAR, half-pixel centres
    assert resize_image(checker, (8, 12)) is checker
