"""``python -m selfsup_geo.evaluate``: each task on a KITTI-format fixture, against the protocols computed directly,
its output files, and its errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from selfsup_geo.checkpoint import CheckpointError, load_module
from selfsup_geo.config import compose
from selfsup_geo.data.kitti import (
    KittiFormatError,
    generate_depth_map,
    odometry_image_path,
    read_image,
    read_odometry_calib,
    read_split_file,
    velodyne_path,
    write_kitti_fixture,
)
from selfsup_geo.data.kitti.export_gt import export_gt_depths
from selfsup_geo.data.kitti.io import odometry_calib_path
from selfsup_geo.eval import evaluate_depth
from selfsup_geo.eval.datasets import network_input
from selfsup_geo.eval.kitti_tasks import EvaluationInputError, run_pose
from selfsup_geo.evaluate import evaluate

REPO = Path(__file__).resolve().parents[1]
SIZE = (64, 192)


@pytest.fixture(scope="module")
def kitti(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti")
    return write_kitti_fixture(root, drives=2, frames_per_drive=3, image_size=(48, 160), odometry_frames=12,
                               stereo2015_images=3)


def _save_untrained(out, *overrides):
    """An untrained small model saved as selfsup_geo.train saves it (weights + the run's config)."""
    cfg = compose([f"paths.output_dir={out}", f"data.height={SIZE[0]}", f"data.width={SIZE[1]}", *overrides])
    torch.manual_seed(0)
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))
    path = out / "model.ckpt"
    torch.save({"state_dict": model.state_dict(), "selfsup_geo_config": OmegaConf.to_container(cfg, resolve=True)},
               path)
    return path


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return _save_untrained(tmp_path_factory.mktemp("ckpt"))


def _cfg(tmp_path, task, ckpt, root, *extra):
    return compose([f"task={task}", f"ckpt_path={ckpt}", f"data.root={root}", f"paths.output_dir={tmp_path}",
                    "progress=false", *extra], config_name="evaluate")


def test_depth_task_is_the_eigen_protocol_on_the_split(kitti, checkpoint, tmp_path):
    result = evaluate(_cfg(tmp_path, "depth", checkpoint, kitti.root))
    # The same protocol computed here: images read and resized, velodyne GT projected, predictions scored.
    module, _ = load_module(checkpoint)
    gts, preds = [], []
    for entry in read_split_file(kitti.splits["eigen_test"]):
        rgb = read_image(kitti.root / entry.folder / "image_02" / "data" / f"{entry.frame:010d}.png")
        with torch.no_grad():
            preds.append(module(network_input(rgb, SIZE))["depth"][0, 0].numpy())
        gts.append(generate_depth_map(kitti.root / kitti.date, velodyne_path(kitti.root, entry.folder, entry.frame)))
    direct = evaluate_depth(gts, preds)
    for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"):
        assert result["rows"]["ours"][k] == pytest.approx(direct[k], rel=1e-5), k
    assert result["n_images"] == len(gts) == direct["n_images"]
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["task"] == "depth" and saved["rows"]["ours"]["abs_rel"] == pytest.approx(direct["abs_rel"])
    assert saved["input_size"] == list(SIZE) and saved["median_scaling"] is False
    header, row = (tmp_path / "metrics.csv").read_text().splitlines()
    assert header == "task,row,a1,a2,a3,abs_rel,rmse,rmse_log,sq_rel" and row.startswith("depth,ours,")
    # An exported GT npz gives the same numbers; median scaling reports its ratio.
    npz = tmp_path / "gt.npz"
    export_gt_depths(kitti.root, kitti.splits["eigen_test"], npz, progress=False)
    again = evaluate(_cfg(tmp_path / "npz", "depth", checkpoint, kitti.root, f"data.gt_depths={npz}",
                          "median_scaling=true"))
    assert again["ground_truth"] == str(npz) and again["rows"]["ours"]["ratio_median"] > 0
    scaled = evaluate_depth(gts, preds, median_scaling=True)
    assert again["rows"]["ours"]["abs_rel"] == pytest.approx(scaled["abs_rel"], rel=1e-5)


def test_normal_task_drops_the_training_images_and_reports_both_sources(kitti, checkpoint, tmp_path):
    result = evaluate(_cfg(tmp_path, "normal", checkpoint, kitti.root))
    # Fixture image 0 maps to an eigen_zhou training frame (dropped), 1 to a frame outside it, 2 to none.
    assert [s.in_eigen_zhou_train for s in kitti.stereo2015] == [True, False, False]
    assert result["n_images"] == 2 and result["n_dropped"] == 1 and result["n_missing"] == 197
    assert set(result["rows"]) == {"normalnet", "from_depth"}
    for metrics in result["rows"].values():
        assert set(metrics) == {"mean", "median", "a11", "a22", "a30"}
        assert 0 <= metrics["median"] <= 180 and 0 <= metrics["a11"] <= metrics["a22"] <= metrics["a30"] <= 1
    assert result["calibration"] == {"file": 2, "default": 0}
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["rows"]["from_depth"]["mean"] == pytest.approx(result["rows"]["from_depth"]["mean"])


def test_a_model_without_a_trained_normal_net_is_scored_from_its_depth_only(kitti, tmp_path):
    baseline = _save_untrained(tmp_path, "loss=baseline")  # the baseline loss never trains NormalNet
    result = evaluate(_cfg(tmp_path, "normal", baseline, kitti.root))
    assert set(result["rows"]) == {"from_depth"}


