"""Coloured point clouds ``X = D(p) K^-1 p`` from a depth map and its intrinsics."""

from __future__ import annotations

import numpy as np
import torch

from ..geometry import backproject

__all__ = ["point_cloud"]


def point_cloud(
    depth: np.ndarray, K: np.ndarray, rgb: np.ndarray, max_depth: float | None = None, stride: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points ``X = D(p) K^-1 p`` (pixel centres at integer u, v) and their colours.

    Args:
        depth: (H, W) metres; K: (3, 3) at the same size; rgb: (H, W, 3) uint8.
        max_depth: drop points farther than this (sky); None keeps all.
        stride: keep every ``stride``-th pixel in u and v.

    Returns:
        points (N, 3) float32 and colours (N, 3) uint8, in row-major pixel order.
    """
    pts = backproject(torch.from_numpy(depth)[None, None].double(), torch.from_numpy(K)[None].double())
    pts = pts[0].permute(1, 2, 0).numpy()[::stride, ::stride]
    d, colors = depth[::stride, ::stride], rgb[::stride, ::stride]
    keep = np.isfinite(d) & (d > 0) & ((d <= max_depth) if max_depth is not None else True)
    return pts[keep].astype(np.float32), colors[keep]
