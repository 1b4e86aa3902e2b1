"""Surface normals from depth (mean cross product) and rotation of normal maps.

Normals are unit, in the camera frame, and face the camera: ``<N, X> < 0`` for a visible point X, so a
fronto-parallel plane has N = (0, 0, -1). (kornia's ``depth_to_normals`` returns the opposite sign.)
"""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable

from .. import kernels
from ._checks import check_map, check_matrix
from .camera import backproject

__all__ = ["mean_cross_normals", "neighbour_differences", "normals_from_depth", "orient_to_camera", "rotate_normals",
           "unit_vectors"]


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


def _border_zero_differences(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Right, down, left and up differences ``x(q) - x(p)`` of a (B, H, W) component map, 0 where q is outside
    (the values of :func:`neighbour_differences`), each written straight into its own map."""
    right, down, left, up = (torch.empty_like(x) for _ in range(4))
    torch.sub(x[..., 1:], x[..., :-1], out=right[..., :-1])
    torch.sub(x[..., :-1], x[..., 1:], out=left[..., 1:])
    torch.sub(x[..., 1:, :], x[..., :-1, :], out=down[..., :-1, :])
    torch.sub(x[..., :-1, :], x[..., 1:, :], out=up[..., 1:, :])
    right[..., -1] = 0
    left[..., 0] = 0
    down[..., -1, :] = 0
    up[..., 0, :] = 0
    return right, down, left, up


def _fused_cross(a: tuple[torch.Tensor, ...], b: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
    """``a x b`` of component maps, each component one product and one fused multiply-subtract."""
    ax, ay, az = a
    bx, by, bz = b
    return (torch.addcmul(ay * bz, az, by, value=-1), torch.addcmul(az * bx, ax, bz, value=-1),
            torch.addcmul(ax * by, ay, bx, value=-1))


def _dot_(a: tuple[torch.Tensor, ...], b: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """``<a, b>`` of component maps, into a new map."""
    return (a[0] * b[0]).addcmul_(a[1], b[1]).addcmul_(a[2], b[2])


def _clamped_inv_norm(v: tuple[torch.Tensor, ...], eps: float) -> tuple[torch.Tensor, torch.Tensor]:
    """``1 / max(|v|, eps)`` of component maps, and 1 where the norm is above the clamp, 0 where the clamp acted
    (there the norm carries no gradient). The mask is a float map: on the CPU a comparison into float is some 4x
    faster than into bool, and multiplying by it 7x faster than ``masked_fill_``."""
    squared = _dot_(v, v)
    unclamped = torch.ge(squared, eps * eps, out=torch.empty_like(squared))
    return squared.clamp_min_(eps * eps).rsqrt_(), unclamped


class _MeanCrossNormals(torch.autograd.Function):
    """The mean-cross-product normals of a (B, 3, H, W) point map with the gradient written out.

    Forward, per pixel, with the neighbour differences a_k (right, down, left, up; 0 across a border) and
    b_k = a_{k+1}: ``n_k = a_k x b_k``, ``u_k = n_k / max(|n_k|, eps)``, ``s = sum_k u_k``,
    ``N = sigma s / max(|s|, eps)`` with ``sigma = -1`` where ``<s, X> > 0`` (face the camera), else 1.

    Backward, from g = dL/dN (each normalisation ``v = w / |w|`` passes ``(g - v <v, g>) / |w|``, or ``g / eps``
    where the norm was clamped, as autograd differentiates ``clamp_min``):
    ``g_s = sigma (g - v <v, g>) / |s|``; ``g_{n_k} = (g_s - u_k <u_k, g_s>) / |n_k|``;
    ``g_{a_k} += b_k x g_{n_k}``, ``g_{b_k} += g_{n_k} x a_k``; then each difference scatters its gradient to
    the two pixels it subtracts. The border differences are constants, so what reaches them is dropped: the
    exact gradient of :func:`neighbour_differences`' formulation, without its graph of some 400 elementwise
    nodes (forward + backward 1.4x faster at 128x416 on the CPU, docs/benchmarks.md).

    On CPU float tensors the numba kernels of :mod:`selfsup_geo.kernels.normals` compute the same in one pass per
    pixel (:mod:`selfsup_geo.kernels` chooses); they save only the points and recompute the rest backward.
    """

    @staticmethod
    def forward(ctx, points: torch.Tensor, eps: float) -> torch.Tensor:
        ctx.eps = eps
        ctx.numba = kernels.use_numba(points)
        if ctx.numba:
            from ..kernels.normals import mean_cross_forward

            normals = torch.empty_like(points)
            with kernels.launch():
                mean_cross_forward(points.detach().numpy(), eps, normals.numpy())
            ctx.save_for_backward(points)
            return normals
        X, Y, Z = points.unbind(1)
        per_axis = [_border_zero_differences(c) for c in (X, Y, Z)]
        diffs = [tuple(axis[k] for axis in per_axis) for k in range(4)]  # right, down, left, up as (x, y, z)
        units, inv_norms, unclamped = [], [], []
        for k in range(4):
            n = _fused_cross(diffs[k], diffs[(k + 1) % 4])
            inv, keep = _clamped_inv_norm(n, eps)
            units.append(tuple(c.mul_(inv) for c in n)), inv_norms.append(inv), unclamped.append(keep)
        s = [torch.add(a, b).add_(c).add_(d) for a, b, c, d in zip(*units)]
        rho, unclamped_s = _clamped_inv_norm(s, eps)
        facing_away = torch.gt(_dot_(s, (X, Y, Z)), 0, out=torch.empty_like(rho))  # float, as the masks above
        sigma_rho = torch.addcmul(rho, rho, facing_away, value=-2)
        v = [c.mul_(rho) for c in s]  # s / |s|, before the turn to the camera
        ctx.save_for_backward(*(c for u in units for c in u), *inv_norms, *unclamped, *v, sigma_rho, unclamped_s,
                              *(c for d in diffs for c in d))
        return torch.stack([c * torch.sign(sigma_rho) for c in v], 1)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: torch.Tensor):
        if ctx.numba:
            from ..kernels.normals import mean_cross_backward

            (points,) = ctx.saved_tensors
            g_points = torch.empty_like(points)
            with kernels.launch():
                mean_cross_backward(points.detach().numpy(), grad.detach().contiguous().numpy(), ctx.eps,
                                    g_points.numpy())
            return g_points, None
        saved = list(ctx.saved_tensors)
        units = [tuple(saved[3 * k:3 * k + 3]) for k in range(4)]
        inv_norms, unclamped, v = saved[12:16], saved[16:20], saved[20:23]
        sigma_rho, unclamped_s = saved[23], saved[24]
        diffs = [tuple(saved[25 + 3 * k:28 + 3 * k]) for k in range(4)]
        g = grad.unbind(1)
        along = _dot_(v, g).mul_(unclamped_s)
        g_s = [torch.addcmul(gc, vc, along, value=-1).mul_(sigma_rho) for gc, vc in zip(g, v)]
        g_n = []
        for k in range(4):
            u = units[k]
            along = _dot_(u, g_s).mul_(unclamped[k])
            g_n.append(tuple(torch.addcmul(gc, uc, along, value=-1).mul_(inv_norms[k]) for gc, uc in zip(g_s, u)))
        # Difference k is the first factor of n_k and the second of n_{k-1}: g_{a_k} = b_k x g_{n_k} + g_{n_{k-1}} x a_{k-1}.
        g_diffs = [[first.add_(second) for first, second in zip(_fused_cross(diffs[(k + 1) % 4], g_n[k]),
                                                                 _fused_cross(g_n[k - 1], diffs[k - 1]))]
                   for k in range(4)]
        g_points = grad.new_zeros(grad.shape)
        for axis in range(3):
            g_right, g_down, g_left, g_up = (g_diffs[k][axis] for k in range(4))
            g_dx = g_right[..., :-1] - g_left[..., 1:]  # right(p) = x(p+1) - x(p) = -left(p+1)
            g_dy = g_down[..., :-1, :] - g_up[..., 1:, :]
            out = g_points[:, axis]
            out[..., 1:] += g_dx
            out[..., :-1] -= g_dx
            out[..., 1:, :] += g_dy
            out[..., :-1, :] -= g_dy
        return g_points, None


def mean_cross_normals(points: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Unit normals facing the camera of a (B, 3, H, W) map of camera-frame points, by the mean cross product
    (see :func:`normals_from_depth`); (B, 3, H, W), differentiable with respect to ``points``."""
    check_map("points", points, 3)
    return _MeanCrossNormals.apply(points.contiguous(), float(eps))


def normals_from_depth(depth: torch.Tensor, K: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Normals of a depth map by the mean cross product (Jia et al.; used by Yang et al. and this paper's L_N).

    Back-project every pixel, take the four pairs of neighbour differences around it (right-down, down-left,
    left-up, up-right), normalise each cross product, sum them, normalise, and turn the result to face the
    camera (``<N, X> <= 0``). Borders replicate their neighbours, so the missing pairs there contribute nothing
    (:func:`neighbour_differences`: their differences are exact zeros, not ``X(p) - X(p)``).

    The vectors are handled as separate (B, H, W) component maps (torch's ``linalg.cross`` and vector norms
    over the channel dimension of an NCHW map are several times slower on the CPU: benchmarks/bench_kernels.py),
    and the gradient is written out (:class:`_MeanCrossNormals`) instead of recorded op by op.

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
    return mean_cross_normals(backproject(depth, K), eps)


def rotate_normals(normals: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """Rotate a (B, 3, H, W) normal map by (B, 3, 3) rotations (or the rotation part of (B, 4, 4) poses).

    Normals are directions, so only the rotation applies: a normal in frame a becomes ``R_a_to_b N`` in frame b.
    """
    check_map("normals", normals, 3)
    R = R[:, :3, :3]
    B, _, H, W = normals.shape
    return (R.expand(B, 3, 3) @ normals.reshape(B, 3, H * W)).reshape(B, 3, H, W)
