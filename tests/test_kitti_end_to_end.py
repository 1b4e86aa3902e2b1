"""KITTI end to end: a KITTI-format folder, trained on from the command line, then evaluated by all three tasks."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import yaml

from selfsup_geo.data.kitti import write_kitti_fixture

REPO = Path(__file__).resolve().parents[1]
EXPECTED = {
    "depth": ("Table I: depth", {"ours": {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"}}),
    "normal": ("Table II: surface normals", {s: {"mean", "median", "a11", "a22", "a30"}
                                            for s in ("normalnet", "from_depth")}),
    "pose": ("Visual odometry", {seq: {"ate_mean", "ate_std", "ate_metric_mean", "ate_metric_std", "t_err", "r_err"}
                                 for seq in ("09", "10")}),
}


def _run(module, args, cwd):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""), HYDRA_FULL_ERROR="0")
    out = subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, env=env, capture_output=True, text=True,
                         timeout=600, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_train_then_evaluate_depth_normals_and_pose_from_the_command_line(tmp_path):
    # Sequences of 180 frames are 126 m (09) and 204 m (10) long: the devkit's 100 m segments exist.
    info = write_kitti_fixture(tmp_path / "kitti", drives=2, frames_per_drive=4, image_size=(48, 160),
                               odometry_frames=180, stereo2015_images=3)
    assert min(info.odometry_lengths.values()) > 100
    run = tmp_path / "train"
    _run("selfsup_geo.train", [
        "data=kitti_eigen", "callbacks=kitti", f"data.root={info.root}", "data.height=64", "data.width=192",
        "data.batch_size=2", "data.num_workers=0", "logger=none", "trainer.max_steps=2", "trainer.val_check_interval=2",
        "test=false", "validate_untrained=false", f"hydra.run.dir={run}", "callbacks.progress_bar=null",
        "callbacks.model_summary=null", "callbacks.lr_monitor=null",
        "callbacks.stereo2015_normals.every_n_validations=1"], cwd=tmp_path)
    logged = yaml.safe_load((run / "metrics.yaml").read_text())
    # The KITTI callbacks ran: the Eigen protocol on the val split and the normal protocol on stereo 2015.
    assert math.isfinite(logged["val/eigen_abs_rel"]) and math.isfinite(logged["val/s2015_normalnet_mean"])
    ckpt = run / "checkpoints" / "last.ckpt"
    assert ckpt.is_file() and list((run / "checkpoints").glob("best-*.ckpt"))  # best by val/eigen_abs_rel

    out_dir = tmp_path / "evaluate"
    out = _run("selfsup_geo.evaluate", [
        "-m", "task=depth,normal,pose", f"ckpt_path={ckpt}", f"data.root={info.root}",
        f"hydra.sweep.dir={out_dir}", "hydra.sweep.subdir=${task}", "progress=false"], cwd=tmp_path)
    for task, (title, rows) in EXPECTED.items():
        assert title in out.stdout, task
        result = json.loads((out_dir / task / "metrics.json").read_text())
        assert result["task"] == task and result["input_size"] == [64, 192]
        assert set(result["rows"]) == set(rows), task
        for name, keys in rows.items():
            assert keys <= set(result["rows"][name]), (task, name)
            assert all(math.isfinite(result["rows"][name][k]) for k in keys), (task, name)
        header, *lines = (out_dir / task / "metrics.csv").read_text().splitlines()
        assert header.startswith("task,row,") and len(lines) == len(rows)
    assert json.loads((out_dir / "normal" / "metrics.json").read_text())["n_dropped"] == 1
