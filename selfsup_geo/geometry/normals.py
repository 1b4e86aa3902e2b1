"""Surface normals from depth (mean cross product) and rotation of normal maps.

Normals are unit, in the camera frame, and face the camera: ``<N, X> < 0`` for a visible point X, so a
fronto-parallel plane has N = (0, 0, -1). (kornia's ``depth_to_normals`` returns the opposite sign.)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ._checks import check_map, check_matrix
from .camera import backproject

__all__ = ["normals_from_depth", "orient_to_camera", "rotate_normals", "unit_vectors"]


def unit_vectors(x: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """``x / max(|x|, eps)`` along dim 1 of a (B, C, H, W) map, like ``F.normalize(x, dim=1, eps=eps)``.

    Written as a sum of squares and ``rsqrt`` because torch's CPU vector norm over the channel dimension of an
    NCHW map is 10-20x slower than this (benchmarks/bench_loss.py); the values and gradients are the same.
    """
    return x * x.pow(2).sum(1, keepdim=True).clamp_min(eps * eps).rsqrt()


def orient_to_camera(normals: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Flip (B, 3, H, W) normals so that ``<N, X> <= 0`` against the (B, 3, H, W) points they belong to."""
    facing_away = (normals * points).sum(1, keepdim=True) > 0
    return torch.where(facing_away, -normals, normals)


def _cross(a: tuple[torch.Tensor, ...], b: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
    """``a x b`` of vectors given as their three component maps (B, H, W)."""
    ax, ay, az = a
    bx, by, bz = b
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


def _inv_norm(x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, eps: float) -> torch.Tensor:
    """``1 / max(|(x, y, z)|, eps)`` of component maps, as :func:`unit_vectors` scales."""
    return (x * x + y * y + z * z).clamp_min(eps * eps).rsqrt()


def normals_from_depth(depth: torch.Tensor, K: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Normals of a depth map by the mean cross product (Jia et al.; used by Yang et al. and this paper's L_N).

    Back-project every pixel, take the four pairs of neighbour differences around it (right-down, down-left,
    left-up, up-right), normalise each cross product, sum them, normalise, and turn the result to face the
    camera (``<N, X> <= 0``). Borders replicate their neighbours, so the missing pairs there contribute nothing.

    The vectors are handled as separate (B, H, W) component maps: torch's ``linalg.cross`` and vector norms over
    the channel dimension of an NCHW map are several times slower on the CPU than these products of components
    (benchmarks/bench_kernels.py); the values are the same.

    Args:
        depth: (B, 1, H, W) z-depth.
        K: (B, 3, 3) intrinsics at the depth map's resolution.

    Returns:
        (B, 3, H, W) unit normals facing the camera; differentiable with respect to ``depth``.

    Example:
        >>> K = torch.tensor([[[50., 0., 8.], [0., 50., 6.], [0., 0., 1.]]])
        >>> n = normals_from_depth(torch.full((1, 1, 12, 16), 4.0), K)
        >>> bool(torch.allclose(n[0, :, 5, 5], torch.tensor([0., 0., -1.])))
        True
    """
    check_map("depth", depth, 1)
    check_matrix("K", K, 3, batch=depth.shape[0])
    points = backproject(depth, K)
    padded = F.pad(points, (1, 1, 1, 1), mode="replicate")
    centre = padded[:, :, 1:-1, 1:-1]
    right = (padded[:, :, 1:-1, 2:] - centre).unbind(1)
    down = (padded[:, :, 2:, 1:-1] - centre).unbind(1)
    left = (padded[:, :, 1:-1, :-2] - centre).unbind(1)
    up = (padded[:, :, :-2, 1:-1] - centre).unbind(1)
    sx = sy = sz = 0.0
    for a, b in ((right, down), (down, left), (left, up), (up, right)):
        nx, ny, nz = _cross(a, b)
        inv = _inv_norm(nx, ny, nz, eps)
        sx, sy, sz = sx + nx * inv, sy + ny * inv, sz + nz * inv
    X, Y, Z = points.unbind(1)
    scale = _inv_norm(sx, sy, sz, eps)
    scale = torch.where(sx * X + sy * Y + sz * Z > 0, -scale, scale)  # face the camera
    return torch.stack([sx * scale, sy * scale, sz * scale], 1)


def rotate_normals(normals: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """Rotate a (B, 3, H, W) normal map by (B, 3, 3) rotations (or the rotation part of (B, 4, 4) poses).

    Normals are directions, so only the rotation applies: a normal in frame a becomes ``R_a_to_b N`` in frame b.
    """
    check_map("normals", normals, 3)
    R = R[:, :3, :3]
    B, _, H, W = normals.shape
    return (R.expand(B, 3, 3) @ normals.reshape(B, 3, H * W)).reshape(B, 3, H, W)
