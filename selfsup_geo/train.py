"""Train DepthNet, NormalNet and PoseNet: ``python -m selfsup_geo.train [loss=full] [key=value ...]``.

Everything comes from the Hydra configs in ``conf/`` (``conf/train.yaml`` composes the groups). Each run has
its own directory with the resolved config, TensorBoard and CSV logs, and checkpoints. ``main`` returns the
metric named by ``optimized_metric`` so that sweepers get a number.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from .config import CONFIG_DIR
from .losses import LossConfigError

log = logging.getLogger(__name__)

REQUIRED_GROUPS = ("data", "model", "loss", "trainer")


class ConfigError(ValueError):
    """The composed config cannot be trained: a missing group or mandatory key."""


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


def _instantiate_all(group: DictConfig | None, what: str) -> list[Any]:
    """Instantiate every entry of a ``name -> {_target_: ...}`` group (callbacks, loggers)."""
    objects = []
    for name, conf in (group or {}).items():
        if conf is None:
            continue
        if "_target_" not in conf:
            raise ValueError(f"{what}.{name} has no `_target_`; each {what} entry needs one")
        objects.append(instantiate(conf))
    return objects


def _resolve_ckpt_path(ckpt_path: str | None, output_dir: Path) -> str | None:
    if ckpt_path in (None, "last"):
        if ckpt_path == "last":
            last = output_dir / "checkpoints" / "last.ckpt"
            return str(last) if last.exists() else None
        return None
    path = Path(ckpt_path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"ckpt_path={ckpt_path!r}: no such checkpoint file")
    return str(path)


def train(cfg: DictConfig, extra_callbacks: list[L.Callback] | None = None) -> dict[str, float]:
    """Build data, model, loss, callbacks, loggers and trainer from ``cfg``; fit (and test); return metrics.

    ``extra_callbacks`` join the configured ones (for code that drives training from Python).
    """
    check_config(cfg)
    if cfg.get("seed") is not None:
        L.seed_everything(cfg.seed, workers=True)
    output_dir = Path(cfg.paths.output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / "config_resolved.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))

    datamodule = instantiate(cfg.data)
    loss = instantiate(cfg.loss)
    model = instantiate(cfg.model, loss=loss)
    model.run_config = OmegaConf.to_container(cfg, resolve=True)
    callbacks = _instantiate_all(cfg.get("callbacks"), "callbacks") + list(extra_callbacks or [])
    loggers = _instantiate_all(cfg.get("logger"), "logger")
    if not loggers:
        # Lightning refuses a LearningRateMonitor without a logger; with logger=none there is nothing to monitor.
        callbacks = [c for c in callbacks if not isinstance(c, L.pytorch.callbacks.LearningRateMonitor)]
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    for logger in trainer.loggers:
        logger.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))

    ckpt_path = _resolve_ckpt_path(cfg.get("ckpt_path"), output_dir)
    log.info("run directory: %s", output_dir)
    untrained = {}
    if cfg.get("validate_untrained") and ckpt_path is None and not cfg.trainer.get("fast_dev_run"):
        # The untrained net's numbers, so that a run's improvement can be read off its own logs.
        for r in trainer.validate(model, datamodule=datamodule, verbose=False):
            untrained.update({k.replace("val/", "untrained/", 1): float(v) for k, v in r.items()})
    trainer.fit(model, datamodule=datamodule, ckpt_path=ckpt_path)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if torch.is_tensor(v) and v.numel() == 1}
    metrics.update(untrained)

    if cfg.get("test") and not cfg.trainer.get("fast_dev_run"):
        best = getattr(trainer.checkpoint_callback, "best_model_path", "") or None
        results = trainer.test(model, datamodule=datamodule, ckpt_path=best or None, weights_only=False)
        for r in results:
            metrics.update({k: float(v) for k, v in r.items()})
    (output_dir / "metrics.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(metrics)))
    return metrics


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def main(cfg: DictConfig) -> float | None:
    try:
        metrics = train(cfg)
    except (ConfigError, LossConfigError) as err:
        # A config mistake is the user's to fix: say what is wrong, without a traceback.
        log.error("%s", err)
        raise SystemExit(f"selfsup_geo.train: config error: {err}") from None
    value = metrics.get(cfg.get("optimized_metric"))
    if value is not None:
        log.info("%s = %.4f (%s)", cfg.optimized_metric, value, HydraConfig.get().runtime.output_dir)
    return value


if __name__ == "__main__":
    main()
