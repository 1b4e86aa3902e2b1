"""View synthesis: sample a source view at the pixels where the target's depth and pose land.

    p' = K T_{tgt->src} D(p) K^-1 p            (paper, Sec. "Enforcing Multi-View Photometric Consistency")
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch.autograd.function import once_differentiable

from ._checks import check_map, check_matrix, check_same_hw
from .camera import backproject, pixel_rays, project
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
    B, _, H, W = depth.shape
    T = T_tgt_to_src.expand(B, 4, 4)
    if K.requires_grad or torch.compiler.is_compiling():
        # The written-out gradient has no term for K (intrinsics are data); torch.compile fuses the composed maths
        # itself (and its functionalisation does not take the out= views of the eager version).
        pixels, points_src, in_front = _source_pixels_composed(depth, T, K)
    else:
        pixels, points_src, in_front = _SourcePixels.apply(depth, T[:, :3, :3], T[:, :3, 3:], K.expand(B, 3, 3),
                                                           pixel_rays(K, H, W).expand(B, 3, H, W))
    u, v = pixels[..., 0], pixels[..., 1]
    lo, hi_u, hi_v = -_EDGE_TOL, W - 1 + _EDGE_TOL, H - 1 + _EDGE_TOL
    in_view = ((u >= lo) & (u <= hi_u) & (v >= lo) & (v <= hi_v)).unsqueeze(1)
    return pixels, points_src, in_front & in_view


def _source_pixels_composed(depth: torch.Tensor, T: torch.Tensor, K: torch.Tensor):
    """:class:`_SourcePixels` as autograd records it op by op (also differentiable in K); the reference of the
    written-out gradient in the tests."""
    points_src = transform_points_map(T, backproject(depth, K))
    in_front = points_src[:, 2:3] > _MIN_Z
    # Points behind the camera project to garbage; push them to z = 1 before dividing, they stay masked.
    safe = torch.where(in_front, points_src, points_src.new_tensor([0.0, 0.0, 1.0]).view(1, 3, 1, 1))
    pixels, _ = project(safe, K)
    return pixels, points_src, in_front


class _SourcePixels(torch.autograd.Function):
    """``X' = R D(p) r(p) + t`` and ``p' = K X' / Z'`` for every target pixel, with the gradient written out.

    ``r(p) = K^-1 p`` are the pixel rays; ``R D r = D (R r)``, so the rotated rays are shared by the point map and
    its gradient. Points with ``Z' <= _MIN_Z`` land on the principal point and pass no gradient through the pixels
    (as the composed version's ``where``). With the normalised coordinates ``x = X'/Z'``, ``y = Y'/Z'``
    (K's last row (0, 0, 1)): ``u = K00 x + K01 y + K02``, ``v = K10 x + K11 y + K12``; backward, from
    ``g_u, g_v``: ``g_x = K00 g_u + K10 g_v``, ``g_y = K01 g_u + K11 g_v``, ``g_X' = g_x / Z'``,
    ``g_Y' = g_y / Z'``, ``g_Z' = -(g_x x + g_y y) / Z'``; then ``g_D = <g_X', R r>``, ``g_R = sum_p D g_X' r^T``,
    ``g_t = sum_p g_X'``.

    Autograd's record of the same maths is some 25 nodes over (B, 3, HW) and a transposed (B, 2, HW) gradient whose
    strided sums, divisions and batched products are the slow half of a warp on the CPU (docs/benchmarks.md,
    "the loss's building blocks"); this is a dozen unit-stride passes each way.
    """

    @staticmethod
    def forward(ctx, depth, R, t, K, rays):
        """depth (B, 1, H, W), R (B, 3, 3), t (B, 3, 1), K (B, 3, 3), rays (B, 3, H, W) -> pixels (B, H, W, 2),
        points (B, 3, H, W), in front (B, 1, H, W) bool."""
        B, _, H, W = depth.shape
        D = depth.reshape(B, 1, H * W)
        rotated = torch.bmm(R, rays.reshape(B, 3, H * W))  # R r: (B, 3, HW)
        points = torch.addcmul(t, D, rotated)
        X, Y, Z = points.unbind(1)
        in_front = Z > _MIN_Z
        inv_z = torch.where(in_front, Z.reciprocal(), 0.0)
        x, y = X * inv_z, Y * inv_z  # 0 behind the camera: the principal point
        pixels = depth.new_empty(B, H * W, 2)
        torch.addcmul(K[:, 0, 2:3], x, K[:, 0, 0:1], out=pixels[..., 0]).addcmul_(y, K[:, 0, 1:2])
        torch.addcmul(K[:, 1, 2:3], y, K[:, 1, 1:2], out=pixels[..., 1]).addcmul_(x, K[:, 1, 0:1])
        ctx.save_for_backward(D, rotated, rays, x, y, inv_z, K)
        ctx.mark_non_differentiable(in_front)
        ctx.set_materialize_grads(False)  # an output nobody used (most terms use only the pixels) gets None
        return pixels.view(B, H, W, 2), points.view(B, 3, H, W), in_front.view(B, 1, H, W)

    @staticmethod
    @once_differentiable
    def backward(ctx, g_pixels, g_points, _):
        D, rotated, rays, x, y, inv_z, K = ctx.saved_tensors
        B, HW = x.shape
        if g_pixels is None and g_points is None:  # what used the outputs passed no gradient
            return None, None, None, None, None
        if g_pixels is None:
            g_P = g_points.reshape(B, 3, HW)
        else:
            g = g_pixels.reshape(B, HW, 2)
            g_u, g_v = g[..., 0], g[..., 1]
            g_x = torch.addcmul(g_u * K[:, 0, 0:1], g_v, K[:, 1, 0:1]).mul_(inv_z)  # g_X'
            g_y = torch.addcmul(g_v * K[:, 1, 1:2], g_u, K[:, 0, 1:2]).mul_(inv_z)  # g_Y'
            g_P = torch.stack([g_x, g_y, torch.addcmul(g_x * x, g_y, y).neg_()], 1)
            if g_points is not None:
                g_P += g_points.reshape(B, 3, HW)
        g_depth = g_R = g_t = None
        if ctx.needs_input_grad[0]:
            g_depth = (g_P * rotated).sum(1, keepdim=True).view(B, 1, *rays.shape[-2:])
        if ctx.needs_input_grad[1]:
            g_R = torch.bmm(g_P * D, rays.reshape(B, 3, HW).transpose(1, 2))
        if ctx.needs_input_grad[2]:
            g_t = g_P.sum(-1, keepdim=True)
        return g_depth, g_R, g_t, None, None


def sample(src: torch.Tensor, pixels: torch.Tensor, mode: str = "bilinear") -> torch.Tensor:
    """Bilinearly sample (B, C, H, W) ``src`` at (B, H', W', 2) pixel coordinates (u, v); zeros outside."""
    H, W = src.shape[-2:]
    return F.grid_sample(src, _normalised_grid(pixels, H, W), mode=mode, padding_mode="zeros", align_corners=True)


@memoized
def _normalised_grid(pixels: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """``grid_sample``'s coordinates of (B, H', W', 2) pixels in an image of ``height`` x ``width``: -1 and 1 at
    the border pixels' centres (``align_corners=True``). Shared by the maps sampled at the same pixels (L_P's
    temporal view, L_DC and L_NC sample at p'').

    The scale is a (2 W',) row over each image row's interleaved (u, v): a (2,) vector broadcast over the last
    dimension runs inner loops of two elements, 3-4x slower forward + backward on the CPU.
    """
    B, Hp, Wp, _ = pixels.shape
    scale = pixels.new_tensor([2.0 / max(width - 1, 1), 2.0 / max(height - 1, 1)]).repeat(Wp)
    return (pixels.reshape(B, Hp, 2 * Wp) * scale).sub_(1.0).view(B, Hp, Wp, 2)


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
