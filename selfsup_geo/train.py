"""Train DepthNet, NormalNet and PoseNet: ``python -m selfsup_geo.train [loss=full] [key=value ...]``.

Everything comes from the Hydra configs in ``conf/`` (``conf/train.yaml`` composes the groups). Each run has
its own directory with the resolved config, TensorBoard and CSV logs, and checkpoints. ``main`` returns the
metric named by ``optimized_metric`` so that sweepers get a number. How runs survive kills, NaNs, bad files and
failing sweep jobs: docs/reliability.md.
"""

from __future__ import annotations

import logging
import os
import re
import sys
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from .checkpoint import CheckpointError, architecture_mismatch, load_checkpoint
from .config import CONFIG_DIR
from .data.kitti import KittiFormatError
from .lightning.reliability import (
    NonFiniteError,
    NonFiniteGuard,
    RNGStateCheckpoint,
    SweepSummary,
    is_multirun,
    overwrites_a_finished_job,
    record_failure,
    resume_training_data_exactly,
)
from .losses import LossConfigError
from .process import apply_process_settings

log = logging.getLogger(__name__)

REQUIRED_GROUPS = ("data", "model", "loss", "trainer")


class ConfigError(ValueError):
    """The composed config cannot be trained: a missing group or mandatory key, a bad value, an unusable folder."""


# Errors that are the user's to fix (a config value, an input file, a checkpoint, a diverged run): main prints
# them as one line and exits non-zero; HYDRA_FULL_ERROR=1 shows the traceback as well.
USER_ERRORS = (ConfigError, LossConfigError, KittiFormatError, CheckpointError, NonFiniteError)


def check_config(cfg: DictConfig) -> None:
    """Fail before anything is built when a required group or a mandatory (``???``) value is missing."""
    for group in REQUIRED_GROUPS:
        if cfg.get(group) is None:
            options = sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))
            raise ConfigError(f"config group {group!r} is not set; choose one of: {', '.join(options)} "
                              f"(e.g. {group}={options[0] if options else '...'})")
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise ConfigError(f"mandatory config value(s) not set: {', '.join(missing)} "
                          f"(set them on the command line, e.g. {missing[0]}=...)")
    every = cfg.get("checkpoint_every_n_steps")
    if every is not None and (isinstance(every, bool) or not isinstance(every, int) or every < 1):
        raise ConfigError(f"checkpoint_every_n_steps must be a positive integer (optimiser steps between "
                          f"last.ckpt writes), got {every!r}")


def prepare_output_dir(path: str | os.PathLike) -> Path:
    """Create the run directory and make sure files can be written in it, before anything costly is built."""
    out = Path(path).expanduser()
    probe = out / ".write_test"
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise ConfigError(f"paths.output_dir={str(out)!r} is not a writable folder ({type(err).__name__}: "
                          f"{err.strerror or err}); choose another with paths.root_dir=... or hydra.run.dir=...") \
            from None
    return out


