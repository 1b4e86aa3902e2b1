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

log = logging.getLogger(__name__)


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


def train(cfg: DictConfig) -> dict[str, float]:
    """Build data, model, loss, callbacks, loggers and trainer from ``cfg``; fit (and test); return metrics."""
    if cfg.get("seed") is not None:
        L.seed_everything(cfg.seed, workers=True)
    output_dir = Path(cfg.paths.output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / "config_resolved.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))

    datamodule = instantiate(cfg.data)
    loss = instantiate(cfg.loss)
    model = instantiate(cfg.model, loss=loss)
    model.run_config = OmegaConf.to_container(cfg, resolve=True)
    callbacks = _instantiate_all(cfg.get("callbacks"), "callbacks")
    loggers = _instantiate_all(cfg.get("logger"), "logger")
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    for logger in trainer.loggers:
        logger.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))

    ckpt_path = _resolve_ckpt_path(cfg.get("ckpt_path"), output_dir)
    log.info("run directory: %s", output_dir)
    trainer.fit(model, datamodule=datamodule, ckpt_path=ckpt_path)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if torch.is_tensor(v) and v.numel() == 1}

    if cfg.get("test") and not cfg.trainer.get("fast_dev_run"):
        best = getattr(trainer.checkpoint_callback, "best_model_path", "") or None
        results = trainer.test(model, datamodule=datamodule, ckpt_path=best or None, weights_only=False)
        for r in results:
            metrics.update({k: float(v) for k, v in r.items()})
    (output_dir / "metrics.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(metrics)))
    return metrics


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def main(cfg: DictConfig) -> float | None:
    metrics = train(cfg)
    value = metrics.get(cfg.get("optimized_metric"))
    if value is not None:
        log.info("%s = %.4f (%s)", cfg.optimized_metric, value, HydraConfig.get().runtime.output_dir)
    return value


if __name__ == "__main__":
    main()
