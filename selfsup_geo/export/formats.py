"""The two file formats: ONNX (torch's dynamo exporter, run back with onnxruntime) and TorchScript
(``torch.jit.trace``, loaded back with ``torch.jit.load``). Each exporter writes the file and returns a
:data:`Runner` of the file as loaded back."""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from .errors import ExportError
from .nets import NetSpec

__all__ = ["EXPORTERS", "FORMATS", "Runner", "export_onnx", "export_torchscript"]

FORMATS = {"onnx": ".onnx", "torchscript": ".pt"}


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
