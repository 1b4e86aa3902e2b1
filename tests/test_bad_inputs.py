"""The bad-input catalogue (docs/reliability.md): each bad input fails early, with a message that names the file,
key or value and what was expected; ``python -m selfsup_geo.train`` prints it as one line and exits non-zero."""

import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from selfsup_geo.checkpoint import CheckpointError, load_module
from selfsup_geo.config import compose
from selfsup_geo.data.kitti import KittiFormatError, write_kitti_fixture
from selfsup_geo.losses import LossConfigError
from selfsup_geo.train import ConfigError, run, train

REPO = Path(__file__).resolve().parents[1]
DRIVE = "2011_09_26/2011_09_26_drive_0001_sync"
QUIET = ["callbacks.progress_bar=null", "callbacks.model_summary=null", "callbacks.model_checkpoint=null",
         "logger=none", "test=false", "validate_untrained=false", "trainer.val_check_interval=1000",
         "trainer.num_sanity_val_steps=0", "+trainer.enable_progress_bar=false", "trainer.max_steps=1",
         "model.loss_scales=1"]
SYNTHETIC = ["data.height=32", "data.width=96", "data.batch_size=1", "data.num_train=2", "data.num_val=1",
             "data.num_workers=0", *QUIET]


pytestmark = pytest.mark.usefixtures("one_thread")


def _fails(cfg, error, *fragments):
    """train(cfg) raises ``error`` with every fragment in its message, on one line; the message, for more checks."""
    with pytest.raises(error) as info:
        train(cfg)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    assert "\n" not in message
    return message


# ---- KITTI files, on a fixture written in KITTI's formats (48x160 images; drive 0001: train lines 1-3, val 4) --