class _OraclePoseNet(torch.nn.Module):
    """Returns the exact camera-2 motion of the fixture's odometry frames, recognised by their pixels."""

    def __init__(self, kitti, seq):
        super().__init__()
        calib = read_odometry_calib(odometry_calib_path(kitti.odometry_root, seq))
        C = calib.cam0_to_cam(2)
        poses = C @ kitti.odometry_poses[seq] @ np.linalg.inv(C)  # T_cam2_i_to_world
        self.motion = {}
        for t in range(1, len(poses)):
            key = network_input(read_image(odometry_image_path(kitti.odometry_root, seq, t)), SIZE).numpy().tobytes()
            self.motion[key] = np.linalg.inv(poses[t - 1]) @ poses[t]

    def forward(self, image_t, image_prev):
        T = torch.stack([torch.from_numpy(self.motion[image_t[b:b + 1].numpy().tobytes()]).float()
                         for b in range(image_t.shape[0])])
        return T, torch.zeros(image_t.shape[0], 6)


class _OracleModule(torch.nn.Module):
    def __init__(self, pose_net):
        super().__init__()
        self.pose_net = pose_net
        self.anchor = torch.nn.Parameter(torch.zeros(1))  # where the inputs go (CPU)


def test_pose_task_carries_the_cam0_poses_to_cam2_and_scores_an_oracle_zero(kitti, tmp_path, caplog):
    cfg = _cfg(tmp_path, "pose", "unused", kitti.root, "pose.sequences=[9]")
    result = run_pose(_OracleModule(_OraclePoseNet(kitti, "09")), SIZE, cfg.data, cfg.pose, batch_size=4,
                      progress=False)
    row = result["rows"]["09"]
    # poses/09.txt is written with 7 significant digits; anything else (cam0 motion, inverted poses) is >> 1e-4.
    assert row["ate_mean"] < 1e-4 and row["ate_metric_mean"] < 1e-4
    assert row["n_snippets"] == 12 - 4 and row["n_frames"] == 12
    assert np.isnan(row["t_err"]) and "shorter than the shortest segment" in caplog.text  # 12 frames < 100 m


@pytest.mark.parametrize(
    ("overrides", "error", "message"),
    [
        (["task=flow"], EvaluationInputError, "task='flow' is not one of depth, normal, pose"),
        (["ckpt_path=/nope/x.ckpt"], CheckpointError, "'/nope/x.ckpt': no such file"),
        (["data.root=/nope"], EvaluationInputError, "data.root='/nope': no such dir"),
        (["data.split=/nope/test_files.txt"], EvaluationInputError, "data.split='/nope/test_files.txt': no such file"),
        (["data.gt_depths=GT"], KittiFormatError, r"other.npz holds 1 depth maps but .*test_files.txt has 2 lines"),
        (["task=normal", "data.train_split=/nope.txt"], EvaluationInputError, "data.train_split='/nope.txt'"),
        (["task=pose", "data.odometry_root=/nope"], EvaluationInputError, "data.odometry_root='/nope': no such dir"),
        (["task=pose", "pose.sequences=[5]"], EvaluationInputError, "poses/05.txt.*ground-truth poses of sequence 05"),
    ],
)
def test_bad_inputs_name_the_key_and_path(kitti, checkpoint, tmp_path, overrides, error, message):
    if "data.gt_depths=GT" in overrides:  # an npz of another split (val: 1 line) for the test split (2 lines)
        npz = tmp_path / "other.npz"
        export_gt_depths(kitti.root, kitti.splits["eigen_zhou_val"], npz, progress=False)
        overrides = [f"data.gt_depths={npz}"]
    with pytest.raises(error, match=message):
        evaluate(_cfg(tmp_path, "depth", checkpoint, kitti.root, *overrides))


def test_unset_roots_are_named(checkpoint, tmp_path):
    base = [f"ckpt_path={checkpoint}", f"paths.output_dir={tmp_path}"]
    with pytest.raises(EvaluationInputError, match=r"data.root is not set \(task=depth needs it"):
        evaluate(compose(["task=depth", *base], config_name="evaluate"))
    with pytest.raises(EvaluationInputError, match="data.stereo2015_root defaults to a folder under data.root"):
        evaluate(compose(["task=normal", *base], config_name="evaluate"))
    with pytest.raises(EvaluationInputError, match="ckpt_path is not set"):
        evaluate(compose(["task=pose", f"paths.output_dir={tmp_path}", "data.root=/x"], config_name="evaluate"))


def _cli(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "selfsup_geo.evaluate", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600, check=False)


def test_command_line_prints_the_table_and_writes_the_run_directory(kitti, checkpoint, tmp_path):
    run_dir = tmp_path / "run"
    out = _cli(["task=depth", f"ckpt_path={checkpoint}", f"data.root={kitti.root}", f"hydra.run.dir={run_dir}"],
               cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Table I: depth" in out.stdout and "abs_rel" in out.stdout and "paper full" in out.stdout
    assert (run_dir / "metrics.json").is_file() and (run_dir / "metrics.csv").is_file()
    bad = _cli(["task=depth", f"ckpt_path={tmp_path / 'missing.ckpt'}", f"data.root={kitti.root}",
                f"hydra.run.dir={run_dir}"], cwd=tmp_path)
    assert bad.returncode != 0 and "missing.ckpt" in bad.stderr and "no such file" in bad.stderr
    assert "Traceback" not in bad.stderr
