"""The nets' memory layout: NHWC-strided (channels_last) convolutions, NCHW-contiguous maps for the loss.

oneDNN's CPU convolutions run forward + backward in about 0.6x the time on NHWC-strided weights and inputs
(docs/benchmarks.md, "Speed: a training step"); the loss works on per-component channel planes, which want NCHW.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

__all__ = ["nets_to_channels_last", "run_channels_last"]


def nets_to_channels_last(*nets: nn.Module | None) -> None:
    """Store the 4-D weights of every given net (None: skipped) NHWC-strided, in place."""
    for net in nets:
        if net is not None:
            net.to(memory_format=torch.channels_last)


def _nchw(out: Any) -> Any:
    """A net's output (a tensor, or tuples and lists of them) with every tensor NCHW-contiguous."""
    if torch.is_tensor(out):
        return out.contiguous()
    if isinstance(out, (list, tuple)):
        return type(out)(_nchw(x) for x in out)
    return out


def run_channels_last(net: nn.Module, *images: torch.Tensor) -> Any:
    """``net(*images)`` on NHWC-strided inputs, with its maps returned NCHW-contiguous."""
    return _nchw(net(*(x.contiguous(memory_format=torch.channels_last) for x in images)))
