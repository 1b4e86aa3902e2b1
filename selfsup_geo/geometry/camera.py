"""Pinhole camera maths: back-projection, projection, and intrinsics that follow resizing and cropping.

Conventions: camera x right, y down, z forward; pixel centres at integer coordinates (u = column,
v = row), as in OpenCV and kornia, so ``grid_sample(..., align_corners=True)`` addresses them exactly.
"""

from __future__ import annotations

import functools

import torch
from kornia.geometry import create_meshgrid

from ._checks import check_map, check_matrix
from .memo import memoized

__all__ = ["backproject", "crop_intrinsics", "pixel_rays", "project", "resize_intrinsics", "scale_intrinsics"]


@memoized
def pixel_rays(K: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Rays ``X~(p) = K^-1 p`` of every pixel, with z = 1.

    One batched product of the inverse intrinsics with the homogeneous pixel grid (kornia's ``create_meshgrid``
    in pixel units, kept per size). For intrinsics without skew these are the values of kornia's
    ``depth_to_3d_v2`` of a unit depth to float rounding (tested), 6x faster at 128x416 than that call, which
    builds the grid and a channels-last map at every call (and the loss asks at every step and pyramid level);
    with skew they invert the whole K, as :func:`project` applies it (kornia's unprojection drops ``K01``: a
    round trip was 0.29 pixels off at a skew of 0.3). NCHW-contiguous: a permuted channels-last view would make
    every product with a (B, 1, H, W) map channels-last too (the result follows the rays), which puts the
    transforms' batched products and the per-component maths downstream on strided slow paths.

    Args:
        K: (B, 3, 3) intrinsics.

    Returns:
        (B, 3, H, W) rays.
    """
    check_matrix("K", K, 3)
    grid = _homogeneous_pixels(height, width, K.dtype, K.device)
    return (torch.linalg.inv(K) @ grid).view(K.shape[0], 3, height, width)


def _homogeneous_pixels(height: int, width: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """(3, H W) pixel coordinates (u, v, 1), row by row; kept per size, dtype and device (read only)."""
    if torch.compiler.is_compiling():  # a traced graph makes its own constants
        return _make_homogeneous_pixels(height, width, dtype, device)
    return _cached_homogeneous_pixels(height, width, dtype, torch.device(device))


def _make_homogeneous_pixels(height: int, width: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    uv = create_meshgrid(height, width, normalized_coordinates=False, device=device, dtype=dtype)  # (1, H, W, 2)
    uv = uv.reshape(height * width, 2).t()
    return torch.cat([uv, uv.new_ones(1, height * width)])


_cached_homogeneous_pixels = functools.lru_cache(maxsize=16)(_make_homogeneous_pixels)


@memoized
def backproject(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Camera-frame 3D point of every pixel: ``X(p) = D(p) K^-1 p``.

    Args:
        depth: (B, 1, H, W) z-depth.
        K: (B, 3, 3) intrinsics at the depth map's resolution.

    Returns:
        (B, 3, H, W) points.

    Example:
        >>> K = torch.tensor([[[100., 0., 2.], [0., 100., 1.], [0., 0., 1.]]])
        >>> backproject(torch.full((1, 1, 3, 5), 2.0), K)[0, :, 1, 2]
        tensor([0., 0., 2.])
    """
    check_map("depth", depth, 1)
    check_matrix("K", K, 3, batch=depth.shape[0])
    # D times kornia's rays K^-1 p (shared by every depth map of the same K and size inside shared_geometry):
    # the values of kornia's depth_to_3d_v2(depth, K), 4x faster forward + backward at 128x416 than that call,
    # which builds the rays again and returns a channels-last map; the product is NCHW-contiguous, so the
    # per-component maths downstream (normals, transforms) runs on unit-stride maps.
    return depth * pixel_rays(K, *depth.shape[-2:])


def project(points: torch.Tensor, K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Project camera-frame points to pixels: ``p = (K X)_{u,v} / (K X)_z``.

    The same pixels as kornia's ``project_points`` (to rounding; tested in float64), for intrinsics whose last row
    is (0, 0, 1), written as one batched matrix product and a division on unit-stride maps: kornia's takes a
    channels-last (B, H, W, 3) view and broadcasts K over every pixel, 2.6x slower forward + backward at
    128x416 on the CPU, and it is called by every warp of the loss (docs/benchmarks.md, "the loss's building
    blocks").

    Args:
        points: (B, 3, H, W) points.
        K: (B, 3, 3) intrinsics.

    Returns:
        pixels (B, H, W, 2) as (u, v), and z (B, 1, H, W). Pixels of points with z <= 0 are meaningless;
        callers mask them with ``z > 0`` (and give such points a safe z before projecting: there is no guard
        against a zero z here).
    """
    check_map("points", points, 3)
    check_matrix("K", K, 3, batch=points.shape[0])
    B, _, H, W = points.shape
    homogeneous = K.expand(B, 3, 3) @ points.reshape(B, 3, H * W)  # (B, 3, HW): z (u, v, 1)
    uv = homogeneous[:, :2] / homogeneous[:, 2:3]
    return uv.transpose(1, 2).reshape(B, H, W, 2), points[:, 2:3]


def scale_intrinsics(K: torch.Tensor, sx: float, sy: float) -> torch.Tensor:
    """Intrinsics after resizing an image by factors (sx, sy) (new size / old size).

    With integer pixel centres and the resampling of cv2.resize / ``F.interpolate(align_corners=False)``,
    a pixel edge at ``u - 1/2`` maps to ``s (u + 1/2) - 1/2``, so ``f' = s f`` and ``c' = s (c + 1/2) - 1/2``.

    Args:
        K: (B, 3, 3) or (3, 3) intrinsics.
    """
    out = K.clone()
    out[..., 0, 0] = K[..., 0, 0] * sx
    out[..., 0, 1] = K[..., 0, 1] * sx
    out[..., 1, 1] = K[..., 1, 1] * sy
    out[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
    out[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
    return out


def resize_intrinsics(K: torch.Tensor, old_hw: tuple[int, int], new_hw: tuple[int, int]) -> torch.Tensor:
    """Intrinsics for an image resized from ``old_hw`` = (H, W) to ``new_hw``; see :func:`scale_intrinsics`."""
    return scale_intrinsics(K, new_hw[1] / old_hw[1], new_hw[0] / old_hw[0])


def crop_intrinsics(K: torch.Tensor, top: int, left: int) -> torch.Tensor:
    """Intrinsics after cropping an image so that pixel (left, top) becomes (0, 0)."""
    out = K.clone()
    out[..., 0, 2] = K[..., 0, 2] - left
    out[..., 1, 2] = K[..., 1, 2] - top
    return out
