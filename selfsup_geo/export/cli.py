"""The command ``python -m selfsup_geo.export`` (conf/export.yaml): check the config, export every chosen net,
write ``manifest_<format>.json`` and the config beside the files."""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, ListConfig, OmegaConf

from ..checkpoint import CheckpointError, load_module
from ..config import CONFIG_DIR
from .errors import ExportError
from .formats import FORMATS
from .nets import deployable_nets, random_inputs
from .parity import export_net

__all__ = ["default_output", "export", "main"]


def _parity_sizes(cfg: DictConfig, height: int, width: int) -> list[tuple[int, int, int]]:
    sizes = cfg.parity.get("sizes")
    if sizes is None:
        # The export size, and a larger one whose sides are not multiples of the encoder's stride.
        return [(1, height, width), (2, height + height // 2 + 3, width + width // 2 + 5)]
    out = []
    for s in sizes:
        if not isinstance(s, (list, tuple, ListConfig)) or len(s) != 3 or not all(int(v) > 0 for v in s):
            raise ExportError(
                f"parity.sizes entry {s!r}: expected [batch, height, width] of positive integers"
            )
        out.append(tuple(int(v) for v in s))
    if len({(h, w) for _, h, w in out}) < 2:
        raise ExportError(
            f"parity.sizes={out}: give at least two different resolutions, so that the dynamic "
            "height and width are checked"
        )
    return out


def default_output(ckpt_path: str) -> Path:
    """``<run dir>/export`` for ``<run dir>/checkpoints/x.ckpt``, else ``export`` beside the checkpoint."""
    ckpt = Path(ckpt_path).expanduser()
    return (ckpt.parent.parent if ckpt.parent.name == "checkpoints" else ckpt.parent) / "export"


def export(cfg: DictConfig) -> dict:
    """Export the configured nets (conf/export.yaml) and check them; returns the manifest."""
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise ExportError(f"mandatory value(s) not set: {', '.join(missing)} (e.g. {missing[0]}=...)")
    fmt = str(cfg.format)
    if fmt not in FORMATS:
        raise ExportError(f"format={fmt!r}: choose one of {', '.join(FORMATS)}")
    module, run_cfg = load_module(cfg.ckpt_path, device="cpu")
    names = list(cfg.nets) if cfg.get("nets") is not None else None
    specs = deployable_nets(module, names)
    data = run_cfg.get("data") or {}
    height, width = (
        int(cfg.get("height") or data.get("height") or 0),
        int(cfg.get("width") or data.get("width") or 0),
    )
    if height <= 0 or width <= 0:
        raise ExportError("the checkpoint's config has no data.height/data.width; give height=... width=...")
    sizes = _parity_sizes(cfg, height, width)
    tolerance = float(cfg.parity.tolerance)
    if not tolerance >= 0:
        raise ExportError(f"parity.tolerance={cfg.parity.tolerance!r}: expected a number >= 0")
    out_dir = Path(str(cfg.output)).expanduser() if cfg.get("output") else default_output(cfg.ckpt_path)
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = {
        "checkpoint": str(cfg.ckpt_path),
        "format": fmt,
        "torch": torch.__version__,
        "opset": int(cfg.opset) if fmt == "onnx" else None,
        "export_size": [height, width],
        "input_range": "float32 RGB in [0, 1], (B, 3, H, W)",
        "tolerance": tolerance,
        "nets": {},
    }
    manifest_path = out_dir / f"manifest_{fmt}.json"
    for spec in specs:
        example = random_inputs(spec, 2, height, width, int(cfg.parity.seed))
        try:
            manifest["nets"][spec.name] = export_net(
                spec,
                fmt,
                out_dir / f"{spec.name}{FORMATS[fmt]}",
                example,
                sizes,
                tolerance,
                int(cfg.parity.seed),
                int(cfg.opset),
            )
        except ExportError as err:
            manifest["failed"] = {spec.name: str(err)}
            manifest_path.write_text(json.dumps(manifest, indent=1))
            raise
    manifest_path.write_text(json.dumps(manifest, indent=1))
    (out_dir / f"export_{fmt}_config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    return manifest


def _main(cfg: DictConfig) -> None:
    try:
        export(cfg)
    except (ExportError, CheckpointError) as err:
        raise SystemExit(f"selfsup_geo.export: {err}") from None


# Hydra names the job after the task function's module: "export", as before the package (``--help`` says
# "export is powered by Hydra"; ${hydra.job.name} is "export"), not "cli". conf/ is found by absolute path.
_main.__module__ = __package__
main = hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="export")(_main)
