"""Sweeps that leave the machine: Hydra's submitit launcher, SLURM config and its local twin."""

import math
import os
import subprocess
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from selfsup_geo.config import CONFIG_DIR

REPO = Path(__file__).resolve().parents[1]
TINY = ["data.height=32", "data.width=96", "data.batch_size=1", "data.num_train=1", "data.num_val=1",
        "data.num_workers=0", "model.loss_scales=1", "callbacks.progress_bar=null", "callbacks.model_summary=null"]


def test_two_job_multirun_through_the_local_submitit_launcher(tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-m", "selfsup_geo.train", "-m", "hydra/launcher=local", "loss=full,baseline",
                          "debug=fast_dev_run", f"hydra.sweep.dir={tmp_path}", *TINY], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=900, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Submitit 'local' sweep output dir" in out.stdout + out.stderr
    jobs = sorted(p for p in tmp_path.iterdir() if (p / ".hydra").is_dir())
    assert [("loss=full" in j.name, "loss=baseline" in j.name) for j in jobs] == [(True, False), (False, True)]
    summary = OmegaConf.load(tmp_path / "sweep_summary.yaml")
    for job in jobs:
        value = OmegaConf.load(job / "metrics.yaml")["val/abs_rel"]
        assert math.isfinite(value) and summary[job.name] == value
    # Each job ran in its own submitit process, whose log is kept beside the sweep.
    logs = list((tmp_path / ".submitit").glob("*/*_log.out"))
    assert len(logs) == 2


def test_slurm_launcher_config_composes_with_the_plugins_fields():
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("train", overrides=["hydra/launcher=slurm", "hydra.launcher.partition=gpu",
                                          "hydra.launcher.gpus_per_node=4", "hydra.launcher.tasks_per_node=4"],
                      return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert (launcher.partition, launcher.gpus_per_node, launcher.tasks_per_node) == ("gpu", 4, 4)
    assert launcher.max_num_timeout == 3 and launcher.submitit_folder.endswith("/.submitit/%j")