@pytest.fixture(scope="module")
def kitti_master(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti_master")
    write_kitti_fixture(root, drives=2, frames_per_drive=5, image_size=(48, 160), odometry_frames=0,
                        stereo2015_images=0)
    return root


@pytest.fixture
def kitti(tmp_path, kitti_master):
    """A private copy of the fixture, to break."""
    root = tmp_path / "kitti"
    shutil.copytree(kitti_master, root)
    return root


def _kitti(root, out, *extra):
    return compose([f"paths.output_dir={out}", "data=kitti_eigen", f"data.root={root}", "data.height=32",
                    "data.width=96", "data.batch_size=3", "data.num_workers=0", "data.augment=false",
                    "data.flip=false", *QUIET, *extra])


def _image(root, frame, cam=2):
    return root / DRIVE / f"image_0{cam}" / "data" / f"{frame:010d}.png"


def test_missing_data_root(tmp_path):
    missing = tmp_path / "no_kitti_here"
    _fails(_kitti(missing, tmp_path / "out"), KittiFormatError, str(missing), "KITTI raw-data root not found",
           "data.root")


def test_missing_split_file(kitti, tmp_path):
    _fails(_kitti(kitti, tmp_path / "out", "data.train_split=eigen_zhou/nope.txt"), KittiFormatError,
           str(kitti / "splits" / "eigen_zhou" / "nope.txt"), "split file not found")


def test_empty_split_file(kitti, tmp_path):
    (kitti / "splits" / "eigen_zhou" / "train_files.txt").write_text("")
    _fails(_kitti(kitti, tmp_path / "out"), KittiFormatError, "train_files.txt", "split file is empty",
           "expected lines 'DATE/DRIVE FRAME [l|r]'")


def test_malformed_split_line(kitti, tmp_path):
    (kitti / "splits" / "eigen_zhou" / "train_files.txt").write_text(f"{DRIVE} 1 l\n{DRIVE} one l\n")
    _fails(_kitti(kitti, tmp_path / "out"), KittiFormatError, "train_files.txt:2", "bad split line")


def test_split_line_for_a_missing_frame(kitti, tmp_path):
    split = kitti / "splits" / "eigen_zhou" / "train_files.txt"
    split.write_text(f"{DRIVE} 0000000009 l\n")
    _fails(_kitti(kitti, tmp_path / "out", "data.batch_size=1"), KittiFormatError, f"{split}:1",
           str(_image(kitti, 9)), "frame not found")


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_corrupt_or_truncated_image(kitti, tmp_path, damage):
    path = _image(kitti, 2)  # used by train lines 1 (t-1), 2 (stereo pair of the 'r' line) and 3 (t-1)
    data = path.read_bytes()
    path.write_bytes(b"not an image at all" if damage == "garbage" else data[: len(data) // 2])
    expected = {"garbage": "not a readable image", "truncated": "image is truncated"}[damage]
    _fails(_kitti(kitti, tmp_path / "out"), KittiFormatError, str(path), expected, "train_files.txt")


def test_wrong_image_size_within_a_sequence(kitti, tmp_path):
    path = _image(kitti, 2)
    cv2.imwrite(str(path), np.zeros((40, 150, 3), np.uint8))
    _fails(_kitti(kitti, tmp_path / "out"), KittiFormatError, str(path), "image is 40x150 (HxW), expected 48x160",
           "S_rect_02")


def test_calibration_with_a_missing_key(kitti, tmp_path):
    calib = kitti / "2011_09_26" / "calib_cam_to_cam.txt"
    calib.write_text("".join(line for line in calib.read_text().splitlines(keepends=True)
                             if not line.startswith("P_rect_03")))
    _fails(_kitti(kitti, tmp_path / "out"), KittiFormatError, str(calib), "P_rect_03", "12")


@pytest.mark.parametrize("prev_stereo, skipped", [(True, 2), (False, 1)])
def test_corrupt_file_is_skipped_counted_and_reported_with_its_path(kitti, tmp_path, caplog, prev_stereo, skipped):
    """The file is line 1's image at t and line 2's other camera at t-1 (line 3 stays good): with prev_stereo both
    lines need it, without (the config's default) only line 1 does."""
    bad = _image(kitti, 1)
    bad.write_bytes(b"broken")
    with caplog.at_level(logging.WARNING):
        metrics = train(_kitti(kitti, tmp_path / "out", "data.on_bad_file=skip", f"data.prev_stereo={prev_stereo}"))
    assert metrics["train/global_step"] == 1
    assert metrics["train/skipped_samples"] == skipped  # the lines that need the file, out of the batch of three
    assert str(bad) in caplog.text and "skipping a sample" in caplog.text


def test_an_error_raised_in_a_dataloader_worker_is_printed_as_one_line(kitti, tmp_path):
    bad = _image(kitti, 2)
    bad.write_bytes(b"broken")
    with pytest.raises(SystemExit) as info:
        run(_kitti(kitti, tmp_path / "out", "data.num_workers=1"))
    message = str(info.value.code)
    assert message.startswith("selfsup_geo.train: data error: ") and str(bad) in message
    assert "\n" not in message and "Traceback" not in message


# ---- configuration --------------------------------------------------------------------------------------------


def test_unknown_loss_term_lists_the_terms(tmp_path):
    _fails(compose([f"paths.output_dir={tmp_path}", "+loss.terms.photometrik={weight:1.0}", *SYNTHETIC]),
           LossConfigError, "unknown loss term 'photometrik'", "photometric", "depth_normal", "_target_")


def test_unknown_loss_option_lists_the_options(tmp_path):
    _fails(compose([f"paths.output_dir={tmp_path}", "+loss.terms.photometric.gamma=2", *SYNTHETIC]),
           LossConfigError, "unknown option(s) ['gamma']", "ssim_weight")


@pytest.mark.parametrize("weight", ["-1.0", "heavy", "nan"])
def test_negative_or_non_numeric_loss_weight(tmp_path, weight):
    _fails(compose([f"paths.output_dir={tmp_path}", f"loss.terms.depth_normal.weight={weight}", *SYNTHETIC]),
           LossConfigError, "'depth_normal'", "weight must be a finite number >= 0", weight,
           "loss.terms.depth_normal.weight")


def test_all_loss_weights_zero(tmp_path):
    zeros = [f"loss.terms.{t}.weight=0" for t in ("photometric", "inv_depth_smoothness")]
    _fails(compose([f"paths.output_dir={tmp_path}", "loss=baseline", *zeros, *SYNTHETIC]), LossConfigError,
           "every loss weight is 0")


def test_bad_constructor_value_names_the_group(tmp_path):
    _fails(compose([f"paths.output_dir={tmp_path}", *SYNTHETIC, "data.batch_size=0"]), ConfigError,
           "data (selfsup_geo.data.SyntheticDataModule)", "batch_size must be a positive integer, got 0")


def test_misspelt_option_names_the_group(tmp_path):
    _fails(compose([f"paths.output_dir={tmp_path}", *SYNTHETIC, "+data.batchsize=2"]), ConfigError,
           "data (selfsup_geo.data.SyntheticDataModule)", "batchsize")


def test_bad_checkpoint_interval(tmp_path):
    _fails(compose([f"paths.output_dir={tmp_path}", *SYNTHETIC, "checkpoint_every_n_steps=0"]), ConfigError,
           "checkpoint_every_n_steps must be a positive integer", "got 0")


def test_unknown_kernel_backend(tmp_path):
    from selfsup_geo import kernels

    before = kernels.backend()
    _fails(compose([f"paths.output_dir={tmp_path}", *SYNTHETIC, "kernels=fast"]), ConfigError,
           "unknown kernel backend 'fast'", "auto, torch, numba")
    assert kernels.backend() == before


def test_output_folder_that_cannot_be_created(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    _fails(compose([f"paths.output_dir={blocker / 'run'}", *SYNTHETIC]), ConfigError,
           f"paths.output_dir='{blocker / 'run'}' is not a writable folder")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only folder")
def test_output_folder_without_write_permission(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    _fails(compose([f"paths.output_dir={locked}", *SYNTHETIC]), ConfigError, "is not a writable folder")


# ---- checkpoints ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("small_run")
    torch.set_num_threads(1)
    train(compose([f"paths.output_dir={out}", *SYNTHETIC]))
    return out / "checkpoints" / "last.ckpt"


def test_checkpoint_of_another_architecture(small_checkpoint, tmp_path):
    other = compose(["model=paper", "paths.output_dir=/unused"])
    with pytest.raises(CheckpointError, match="another architecture"):
        load_module(small_checkpoint, model_config={"model": other.model, "loss": other.loss})
    _fails(compose([f"paths.output_dir={tmp_path}", *SYNTHETIC, "model=paper", f"ckpt_path={small_checkpoint}"]),
           CheckpointError, f"ckpt_path='{small_checkpoint}' holds another architecture",
           "depth_net.encoder: checkpoint 'resnet18_small', configured 'resnet50_1by2'", "shape mismatch")
    assert not (tmp_path / "checkpoints").exists()  # refused before training


def test_missing_or_corrupt_checkpoint_to_resume(tmp_path):
    _fails(compose([f"paths.output_dir={tmp_path}", *SYNTHETIC, f"ckpt_path={tmp_path / 'nope.ckpt'}"]),
           CheckpointError, "nope.ckpt", "no such checkpoint file")
    corrupt = tmp_path / "corrupt.ckpt"
    corrupt.write_bytes(b"PK\x03\x04 half a zip")
    _fails(compose([f"paths.output_dir={tmp_path}", *SYNTHETIC, f"ckpt_path={corrupt}"]), CheckpointError,
           str(corrupt), "cannot be read")


# ---- the command line: one line, no traceback, non-zero exit --------------------------------------------------


@pytest.mark.parametrize("case", ["data", "output"])
def test_command_line_prints_one_line_and_exits_non_zero(tmp_path, case):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    args = {"data": ["data=kitti_eigen", f"data.root={tmp_path / 'missing'}", f"hydra.run.dir={tmp_path / 'run'}"],
            "output": [f"hydra.run.dir={tmp_path / 'run'}", f"paths.output_dir={blocker / 'run'}"]}[case]
    env = dict(os.environ, OMP_NUM_THREADS="1", HYDRA_FULL_ERROR="0")
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-m", "selfsup_geo.train", *args, *SYNTHETIC[5:]], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300, check=False)
    assert out.returncode != 0
    assert "Traceback" not in out.stderr
    expected = {"data": f"selfsup_geo.train: data error: {tmp_path / 'missing'}: KITTI raw-data root not found",
                "output": "selfsup_geo.train: config error: paths.output_dir="}[case]
    lines = [line for line in out.stderr.splitlines() if line.startswith("selfsup_geo.train:")]
    assert len(lines) == 1 and lines[0].startswith(expected), out.stderr[-2000:]
