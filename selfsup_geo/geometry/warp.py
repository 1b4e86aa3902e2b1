"""View synthesis: sample a source view at the pixels where the target's depth and pose land.

    p' = K T_{tgt->src} D(p) K^-1 p            (paper, Sec. "Enforcing Multi-View Photometric Consistency")
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ._checks import check_map, check_matrix, check_same_hw
from .camera import backproject, project
from .memo import memoized
from .pose import transform_points_map

__all__ = ["inverse_warp", "project_to_source", "sample"]

_MIN_Z = 1e-3  # metres; points closer than this to the source camera plane are treated as behind it
_EDGE_TOL = 1e-3  # pixels; a point landing exactly on the border pixel must not drop out by rounding


@memoized
def project_to_source(depth: torch.Tensor, T_tgt_to_src: torch.Tensor, K: torch.Tensor):
    """Where each target pixel lands in the source view.

    Args:
        depth: (B, 1, H, W) target z-depth (0 = unknown, such pixels come out invalid).
        T_tgt_to_src: (B, 4, 4) transform from target to source camera.
        K: (B, 3, 3) intrinsics shared by both views.

    Returns:
        pixels (B, H, W, 2) in the source image as (u, v);
        points_src (B, 3, H, W) the target's points in source-camera coordinates;
        valid (B, 1, H, W) bool: in front of the source camera and inside its image.
    """
    check_map("depth", depth, 1)
    check_matrix("T_tgt_to_src", T_tgt_to_src, 4, batch=depth.shape[0])
    check_matrix("K", K, 3, batch=depth.shape[0])
    H, W = depth.shape[-2:]
    points_src = transform_points_map(T_tgt_to_src.expand(depth.shape[0], 4, 4), backproject(depth, K))
    z = points_src[:, 2:3]
    in_front = z > _MIN_Z
    # Points behind the camera project to garbage; push them to z = 1 before dividing, they stay masked.
    safe = torch.where(in_front, points_src, points_src.new_tensor([0.0, 0.0, 1.0]).view(1, 3, 1, 1))
    pixels, _ = project(safe, K)
    u, v = pixels[..., 0], pixels[..., 1]
    lo, hi_u, hi_v = -_EDGE_TOL, W - 1 + _EDGE_TOL, H - 1 + _EDGE_TOL
    in_view = ((u >= lo) & (u <= hi_u) & (v >= lo) & (v <= hi_v)).unsqueeze(1)
    return pixels, points_src, in_front & in_view


def sample(src: torch.Tensor, pixels: torch.Tensor, mode: str = "bilinear") -> torch.Tensor:
    """Bilinearly sample (B, C, H, W) ``src`` at (B, H', W', 2) pixel coordinates (u, v); zeros outside."""
    H, W = src.shape[-2:]
    scale = pixels.new_tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)])
    grid = pixels * scale - 1.0
    return F.grid_sample(src, grid, mode=mode, padding_mode="zeros", align_corners=True)


def inverse_warp(src: torch.Tensor, depth: torch.Tensor, T_tgt_to_src: torch.Tensor, K: torch.Tensor):
    """Synthesise the target view from ``src`` with the target depth and the relative pose.

    ``W(I_src, p')`` of the paper: bilinear sampling (Jaderberg et al.'s spatial transformer) of the source image
    at ``p' = K T D(p) K^-1 p``. Unlike kornia's ``warp_frame_depth`` it also returns where the result means
    something.

    Args:
        src: (B, C, H, W) source image (or any map: inverse depth, normals).
        depth: (B, 1, H, W) target z-depth.
        T_tgt_to_src: (B, 4, 4) target-to-source transform (stereo: ``T_left_to_right``; temporal: ``T_t_to_prev``).
        K: (B, 3, 3) intrinsics at this resolution.

    Returns:
        warped (B, C, H, W) and valid (B, 1, H, W) bool (landing in view and in front of the source camera).

    Example:
        >>> K = torch.tensor([[[50., 0., 8.], [0., 50., 6.], [0., 0., 1.]]])
        >>> img = torch.rand(1, 3, 12, 16)
        >>> warped, valid = inverse_warp(img, torch.full((1, 1, 12, 16), 5.0), torch.eye(4)[None], K)
        >>> bool(torch.allclose(warped, img, atol=1e-5)), bool(valid.all())
        (True, True)
    """
    check_map("src", src)
    check_same_hw(src=src, depth=depth)
    pixels, _, valid = project_to_source(depth, T_tgt_to_src, K)
    return sample(src, pixels), valid
