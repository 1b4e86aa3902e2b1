"""Parity with PyTorch: export one net, run the file on random inputs at several sizes, and fail when any
output differs from PyTorch by more than the tolerance."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch

from .errors import ExportError
from .formats import EXPORTERS, Runner
from .nets import NetSpec, random_inputs

__all__ = ["export_net", "parity_check"]

log = logging.getLogger(__name__)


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
