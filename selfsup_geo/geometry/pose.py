"""Rigid transforms: 6-vector poses, inversion, the stereo transform.

Poses are 4x4 matrices named ``T_a_to_b``: they map a point's coordinates in camera a to camera b,
``X_b = R X_a + t``. A 6-vector pose is ``[t, omega]``: translation, then axis-angle rotation.
"""

from __future__ import annotations

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix
from kornia.geometry.linalg import inverse_transformation

from .memo import memoized

__all__ = ["invert_pose", "pose_vec_to_mat", "stereo_transform", "transform_points_map"]


def pose_vec_to_mat(vec: torch.Tensor) -> torch.Tensor:
    """Turn se3-style 6-vectors ``[t, omega]`` into 4x4 rigid transforms.

    The rotation is ``exp([omega]_x)`` by Rodrigues' formula (kornia), the translation is taken as is,
    which is how the paper's PoseNet output is used (6 parameters, rotation and translation).

    Args:
        vec: (B, 6) translation (tx, ty, tz) then axis-angle rotation (wx, wy, wz) in radians.

    Returns:
        (B, 4, 4) transforms, differentiable in all six inputs (also at zero rotation).

    Example:
        >>> pose_vec_to_mat(torch.zeros(2, 6)).shape
        torch.Size([2, 4, 4])
    """
    if vec.dim() != 2 or vec.shape[-1] != 6:
        raise ValueError(f"pose vector must have shape (B, 6) as [t, omega], got {tuple(vec.shape)}")
    rot = axis_angle_to_rotation_matrix(vec[:, 3:])
    top = torch.cat([rot, vec[:, :3, None]], dim=2)  # (B, 3, 4)
    bottom = vec.new_tensor([0.0, 0.0, 0.0, 1.0]).expand(vec.shape[0], 1, 4)
    return torch.cat([top, bottom], dim=1)


@memoized
def invert_pose(T: torch.Tensor) -> torch.Tensor:
    """Invert rigid transforms: (B, 4, 4) ``T_a_to_b`` -> ``T_b_to_a`` (uses R^T, not a general inverse)."""
    return inverse_transformation(T)


def stereo_transform(baseline: float | torch.Tensor, batch_size: int = 1, dtype=torch.float32, device=None):
    """The left-to-right stereo transform ``T_left_to_right``: translation (-baseline, 0, 0).

    A point at X in the left camera is at X - baseline along x in the right camera, which sits
    ``baseline`` metres to the right (KITTI: about 0.54 m).

    Args:
        baseline: scalar or (B,) baseline in metres, positive for a right camera on the right.
        batch_size: B when ``baseline`` is a scalar.

    Returns:
        (B, 4, 4) transforms.
    """
    b = torch.as_tensor(baseline, dtype=dtype, device=device).reshape(-1)
    if b.numel() == 1:
        b = b.expand(batch_size)
    T = torch.eye(4, dtype=dtype, device=device).repeat(b.shape[0], 1, 1)
    T[:, 0, 3] = -b
    return T


def transform_points_map(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Apply (B, 4, 4) transforms to a (B, 3, H, W) map of points, returning (B, 3, H, W)."""
    B, _, H, W = points.shape
    flat = points.reshape(B, 3, H * W)
    out = T[:, :3, :3] @ flat + T[:, :3, 3:]
    return out.reshape(B, 3, H, W)
