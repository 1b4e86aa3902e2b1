"""L_DC and L_NC: predicted depth and normals at t-1, moved into frame t with the predicted pose, must agree
with the predictions at t (paper, Sec. "Enforcing Temporal Consistency of Predicted Geometry")."""

from __future__ import annotations

import torch

from ..geometry import (
    INV_DEPTH_EPS,
    inv_depth_to_depth,
    invert_pose,
    pixel_rays,
    project_to_source,
    rotate_normals,
    sample,
)
from ..geometry._checks import check_map, check_matrix, check_same_hw
from .base import LossTerm, TermOutput, channel_l1, masked_mean, register_term

__all__ = [
    "DepthTemporalConsistency",
    "NormalTemporalConsistency",
    "depth_temporal_consistency",
    "normal_temporal_consistency",
]

_MIN_Z = 1e-3
_FULL_SUPPORT = 1.0 - 1e-6  # a bilinear sample counts as valid only if all four neighbours are


def _correspondences(inv_depth, T_t_to_prev, K):
    """Pixels p'' in frame t-1 where each pixel of frame t lands, and their validity."""
    check_map("inv_depth", inv_depth, 1)
    check_matrix("T_t_to_prev", T_t_to_prev, 4, batch=inv_depth.shape[0])
    pixels, _, valid = project_to_source(inv_depth_to_depth(inv_depth), T_t_to_prev, K.to(inv_depth.dtype))
    return pixels, valid


def _depth_temporal(inv_depth, inv_depth_prev, T_t_to_prev, K):
    check_same_hw(inv_depth=inv_depth, inv_depth_prev=inv_depth_prev)
    K = K.to(inv_depth.dtype)
    z = _prev_depth_in_t(inv_depth_prev, invert_pose(T_t_to_prev), K)
    ahead = z > _MIN_Z
    inv_prev_in_t = torch.where(ahead, 1.0 / torch.where(ahead, z, torch.ones_like(z)), torch.zeros_like(z))
    pixels, valid = _correspondences(inv_depth, T_t_to_prev, K)
    warped = sample(torch.cat([inv_prev_in_t, ahead.to(z.dtype)], 1), pixels)
    valid = valid & (warped[:, 1:2] >= _FULL_SUPPORT)
    error = (inv_depth + INV_DEPTH_EPS - warped[:, :1]).abs()  # 1 / D^t, as D^t = 1 / (D_inv + 1e-4)
    return masked_mean(error, valid), lambda: (error * valid).detach()


def _prev_depth_in_t(inv_depth_prev, T_prev_to_t, K):
    """``D^{t-1'}``, the z of ``T_{t->t-1}^{-1} D^{t-1}(p) K^-1 p`` (the t-1 surface in frame t, on t-1's pixel
    grid), (B, 1, H, W). Only z is used: with the rays ``r = K^-1 p`` and the transform's third row
    ``(R_z, t_z)`` it is ``D^{t-1} <R_z, r> + t_z``, a third of the whole points map's products both ways."""
    B, _, H, W = inv_depth_prev.shape
    rays = pixel_rays(K, H, W).expand(B, 3, H, W).reshape(B, 3, H * W)
    along_z = torch.bmm(T_prev_to_t[:, 2:3, :3].expand(B, 1, 3), rays).view(B, 1, H, W)  # <R_z, r>
    t_z = T_prev_to_t[:, 2, 3].reshape(-1, 1, 1, 1)
    return torch.addcmul(t_z, inv_depth_to_depth(inv_depth_prev), along_z)


def depth_temporal_consistency(inv_depth: torch.Tensor, inv_depth_prev: torch.Tensor, T_t_to_prev: torch.Tensor,
                               K: torch.Tensor) -> torch.Tensor:
    """L_DC = sum_p |D_inv^t(p) - W(D_inv^{t-1'}, p'')|   (paper, Sec. on temporal consistency)

    ``[X, Y, D^{t-1'}] = T_{t->t-1}^{-1} D^{t-1}(p) K^-1 p`` brings the t-1 depth into frame t,
    ``D_inv^{t-1'} = 1 / D^{t-1'}`` is sampled at ``p'' = K T_{t->t-1} D^t(p) K^-1 p``. Inverse depths are
    ``1/D`` (``D_inv + 1e-4``) on both sides. Mean over pixels whose p'' lands in view with all four bilinear
    neighbours in front of camera t.

    Args:
        inv_depth, inv_depth_prev: (B, 1, H, W) predicted inverse depth at t and t-1.
        T_t_to_prev: (B, 4, 4) predicted pose.
        K: (B, 3, 3) intrinsics.

    Returns:
        Scalar.
    """
    return _depth_temporal(inv_depth, inv_depth_prev, T_t_to_prev, K)[0]


@register_term("depth_temporal")
class DepthTemporalConsistency(LossTerm):
    """L_DC; see :func:`depth_temporal_consistency`."""

    def forward(self, *, inv_depth, inv_depth_prev, T_t_to_prev, K) -> TermOutput:
        return TermOutput(*_depth_temporal(inv_depth, inv_depth_prev, T_t_to_prev, K))


def _normal_temporal(normals, normals_prev, inv_depth, T_t_to_prev, K):
    check_map("normals", normals, 3)
    check_same_hw(normals=normals, normals_prev=normals_prev, inv_depth=inv_depth)
    # N^{t-1'} = R_{t->t-1}^{-1} N^{t-1}: a direction in frame t-1 expressed in frame t.
    normals_prev_in_t = rotate_normals(normals_prev, invert_pose(T_t_to_prev))
    pixels, valid = _correspondences(inv_depth, T_t_to_prev, K)
    error = channel_l1(normals, sample(normals_prev_in_t, pixels))
    return masked_mean(error, valid), lambda: (error * valid).detach()


def normal_temporal_consistency(normals: torch.Tensor, normals_prev: torch.Tensor, inv_depth: torch.Tensor,
                                T_t_to_prev: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """L_NC = sum_p |N^t(p) - W(N^{t-1'}, p'')|,  N^{t-1'} = R_{t->t-1}^{-1} N^{t-1}   (paper, same section)

    ``|.|`` is the L1 norm over the three components; mean over pixels whose p'' lands in view.

    Args:
        normals, normals_prev: (B, 3, H, W) predicted normals at t and t-1.
        inv_depth: (B, 1, H, W) predicted inverse depth at t (gives p'').
        T_t_to_prev: (B, 4, 4) predicted pose.
        K: (B, 3, 3) intrinsics.

    Returns:
        Scalar.
    """
    return _normal_temporal(normals, normals_prev, inv_depth, T_t_to_prev, K)[0]


@register_term("normal_temporal")
class NormalTemporalConsistency(LossTerm):
    """L_NC; see :func:`normal_temporal_consistency`."""

    def forward(self, *, normals, normals_prev, inv_depth, T_t_to_prev, K) -> TermOutput:
        return TermOutput(*_normal_temporal(normals, normals_prev, inv_depth, T_t_to_prev, K))
