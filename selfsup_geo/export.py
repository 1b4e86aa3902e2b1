"""Export the nets for deployment: ``python -m selfsup_geo.export ckpt_path=... format=onnx|torchscript``.

Each net becomes one file with dynamic batch, height and width (any size the encoder accepts):

- ``depth_net``: ``image`` (B, 3, H, W) float32 RGB in [0, 1] -> ``inv_depth`` (B, 1, H, W), the finest scale
  (depth in metres = 1 / (inv_depth + 1e-4));
- ``normal_net``: ``image`` -> ``normals`` (B, 3, H, W), unit, camera frame (x right, y down, z forward);
- ``pose_net``: ``image_t``, ``image_prev`` -> ``T_t_to_prev`` (B, 4, 4) and ``pose_vec`` (B, 6) = [t, omega].

After every export the file is loaded back (onnxruntime, or ``torch.jit.load``) and run on random inputs at
two resolutions; the export fails when any output differs from PyTorch by more than ``parity.tolerance``.
``manifest_<format>.json`` beside the files records the inputs, outputs and the measured differences.

ONNX uses torch's dynamo exporter (``torch.export`` + onnxscript): the TorchScript-based exporter is
deprecated in torch 2.13. TorchScript files come from ``torch.jit.trace``; the nets' Python-level input
checks are frozen in the trace, while sizes taken from tensors (the decoder's upsampling targets) stay
dynamic.
"""

from __future__ import annotations

import json
import logging
import warnings
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, ListConfig, OmegaConf
from torch import nn

from .checkpoint import CheckpointError, load_module
from .config import CONFIG_DIR

__all__ = [
    "FORMATS",
    "NETS",
    "ExportError",
    "FinestScale",
    "NetSpec",
    "deployable_nets",
    "export",
    "export_net",
    "parity_check",
]

log = logging.getLogger(__name__)

FORMATS = {"onnx": ".onnx", "torchscript": ".pt"}
NETS = ("depth", "normal", "pose")


class ExportError(RuntimeError):
    """An export that cannot be done or does not reproduce PyTorch: the message says which net and why."""


# ---- what is exported --------------------------------------------------------------------------------------


class FinestScale(nn.Module):
    """A DepthNet / NormalNet reduced to its finest-scale output, (B, C, H, W)."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net
        scales = tuple(getattr(net, "scales", (0,)))
        # With several scales the outputs come in the order of ``scales``.
        self.index = scales.index(min(scales))
        self.several = len(scales) > 1

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        out = self.net(image)
        return out[self.index] if self.several else out


class Pose(nn.Module):
    """PoseNet with named inputs: (image_t, image_prev) -> (T_t_to_prev (B, 4, 4), pose_vec (B, 6))."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, image_t: torch.Tensor, image_prev: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net(image_t, image_prev)


@dataclass
class NetSpec:
    """One net to export: its module (eval mode) and the names of its inputs and outputs."""

    name: str
    module: nn.Module
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]


def deployable_nets(module, names: list[str] | None = None) -> list[NetSpec]:
    """The nets of a SelfSupGeoModule to export; ``names`` from :data:`NETS`, None for every net it has."""
    available = {
        "depth": NetSpec("depth_net", FinestScale(module.depth_net), ("image",), ("inv_depth",)),
        "pose": NetSpec(
            "pose_net", Pose(module.pose_net), ("image_t", "image_prev"), ("T_t_to_prev", "pose_vec")
        ),
    }
    if module.normal_net is not None:
        available["normal"] = NetSpec("normal_net", FinestScale(module.normal_net), ("image",), ("normals",))
    for spec in available.values():
        spec.module.eval()
    if names is None:
        return [available[n] for n in NETS if n in available]
    unknown = [n for n in names if n not in NETS]
    if unknown or not names:
        raise ExportError(f"nets={list(names)}: unknown {unknown or 'empty list'}; choose from {list(NETS)}")
    if "normal" in names and "normal" not in available:
        raise ExportError("nets includes 'normal', but this checkpoint's model has no NormalNet")
    return [available[n] for n in names]


def random_inputs(spec: NetSpec, batch: int, height: int, width: int, seed: int) -> tuple[torch.Tensor, ...]:
    """Uniform [0, 1) images, one (batch, 3, height, width) tensor per input of the net."""
    generator = torch.Generator().manual_seed(seed)
    return tuple(torch.rand(batch, 3, height, width, generator=generator) for _ in spec.inputs)


# ---- the two formats ---------------------------------------------------------------------------------------


@contextmanager
def _quiet_loggers(*names: str):
    """Keep the exporter's optimisation chatter (INFO per rewritten node) out of the user's log."""
    loggers = [logging.getLogger(n) for n in names]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


Runner = Callable[[tuple[torch.Tensor, ...]], list[np.ndarray]]


