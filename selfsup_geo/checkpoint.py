"""Load a trained SelfSupGeoModule from a checkpoint written by ``selfsup_geo.train``.

A checkpoint carries the run's resolved config (key ``selfsup_geo_config``), so the nets are rebuilt exactly as
they were trained; the weights are then loaded strictly. Every failure names the file and what was expected.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

__all__ = ["CheckpointConfigError", "CheckpointError", "architecture_mismatch", "load_checkpoint", "load_module",
           "migrate_loss_config"]

CONFIG_KEY = "selfsup_geo_config"

# Loss options renamed since a checkpoint may have been written: (term, old option) -> its value as new options.
# The loss is not part of the weights, so a checkpoint whose stored loss spells an option its old way loads as
# if it had been trained with the new spelling (the same term: only the name changed).
RENAMED_LOSS_OPTIONS = {
    # 2026-12-18: L_DN's single fixed plane became a list of plane hypotheses (docs/losses.md, "Two plane hypotheses").
    ("depth_normal", "fronto_parallel_alternative"):
        lambda on: {"plane_alternatives": ["fronto_parallel"] if on else []},
}


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used: missing, unreadable, not ours, or of another architecture."""


class CheckpointConfigError(CheckpointError):
    """A checkpoint whose stored model or loss config no longer builds (an option renamed or removed since)."""


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a Lightning checkpoint as a dict (on the CPU), with a clear error for a missing or corrupt file."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r}: no such file")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means the same thing to the user
        raise CheckpointError(f"checkpoint {str(path)!r} cannot be read ({type(err).__name__}: {err}); "
                              "expected a .ckpt file written by selfsup_geo.train") from None
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        raise CheckpointError(f"checkpoint {str(path)!r} has no 'state_dict'; expected a Lightning checkpoint "
                              "written by selfsup_geo.train")
    return checkpoint


def architecture_mismatch(module: torch.nn.Module, state_dict: dict[str, torch.Tensor]) -> str | None:
    """Describe how ``state_dict`` differs from ``module``'s parameters (missing, unexpected, shapes), or None."""
    own = module.state_dict()
    missing = sorted(set(own) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(own))
    shapes = [f"{k}: checkpoint {tuple(state_dict[k].shape)} vs model {tuple(own[k].shape)}"
              for k in sorted(set(own) & set(state_dict)) if own[k].shape != state_dict[k].shape]
    if not (missing or unexpected or shapes):
        return None
    parts = []
    for label, items in (("missing", missing), ("unexpected", unexpected), ("shape mismatch", shapes)):
        if items:
            shown = ", ".join(items[:3]) + (f" (+{len(items) - 3} more)" if len(items) > 3 else "")
            parts.append(f"{len(items)} {label}: {shown}")
    return "; ".join(parts)


def migrate_loss_config(loss: DictConfig | dict) -> tuple[DictConfig, list[str]]:
    """``loss`` (a stored ``loss`` config) with the options of :data:`RENAMED_LOSS_OPTIONS` spelled the new way, and
    one line per option changed (empty when none was)."""
    cfg = OmegaConf.create(OmegaConf.to_container(OmegaConf.create(loss), resolve=True))
    changed = []
    for name, term in (cfg.get("terms") or {}).items():
        for (term_name, old), new in RENAMED_LOSS_OPTIONS.items():
            if name == term_name and term is not None and old in term:
                value = term.pop(old)
                replacement = new(value)
                if any(k in term for k in replacement):
                    raise CheckpointConfigError(f"loss term {name!r} has both the old option {old!r} and its new "
                                                f"form {sorted(replacement)}; keep one")
                term.update(replacement)
                changed.append(f"loss.terms.{name}.{old}={value} read as {replacement}")
    return cfg, changed


def load_module(path: str | Path, model_config: DictConfig | dict | None = None, device: str | torch.device = "cpu"):
    """Rebuild the module a checkpoint was trained with and load its weights (eval mode).

    Args:
        path: a ``.ckpt`` written by ``selfsup_geo.train``.
        model_config: the ``model`` and ``loss`` config to build instead of the stored one, as
            ``{"model": ..., "loss": ...}``; the weights must then fit it.
        device: where to put the module.

    Returns:
        ``(module, run_config)``: the SelfSupGeoModule and the run's config as a DictConfig.
    """
    checkpoint = load_checkpoint(path)
    stored = checkpoint.get(CONFIG_KEY)
    config = model_config if model_config is not None else stored
    if config is None:
        raise CheckpointError(f"checkpoint {str(path)!r} carries no '{CONFIG_KEY}' (not written by "
                              "selfsup_geo.train); pass the model config explicitly")
    cfg = OmegaConf.create(config) if not isinstance(config, DictConfig) else config
    for key in ("model", "loss"):
        if cfg.get(key) is None:
            raise CheckpointError(f"checkpoint {str(path)!r}: its config has no '{key}' section")
    if model_config is None:  # a stored loss from before an option's rename builds as the renamed one
        try:
            loss_cfg, changed = migrate_loss_config(cfg.loss)
        except CheckpointConfigError as err:
            raise CheckpointConfigError(f"checkpoint {str(path)!r}: {err}") from None
        if changed:
            cfg.loss = loss_cfg
            warnings.warn(f"checkpoint {str(path)!r}: " + "; ".join(changed), stacklevel=2)
    try:
        module = instantiate(cfg.model, loss=instantiate(cfg.loss))
    except Exception as err:  # noqa: BLE001
        raise CheckpointConfigError(f"checkpoint {str(path)!r}: the stored model config cannot be built "
                                    f"({type(err).__name__}: {err})") from None
    problem = architecture_mismatch(module, checkpoint["state_dict"])
    if problem:
        raise CheckpointError(f"checkpoint {str(path)!r} does not fit the model it is loaded into "
                              f"(another architecture?): {problem}")
    module.load_state_dict(checkpoint["state_dict"])
    module.run_config = OmegaConf.to_container(cfg, resolve=True)
    return module.to(device).eval(), cfg
