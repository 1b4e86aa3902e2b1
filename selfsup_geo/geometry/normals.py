"""Surface normals from depth (mean cross product) and rotation of normal maps.

Normals are unit, in the camera frame, and face the camera: ``<N, X> < 0`` for a visible point X, so a
fronto-parallel plane has N = (0, 0, -1). (kornia's ``depth_to_normals`` returns the opposite sign.)
"""

from __future__ import annotations

import torch

from ._checks import check_map, check_matrix
from .camera import backproject

__all__ = ["neighbour_differences", "normals_from_depth", "orient_to_camera", "rotate_normals", "unit_vectors"]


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


def neighbour_differences(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """``x(q) - x(p)`` of a (B, C, H, W) map for q the right, lower, left and upper neighbour, each (B, C, H, W),
    with replicated borders: where q would lie outside the map the difference is 0.

    The same values as differences of ``F.pad(x, (1, 1, 1, 1), mode="replicate")`` against its centre, written
    as forward differences concatenated with zeros, for two reasons:

    - ``torch.compile`` (inductor, torch 2.13) runs the replicate pad's backward as the ATen kernel
      ``replication_pad2d_backward``, which returns the gradient in its input's memory format while its meta
      kernel promises a contiguous one: on a channels-last map (a permuted (B, H, W, 3) view, as the
      back-projected points were before :func:`~selfsup_geo.geometry.backproject` made them contiguous) the
      compiled backward stops with "expected size 3==3, stride 1==832". Slices and ``cat`` compile on any layout.
    - A border difference ``x(p) - x(p)`` is zero but still carries gradients, ``+g`` and ``-g`` into x(p). In
      :func:`normals_from_depth` ``g`` is the gradient of a cross product with a zero vector normalised with
      ``1 / eps`` (1e8), so the two cancel only to rounding: in float32 the border pixels' gradients carried
      noise of the size of the gradient itself. A constant zero carries no gradient, which is the exact value
      of the old formulation's gradient (tests/test_compile.py).
    """
    dx = x[..., :, 1:] - x[..., :, :-1]  # (B, C, H, W-1): x(p + right) - x(p)
    dy = x[..., 1:, :] - x[..., :-1, :]  # (B, C, H-1, W)
    zx = x.new_zeros(*x.shape[:-1], 1)
    zy = x.new_zeros(*x.shape[:-2], 1, x.shape[-1])
    return (torch.cat([dx, zx], -1), torch.cat([dy, zy], -2),
            torch.cat([zx, -dx], -1), torch.cat([zy, -dy], -2))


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
    camera (``<N, X> <= 0``). Borders replicate their neighbours, so the missing pairs there contribute nothing
    (:func:`neighbour_differences`: their differences are exact zeros, not ``X(p) - X(p)``).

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
    right, down, left, up = (d.unbind(1) for d in neighbour_differences(points))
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