def export_onnx(spec: NetSpec, path: Path, example: tuple[torch.Tensor, ...], opset: int) -> Runner:
    """Write ``spec`` as ONNX with dynamic batch/height/width; return an onnxruntime runner of the file."""
    try:
        import onnxruntime
        import onnxscript  # noqa: F401 - the dynamo exporter needs it
    except ImportError as err:
        raise ExportError(
            f"format=onnx needs onnx, onnxscript and onnxruntime ({err}); "
            "install them with: pip install 'selfsup_geo[export]'"
        ) from None
    batch, height, width = (torch.export.Dim(n) for n in ("batch", "height", "width"))
    dynamic = {name: {0: batch, 2: height, 3: width} for name in spec.inputs}
    try:
        with warnings.catch_warnings(), _quiet_loggers("torch.onnx", "onnxscript", "onnx_ir"):
            warnings.simplefilter("ignore")
            torch.onnx.export(
                spec.module,
                example,
                str(path),
                dynamo=True,
                input_names=list(spec.inputs),
                output_names=list(spec.outputs),
                dynamic_shapes=dynamic,
                opset_version=opset,
                external_data=False,
                verbose=False,
            )
    except Exception as err:
        raise ExportError(
            f"ONNX export of {spec.name} failed ({type(err).__name__}: {str(err)[:2000]})"
        ) from err
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])

    def run(inputs: tuple[torch.Tensor, ...]) -> list[np.ndarray]:
        return session.run(list(spec.outputs), {n: x.numpy() for n, x in zip(spec.inputs, inputs)})

    return run


def export_torchscript(
    spec: NetSpec, path: Path, example: tuple[torch.Tensor, ...], opset: int | None = None
) -> Runner:
    """Trace ``spec`` to TorchScript and save it; return a runner of the file loaded back."""
    with warnings.catch_warnings():
        # The TracerWarnings are about the nets' input checks, which are constant for valid inputs.
        warnings.simplefilter("ignore")
        with torch.no_grad():
            traced = torch.jit.trace(spec.module, example, check_trace=False)
        traced.save(str(path))
        loaded = torch.jit.load(str(path), map_location="cpu").eval()

    def run(inputs: tuple[torch.Tensor, ...]) -> list[np.ndarray]:
        with torch.no_grad():
            out = loaded(*inputs)
        return [t.numpy() for t in (out if isinstance(out, tuple) else (out,))]

    return run


EXPORTERS = {"onnx": export_onnx, "torchscript": export_torchscript}


def parity_check(spec: NetSpec, run: Runner, sizes: list[tuple[int, int, int]], seed: int = 0) -> list[dict]:
    """Max |exported - PyTorch| per output, on random inputs of each (batch, height, width) in ``sizes``."""
    results = []
    for i, (b, h, w) in enumerate(sizes):
        inputs = random_inputs(spec, b, h, w, seed + i)
        with torch.no_grad():
            expected = spec.module(*inputs)
        expected = expected if isinstance(expected, tuple) else (expected,)
        got = run(inputs)
        diffs = {}
        for name, e, g in zip(spec.outputs, expected, got):
            if tuple(g.shape) != tuple(e.shape):
                raise ExportError(
                    f"{spec.name}: output {name!r} has shape {tuple(g.shape)} at input "
                    f"{(b, 3, h, w)}, PyTorch gives {tuple(e.shape)}"
                )
            diffs[name] = float(np.abs(g.astype(np.float64) - e.numpy().astype(np.float64)).max())
        results.append({"input": [b, 3, h, w], "max_abs_diff": diffs})
    return results


def export_net(
    spec: NetSpec,
    fmt: str,
    path: Path,
    example: tuple[torch.Tensor, ...],
    sizes: list[tuple[int, int, int]],
    tolerance: float,
    seed: int = 0,
    opset: int = 18,
) -> dict:
    """Export one net, load the file back, and compare it with PyTorch at ``sizes`` (batch, height, width).

    Returns:
        its manifest entry (file, input and output names, per-size max abs differences, the worst).

    Raises:
        ExportError: the export failed, or some output differs from PyTorch by more than ``tolerance``.
    """
    run = EXPORTERS[fmt](spec, path, example, opset)
    checks = parity_check(spec, run, sizes, seed)
    worst = max(v for c in checks for v in c["max_abs_diff"].values())
    log.info(
        "%s -> %s: max |%s - PyTorch| = %.3g over inputs %s",
        spec.name,
        path,
        fmt,
        worst,
        ", ".join("x".join(map(str, c["input"])) for c in checks),
    )
    if not worst <= tolerance:  # also catches NaN
        raise ExportError(
            f"{spec.name}: the {fmt} export differs from PyTorch by {worst:.3g} > tolerance "
            f"{tolerance:g} ({path})"
        )
    return {
        "file": path.name,
        "inputs": list(spec.inputs),
        "outputs": list(spec.outputs),
        "parity": checks,
        "max_abs_diff": worst,
    }


# ---- the command -------------------------------------------------------------------------------------------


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


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="export")
def main(cfg: DictConfig) -> None:
    try:
        export(cfg)
    except (ExportError, CheckpointError) as err:
        raise SystemExit(f"selfsup_geo.export: {err}") from None


if __name__ == "__main__":
    main()