def _instantiate(conf: DictConfig, key: str, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate`` that lets the user's errors through by their own type.

    Hydra wraps whatever a constructor raises in an InstantiationException. The project's own error types come
    out as they are; a ValueError or TypeError from a constructor (argument checks, a misspelt option) becomes a
    ConfigError that names the config group.
    """
    try:
        return instantiate(conf, **kwargs)
    except InstantiationException as err:
        cause = err.__cause__
        if isinstance(cause, USER_ERRORS):
            raise cause from None
        if isinstance(cause, (ValueError, TypeError)):
            target = conf.get("_target_", "?") if isinstance(conf, DictConfig) else "?"
            raise ConfigError(f"{key} ({target}): {cause}") from cause
        raise


def _instantiate_all(group: DictConfig | None, what: str) -> list[Any]:
    """Instantiate every entry of a ``name -> {_target_: ...}`` group (callbacks, loggers)."""
    objects = []
    for name, conf in (group or {}).items():
        if conf is None:
            continue
        if "_target_" not in conf:
            raise ConfigError(f"{what}.{name} has no `_target_`; each {what} entry needs one")
        objects.append(_instantiate(conf, f"{what}.{name}"))
    return objects


def _resolve_ckpt_path(ckpt_path: str | None, output_dir: Path) -> str | None:
    if ckpt_path in (None, "last"):
        if ckpt_path == "last":
            last = output_dir / "checkpoints" / "last.ckpt"
            return str(last) if last.exists() else None
        return None
    path = Path(ckpt_path).expanduser()
    if not path.is_file():
        raise CheckpointError(f"ckpt_path={ckpt_path!r}: no such checkpoint file (give a .ckpt path, or "
                              "ckpt_path=last to resume the newest last.ckpt of this run directory)")
    return str(path)


def check_resumable(ckpt_path: str, model: torch.nn.Module) -> None:
    """Refuse, before training starts, a checkpoint whose weights do not fit ``model`` (another architecture)."""
    checkpoint = load_checkpoint(ckpt_path)
    problem = architecture_mismatch(model, checkpoint["state_dict"])
    if problem:
        nets = _net_differences((checkpoint.get("selfsup_geo_config") or {}).get("model") or {},
                                (model.run_config or {}).get("model") or {})
        raise CheckpointError(f"ckpt_path={ckpt_path!r} holds another architecture than the configured model"
                              f"{' (' + nets + ')' if nets else ''}: {problem}; resume with the model config it "
                              "was trained with, or start afresh")


def _net_differences(stored: dict, configured: dict) -> str:
    """``depth_net.encoder: checkpoint resnet18_small, configured resnet50_1by2`` for the nets' main choices."""
    diffs = []
    for net in ("depth_net", "normal_net", "pose_net"):
        a, b = stored.get(net) or {}, configured.get(net) or {}
        for key in ("_target_", "encoder", "decoder", "scales", "channels"):
            if a.get(key) != b.get(key):
                diffs.append(f"{net}.{key}: checkpoint {a.get(key)!r}, configured {b.get(key)!r}")
    return "; ".join(diffs)


def reliability_callbacks(cfg: DictConfig, output_dir: Path) -> list[L.Callback]:
    """The callbacks of the top-level reliability keys: RNG states in checkpoints, the non-finite guard."""
    callbacks: list[L.Callback] = []
    if cfg.get("save_rng_state", True):
        callbacks.append(RNGStateCheckpoint())
    guard = cfg.get("nonfinite")
    action = "off" if guard is None else guard.get("action", "skip")
    if action not in ("skip", "stop", "off"):
        raise ConfigError(f"nonfinite.action must be 'skip', 'stop' or 'off', got {action!r}")
    if action != "off":
        try:
            callbacks.append(NonFiniteGuard(action=action, max_consecutive_skips=guard.get("max_consecutive_skips", 20),
                                            dirpath=str(output_dir / "checkpoints")))
        except ValueError as err:
            raise ConfigError(str(err)) from None
    return callbacks


def train(cfg: DictConfig, extra_callbacks: list[L.Callback] | None = None) -> dict[str, float]:
    """Build data, model, loss, callbacks, loggers and trainer from ``cfg``; fit (and test); return metrics.

    ``extra_callbacks`` join the configured ones (for code that drives training from Python).
    """
    check_config(cfg)
    apply_process_settings(cfg, ConfigError)  # malloc keeping freed memory, the CPU kernels' backend
    output_dir = prepare_output_dir(cfg.paths.output_dir)
    overwrite = overwrites_a_finished_job(output_dir, cfg.get("ckpt_path"))
    if overwrite:
        raise ConfigError(overwrite)
    if cfg.get("seed") is not None:
        L.seed_everything(cfg.seed, workers=True)
    (output_dir / "config_resolved.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))

    datamodule = _instantiate(cfg.data, "data")
    if cfg.get("resumable_data", True):
        resume_training_data_exactly(datamodule, seed=cfg.get("seed") or 0)
    loss = _instantiate(cfg.loss, "loss")
    model = _instantiate(cfg.model, "model", loss=loss)
    model.run_config = OmegaConf.to_container(cfg, resolve=True)
    ckpt_path = _resolve_ckpt_path(cfg.get("ckpt_path"), output_dir)
    if ckpt_path is not None:
        check_resumable(ckpt_path, model)

    callbacks = (_instantiate_all(cfg.get("callbacks"), "callbacks") + reliability_callbacks(cfg, output_dir)
                 + list(extra_callbacks or []))
    loggers = _instantiate_all(cfg.get("logger"), "logger")
    if not loggers:
        # Lightning refuses a LearningRateMonitor without a logger; with logger=none there is nothing to monitor.
        callbacks = [c for c in callbacks if not isinstance(c, L.pytorch.callbacks.LearningRateMonitor)]
    trainer: L.Trainer = _instantiate(cfg.trainer, "trainer", callbacks=callbacks, logger=loggers or False)
    for logger in trainer.loggers:
        logger.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))

    log.info("run directory: %s", output_dir)
    untrained = {}
    if cfg.get("validate_untrained") and ckpt_path is None and not cfg.trainer.get("fast_dev_run"):
        # The untrained net's numbers, so that a run's improvement can be read off its own logs.
        for r in trainer.validate(model, datamodule=datamodule, verbose=False):
            untrained.update({k.replace("val/", "untrained/", 1): float(v) for k, v in r.items()})
    trainer.fit(model, datamodule=datamodule, ckpt_path=ckpt_path)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if torch.is_tensor(v) and v.numel() == 1}
    metrics.update(untrained)
    metrics.update(_run_summary(trainer))

    if cfg.get("test") and not cfg.trainer.get("fast_dev_run"):
        best = getattr(trainer.checkpoint_callback, "best_model_path", "") or None
        results = trainer.test(model, datamodule=datamodule, ckpt_path=best or None, weights_only=False)
        for r in results:
            metrics.update({k: float(v) for k, v in r.items()})
    (output_dir / "metrics.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(metrics)))
    return metrics


def _run_summary(trainer: L.Trainer) -> dict[str, float]:
    """End-of-run counts of what was skipped (non-finite steps, bad data files), logged and returned."""
    summary = {"train/global_step": float(trainer.global_step)}
    for cb in trainer.callbacks:
        if isinstance(cb, NonFiniteGuard):
            summary["train/nonfinite_skipped"] = float(cb.skipped)
    skipped = trainer.callback_metrics.get("train/skipped_samples")
    if skipped is not None:
        summary["train/skipped_samples"] = float(skipped)
    log.info("training finished at step %d; %s", trainer.global_step,
             ", ".join(f"{k.removeprefix('train/')}={v:g}" for k, v in summary.items() if k != "train/global_step"))
    return summary


def run(cfg: DictConfig) -> float | None:
    """What ``python -m selfsup_geo.train`` does with the composed config: train and return ``optimized_metric``.

    A user error (USER_ERRORS) ends a single run with one clear line and a non-zero exit (``SystemExit``); in a
    multirun any failure of this job is recorded in ``<job dir>/failed.txt`` with its traceback and the job
    returns NaN, so that the sweep goes on with the other jobs.
    """
    try:
        metrics = train(cfg)
    except Exception as err:
        if is_multirun():
            path = record_failure(_job_dir(cfg), err)
            log.error("job failed: %s: %s (traceback in %s)", type(err).__name__, err, path)
            return float("nan")
        if isinstance(err, USER_ERRORS) and os.environ.get("HYDRA_FULL_ERROR") != "1":
            # The user's to fix: say what is wrong in one line, without a traceback.
            message = _one_line(err)
            log.error("%s", message)
            raise SystemExit(f"selfsup_geo.train: {_kind(err)}: {message}") from None
        raise
    value = metrics.get(cfg.get("optimized_metric"))
    if value is not None:
        log.info("%s = %.4f (%s)", cfg.optimized_metric, value, _job_dir(cfg))
    return value


def _job_dir(cfg: DictConfig) -> str:
    try:
        return str(cfg.paths.output_dir)
    except Exception:  # noqa: BLE001 - e.g. the output_dir interpolation itself is what failed
        return HydraConfig.get().runtime.output_dir


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def main(cfg: DictConfig) -> float | None:
    return run(cfg)


def _one_line(err: BaseException) -> str:
    """The error's own message. An error raised in a DataLoader worker comes back with the worker's traceback
    in its message ("Caught X in DataLoader worker ... Original Traceback ..."): keep only its last line."""
    text = str(err).strip()
    if "Original Traceback" in text:
        text = re.sub(r"^[\w.]+: ", "", text.splitlines()[-1])
    return text


def _kind(err: BaseException) -> str:
    kinds = ((ConfigError, "config error"), (LossConfigError, "config error"), (KittiFormatError, "data error"),
             (CheckpointError, "checkpoint error"), (NonFiniteError, "training stopped"))
    return next((kind for cls, kind in kinds if isinstance(err, cls)), "error")


if __name__ == "__main__":
    main()
    if SweepSummary.failed_jobs:  # every job ran; the sweep as a whole failed (sweep_summary.yaml says which)
        sys.exit(1)
