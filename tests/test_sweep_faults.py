"""Sweeps: a failing job is recorded in its own directory, returns NaN and does not stop the others."""

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose as hydra_compose
from hydra import initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import OmegaConf, open_dict

from selfsup_geo.config import CONFIG_DIR
from selfsup_geo.train import run

REPO = Path(__file__).resolve().parents[1]
TINY = ["data.height=32", "data.width=96", "data.batch_size=1", "data.num_train=1", "data.num_val=1",
        "data.num_workers=0", "model.loss_scales=1", "callbacks.progress_bar=null", "callbacks.model_summary=null"]


def _env():
    env = dict(os.environ, OMP_NUM_THREADS="1", HYDRA_FULL_ERROR="0")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), str(REPO / "tests"), env.get("PYTHONPATH", "")])
    return env


def _train_cli(args, cwd, timeout=600):
    return subprocess.run([sys.executable, "-m", "selfsup_geo.train", *args], cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=timeout, check=False)


def test_one_failing_job_does_not_stop_the_sweep(tmp_path):
    out = _train_cli(["-m", "loss.terms.photometric.weight=1.0,-1.0,2.0", "debug=fast_dev_run",
                      f"hydra.sweep.dir={tmp_path}", *TINY], cwd=tmp_path)
    assert out.returncode == 1, out.stderr[-3000:]  # after every job ran: the sweep as a whole failed
    jobs = sorted(p for p in tmp_path.iterdir() if (p / ".hydra").is_dir())
    assert len(jobs) == 3
    bad = [j for j in jobs if "weight=-1.0" in j.name]
    good = [j for j in jobs if j not in bad]
    assert len(bad) == 1 and len(good) == 2
    failed = (bad[0] / "failed.txt").read_text()
    assert failed.startswith("LossConfigError: loss term 'photometric': weight must be a finite number >= 0, "
                             "got -1.0")
    assert "Traceback (most recent call last)" in failed and "composite.py" in failed
    assert not (bad[0] / "metrics.yaml").exists()
    for job in good:  # the job after the failed one ran too
        assert not (job / "failed.txt").exists()
        assert math.isfinite(OmegaConf.load(job / "metrics.yaml")["val/abs_rel"])
    summary = OmegaConf.load(tmp_path / "sweep_summary.yaml")
    assert summary[bad[0].name].startswith("failed: LossConfigError")
    assert all(math.isfinite(summary[j.name]) for j in good)
    assert "1 of 3 jobs of the sweep failed" in out.stdout + out.stderr


def test_a_sweep_with_an_unknown_option_fails_before_any_job_runs(tmp_path):
    out = _train_cli(["-m", "loss=full,fulll", "debug=fast_dev_run", f"hydra.sweep.dir={tmp_path}", *TINY],
                     cwd=tmp_path, timeout=300)
    assert out.returncode != 0
    assert "loss/fulll" in out.stderr and "stereo_normal" in out.stderr
    assert not [p for p in tmp_path.iterdir() if (p / ".hydra").is_dir()]


def _multirun_job_config(job_dir, overrides):
    with initialize_config_dir(version_base="1.3", config_dir=str(CONFIG_DIR), job_name="sweep_test"):
        cfg = hydra_compose("train", overrides=[f"paths.output_dir={job_dir}", *overrides],
                            return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.mode = RunMode.MULTIRUN
        HydraConfig.instance().set_config(cfg)
        del cfg["hydra"]
    return cfg


@pytest.fixture
def multirun_job():
    yield _multirun_job_config
    HydraConfig.instance().cfg = None


@pytest.mark.parametrize("failure", ["config", "during_training"])
def test_a_failed_job_returns_nan_and_records_its_traceback(tmp_path, multirun_job, failure):
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        if failure == "config":
            cfg = multirun_job(tmp_path, [*TINY, "data.batch_size=0"])
        else:  # a loss that turns NaN at the first step, with the guard set to stop: NonFiniteError mid-training
            cfg = multirun_job(tmp_path, ["model._target_=test_nonfinite.ProbeModule", "+model.nan_steps=[0]",
                                          "nonfinite.action=stop", "logger=none", "trainer.max_steps=2", *TINY])
        value = run(cfg)
    finally:
        torch.set_num_threads(before)
    assert math.isnan(value)
    failed = (tmp_path / "failed.txt").read_text()
    expected = {"config": "ConfigError: data (selfsup_geo.data.SyntheticDataModule): batch_size must be a "
                          "positive integer, got 0",
                "during_training": "NonFiniteError: step 1 "}[failure]
    assert failed.startswith(expected) and "Traceback" in failed


def test_a_job_refuses_to_overwrite_a_finished_run_of_an_earlier_sweep(tmp_path, multirun_job):
    (tmp_path / "metrics.yaml").write_text("val/abs_rel: 0.25\n")
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "last.ckpt").write_bytes(b"the earlier run's weights")
    value = run(multirun_job(tmp_path, TINY))
    assert math.isnan(value)
    failed = (tmp_path / "failed.txt").read_text()
    assert failed.startswith(f"ConfigError: {tmp_path} holds a finished run of an earlier sweep")
    assert "hydra.sweep.dir" in failed
    assert (tmp_path / "metrics.yaml").read_text() == "val/abs_rel: 0.25\n"
    assert (tmp_path / "checkpoints" / "last.ckpt").read_bytes() == b"the earlier run's weights"
    assert not (tmp_path / "config_resolved.yaml").exists()
