"""Evaluate a checkpoint with the paper's protocols: ``python -m selfsup_geo.evaluate task=depth|normal|pose
ckpt_path=... data.root=...`` (conf/evaluate.yaml; docs/evaluation.md).

Prints the table in the paper's layout and writes ``metrics.json`` and ``metrics.csv`` into the run directory.
``evaluate(cfg)`` does the same from Python and returns the result dict.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import InterpolationToMissingValueError, MissingMandatoryValue

from .checkpoint import CheckpointError, load_module
from .config import CONFIG_DIR
from .eval.kitti_tasks import EvaluationInputError, run_depth, run_normal, run_pose
from .eval.report import render_table, write_metrics
from .process import apply_process_settings

log = logging.getLogger(__name__)

TASKS = ("depth", "normal", "pose")
# Config keys each task reads its inputs from (all under data.; most default to folders below data.root).
REQUIRED_KEYS = {"depth": ("data.root", "data.split"), "normal": ("data.stereo2015_root", "data.train_split"),
                 "pose": ("data.odometry_root",)}


def check_config(cfg: DictConfig) -> None:
    """Fail before loading anything when the task is unknown or a value it needs is not set."""
    if cfg.get("task") not in TASKS:
        raise EvaluationInputError(f"task={cfg.get('task')!r} is not one of {', '.join(TASKS)} (e.g. task=depth)")
    for key in ("ckpt_path", *REQUIRED_KEYS[cfg.task]):
        try:
            OmegaConf.select(cfg, key, throw_on_missing=True)
        except MissingMandatoryValue:
            raise EvaluationInputError(f"{key} is not set (task={cfg.task} needs it; set {key}=...)") from None
        except InterpolationToMissingValueError:
            raise EvaluationInputError(f"{key} defaults to a folder under data.root, which is not set: set "
                                       f"data.root=... or {key}=...") from None


def resolve_device(name: str) -> torch.device:
    """``auto`` -> cuda when available, else cpu; anything else as torch understands it."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise EvaluationInputError(f"device={name!r} but CUDA is not available here; use device=cpu or auto")
    return device


def network_size(cfg: DictConfig, run_cfg: DictConfig) -> tuple[int, int]:
    """(height, width) from ``cfg.height/width``, else from the checkpoint's run config ``data.height/width``."""
    h, w = cfg.get("height"), cfg.get("width")
    data = run_cfg.get("data") or {}
    h = h if h is not None else data.get("height")
    w = w if w is not None else data.get("width")
    if h is None or w is None:
        raise EvaluationInputError("the checkpoint's config has no data.height/data.width; set height=... width=...")
    return int(h), int(w)


def evaluate(cfg: DictConfig) -> dict:
    """Run ``cfg.task`` and write its metrics; returns the result (rows of metrics plus what was used)."""
    check_config(cfg)
    apply_process_settings(cfg, EvaluationInputError)  # malloc keeping freed memory, the CPU kernels' backend
    device = resolve_device(str(cfg.device))
    module, run_cfg = load_module(cfg.ckpt_path, device=device)
    size = network_size(cfg, run_cfg)
    log.info("evaluating %s on %s at %dx%d (%s)", cfg.ckpt_path, cfg.task, size[0], size[1], device)
    if cfg.task == "depth":
        result = run_depth(module, size, cfg.data, cfg.depth, int(cfg.batch_size), int(cfg.num_workers),
                           bool(cfg.progress))
    elif cfg.task == "normal":
        result = run_normal(module, size, cfg.data, cfg.normal, bool(cfg.progress))
    else:
        result = run_pose(module, size, cfg.data, cfg.pose, int(cfg.batch_size), bool(cfg.progress))
    render_table(cfg.task, result)
    extra = {"ckpt_path": str(Path(cfg.ckpt_path).expanduser().resolve()), "input_size": list(size),
             "device": str(device)}
    json_path, csv_path = write_metrics(cfg.paths.output_dir, cfg.task, result, extra)
    log.info("wrote %s and %s", json_path, csv_path)
    return result


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="evaluate")
def main(cfg: DictConfig) -> None:
    from .data.kitti import KittiFormatError

    try:
        evaluate(cfg)
    except (EvaluationInputError, CheckpointError, KittiFormatError) as err:
        # Missing or malformed inputs are the user's to fix: say what and where, without a traceback.
        log.error("%s", err)
        raise SystemExit(f"selfsup_geo.evaluate: {err}") from None


if __name__ == "__main__":
    main()
