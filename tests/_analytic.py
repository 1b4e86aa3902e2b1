"""Analytic scenes with exact answers: textured planes rendered by ray casting, in float64."""

from __future__ import annotations

import math

import torch


def kitti_like_K(height: int, width: int, batch: int = 1, dtype=torch.float64) -> torch.Tensor:
    """KITTI's normalised intrinsics (fx 0.58 W, fy 1.92 H, centre at the middle) at (height, width)."""
    K = torch.tensor([[0.58 * width, 0.0, 0.5 * width], [0.0, 1.92 * height, 0.5 * height], [0.0, 0.0, 1.0]],
                     dtype=dtype)
    return K.expand(batch, 3, 3).clone()


def rays(K: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(3, H, W) rays K^-1 p of integer pixel centres, computed without the code under test."""
    v, u = torch.meshgrid(torch.arange(height, dtype=K.dtype), torch.arange(width, dtype=K.dtype), indexing="ij")
    fx, fy, cx, cy = K[0, 0, 0], K[0, 1, 1], K[0, 0, 2], K[0, 1, 2]
    return torch.stack([(u - cx) / fx, (v - cy) / fy, torch.ones_like(u)])


def plane_normal(tilt_deg: float = 0.0, yaw_deg: float = 0.0, dtype=torch.float64) -> torch.Tensor:
    """Unit camera-facing normal: (0, 0, -1) tilted about x by ``tilt_deg`` and about y by ``yaw_deg``."""
    a, b = math.radians(tilt_deg), math.radians(yaw_deg)
    n = torch.tensor([math.sin(b) * math.cos(a), -math.sin(a), -math.cos(a) * math.cos(b)], dtype=dtype)
    return n / n.norm()


def texture(points: torch.Tensor, normal: torch.Tensor, freq: float = 1.5) -> torch.Tensor:
    """A smooth RGB texture anchored on the plane: (3, H, W) points -> (3, H, W) colours in [0, 1]."""
    helper = torch.tensor([0.0, 1.0, 0.0], dtype=points.dtype)
    if abs(float(normal @ helper)) > 0.9:
        helper = torch.tensor([1.0, 0.0, 0.0], dtype=points.dtype)
    e1 = torch.linalg.cross(normal, helper)
    e1 = e1 / e1.norm()
    e2 = torch.linalg.cross(normal, e1)
    s = torch.einsum("c,chw->hw", e1, points)
    t = torch.einsum("c,chw->hw", e2, points)
    chans = [0.5 + 0.25 * torch.sin(freq * s + ph) + 0.2 * torch.cos(0.7 * freq * t - ph) for ph in (0.0, 1.0, 2.0)]
    return torch.stack(chans)


def render_plane(normal: torch.Tensor, dist: float, K: torch.Tensor, height: int, width: int,
                 T_ref_to_cam: torch.Tensor | None = None, freq: float = 1.5):
    """Render the plane ``<n, X> + dist = 0`` (in reference-camera coordinates) from a camera.

    Args:
        T_ref_to_cam: (4, 4) pose of the rendering camera; identity renders the reference camera.

    Returns:
        image (1, 3, H, W) with the texture anchored in reference coordinates, depth (1, 1, H, W) z in the
        rendering camera (0 where the plane is behind it).
    """
    T = torch.eye(4, dtype=K.dtype) if T_ref_to_cam is None else T_ref_to_cam.to(K.dtype)
    R, t = T[:3, :3], T[:3, 3]
    n_cam = R @ normal
    d_cam = dist - float(n_cam @ t)
    r = rays(K, height, width)
    z = -d_cam / torch.einsum("c,chw->hw", n_cam, r)
    z = torch.where(z > 0, z, torch.zeros_like(z))
    points_cam = r * z
    points_ref = torch.einsum("ij,jhw->ihw", R.T, points_cam - t.view(3, 1, 1))
    return texture(points_ref, normal, freq)[None], z[None, None]


def inverse_depth_of_plane(normal: torch.Tensor, dist: float, K: torch.Tensor, height: int, width: int):
    """(1, 1, H, W) exact inverse depth of the plane: 1/z = -<n, K^-1 p> / dist, affine in the pixel."""
    return (-torch.einsum("c,chw->hw", normal, rays(K, height, width)) / dist)[None, None]


def plane_sequence(height: int = 32, width: int = 96, tilt: float = 35.0, yaw: float = 15.0, dist: float = 6.0,
                   motion=(0.05, 0.01, -0.8, 0.01, 0.03, -0.004), baseline: float = 0.54, freq: float = 1.5):
    """Two consecutive stereo pairs of a textured plane with the exact predictions a perfect net would make.

    Returns a dict with the batch keys (``image``, ``image_stereo``, ``image_prev``, ``K``, ``T_stereo``,
    ``T_t_to_prev``) and exact ``inv_depth``, ``inv_depth_prev``, ``normals``, ``normals_prev`` in float64,
    where inverse depths are stored so that ``1 / (inv_depth + 1e-4)`` is the true depth.
    """
    from selfsup_geo.geometry import pose_vec_to_mat, stereo_transform

    K = kitti_like_K(height, width)
    n = plane_normal(tilt, yaw)
    T_stereo = stereo_transform(baseline, dtype=torch.float64)
    T_prev = pose_vec_to_mat(torch.tensor([motion], dtype=torch.float64))
    image, depth = render_plane(n, dist, K, height, width, freq=freq)
    image_stereo, _ = render_plane(n, dist, K, height, width, T_ref_to_cam=T_stereo[0], freq=freq)
    image_prev, depth_prev = render_plane(n, dist, K, height, width, T_ref_to_cam=T_prev[0], freq=freq)
    n_prev = T_prev[0, :3, :3] @ n
    return {
        "image": image, "image_stereo": image_stereo, "image_prev": image_prev, "K": K,
        "T_stereo": T_stereo, "T_t_to_prev": T_prev,
        "inv_depth": 1.0 / depth - 1e-4, "inv_depth_prev": 1.0 / depth_prev - 1e-4,
        "normals": n.view(1, 3, 1, 1).expand(1, 3, height, width).clone(),
        "normals_prev": n_prev.view(1, 3, 1, 1).expand(1, 3, height, width).clone(),
    }
