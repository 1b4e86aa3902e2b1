"""Inverse depth to depth, as the paper converts its DepthNet output."""

from __future__ import annotations

import torch

from .memo import memoized

__all__ = ["INV_DEPTH_EPS", "inv_depth_to_depth"]

INV_DEPTH_EPS = 1e-4  # the paper: D = 1 / (D_inv + 10^-4), so a zero inverse depth is 10 km away, not infinity


@memoized
def inv_depth_to_depth(inv_depth: torch.Tensor) -> torch.Tensor:
    """``D = 1 / (D_inv + 1e-4)`` for any shape."""
    return 1.0 / (inv_depth + INV_DEPTH_EPS)
