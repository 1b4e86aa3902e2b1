"""Sweeps: in a Hydra multirun, a failing job leaves its traceback in its own directory (:func:`record_failure`)
and the other jobs go on; :class:`SweepSummary` lists every job's result at the end (docs/reliability.md)."""

from __future__ import annotations

import logging
import os
import traceback
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback as HydraCallback
from hydra.types import RunMode
from omegaconf import OmegaConf

log = logging.getLogger(__name__)

__all__ = ["FAILED_FILE", "SweepSummary", "is_multirun", "overwrites_a_finished_job", "record_failure"]


def is_multirun() -> bool:
    """Whether this process is a job of a Hydra multirun (a sweep)."""
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def overwrites_a_finished_job(output_dir: Path, ckpt_path: str | None) -> str | None:
    """Why a sweep job must not train in ``output_dir`` (it holds a finished run, ``metrics.yaml``), or None.

    Sweepers number the jobs of each invocation from 0, so a sweep started again into the same
    ``hydra.sweep.dir`` (a resumed weight search, a repeated ``-m``) would train over the earlier jobs' checkpoints
    and metrics. Only a job told to resume (``ckpt_path=...``) may continue in such a directory.
    """
    if is_multirun() and ckpt_path is None and (Path(output_dir) / "metrics.yaml").exists():
        return (f"{output_dir} holds a finished run of an earlier sweep (metrics.yaml), which this job would "
                "overwrite: give the sweep its own hydra.sweep.dir=... (a weight search continues from its "
                "hydra.sweeper.storage, docs/training.md, 'Resuming a search')")
    return None

FAILED_FILE = "failed.txt"


def record_failure(job_dir: str | os.PathLike, error: BaseException) -> Path | None:
    """Write ``error``'s message and traceback to ``<job_dir>/failed.txt``; the path, or None if it cannot be written."""
    path = Path(job_dir) / FAILED_FILE
    text = f"{type(error).__name__}: {error}\n\n" + "".join(traceback.format_exception(error))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    except OSError as err:
        log.error("cannot record the failure in %s: %s", path, err)
        return None
    return path


class SweepSummary(HydraCallback):
    """Hydra callback: at the end of a multirun, write ``<sweep dir>/sweep_summary.yaml`` (each job's
    ``optimized_metric``, from its metrics.yaml, or ``failed: <message>``) and log the failed jobs, so that a sweep
    that finished with failures says so. Reads the job directories, so it works with any launcher."""

    #: failed jobs of the last multirun of this process; ``python -m selfsup_geo.train`` exits 1 when there were any
    failed_jobs: int = 0

    def on_multirun_end(self, config, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        metric = config.get("optimized_metric")
        summary: dict[str, Any] = {}
        for job in sorted(p for p in sweep_dir.iterdir() if p.is_dir() and (p / ".hydra").is_dir()):
            if (job / FAILED_FILE).is_file():
                summary[job.name] = "failed: " + (job / FAILED_FILE).read_text().splitlines()[0]
            elif (job / "metrics.yaml").is_file():
                value = OmegaConf.load(job / "metrics.yaml").get(metric)
                summary[job.name] = None if value is None else float(value)
            else:
                summary[job.name] = "no result (killed?)"
        (sweep_dir / "sweep_summary.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(summary)))
        failed = {k: v for k, v in summary.items() if isinstance(v, str)}
        SweepSummary.failed_jobs = len(failed)
        if failed:
            log.error("%d of %d jobs of the sweep failed (tracebacks in <job dir>/%s):\n  %s", len(failed),
                      len(summary), FAILED_FILE, "\n  ".join(f"{k}: {v}" for k, v in failed.items()))
