"""L_DN: consistency of predicted inverse depth and predicted normals (Weerasekera et al., 2017)."""

from __future__ import annotations

import torch

from ..geometry import INV_DEPTH_EPS, pixel_rays
from ..geometry._checks import check_map, check_matrix, check_same_hw
from .base import (
    LossTerm,
    TermOutput,
    gradient_magnitude_weight,
    pad_to_full,
    register_term,
    without_scale_gradient,
)

__all__ = ["DepthNormalConsistency", "depth_normal_consistency", "depth_normal_residuals", "fronto_parallel_choice"]


def depth_normal_residuals(inv_depth: torch.Tensor, normals: torch.Tensor, K: torch.Tensor):
    """``|D_inv(p) c_pq - D_inv(q) c_pp|`` for q the right neighbour and the one below.

    ``c_pq = <N(p), X~(q)>``, ``c_pp = <N(p), X~(p)>``, ``X~ = K^-1 p``. The inverse depth used is
    ``1/D = D_inv + 1e-4``, the one the depth is made from, so an exact plane gives exactly zero.

    Returns:
        (B, 1, H, W-1) and (B, 1, H-1, W) residuals at pixel p.
    """
    H, W = inv_depth.shape[-2:]
    rays = pixel_rays(K.to(normals.dtype), H, W)
    inv = inv_depth + INV_DEPTH_EPS
    c_pp = (normals * rays).sum(1, keepdim=True)
    c_pq_right = (normals[..., :, :-1] * rays[..., :, 1:]).sum(1, keepdim=True)
    c_pq_below = (normals[..., :-1, :] * rays[..., 1:, :]).sum(1, keepdim=True)
    right = (inv[..., :, :-1] * c_pq_right - inv[..., :, 1:] * c_pp[..., :, :-1]).abs()
    below = (inv[..., :-1, :] * c_pq_below - inv[..., 1:, :] * c_pp[..., :-1, :]).abs()
    return right, below


def fronto_parallel_choice(inv_depth: torch.Tensor, normals: torch.Tensor, K: torch.Tensor):
    """Where the fronto-parallel plane explains the neighbour's inverse depth better than the normal's plane.

    The plane through ``X(p)`` with normal ``N(p)`` predicts ``D_inv(q) = D_inv(p) c_pq / c_pp``; L_DN's residual
    is that prediction's error times ``|c_pp|``, so the two hypotheses are compared by the unscaled error (for
    ``N = (0, 0, -1)``, ``c_pq = c_pp = -1``: the error is ``|D_inv(p) - D_inv(q)|``). ``|c_pp|`` is floored at
    0.05 (a plane seen within 3 degrees of edge-on predicts nothing). Data only: no gradient flows through it.

    Returns:
        (B, 1, H, W-1) and (B, 1, H-1, W) bool: True where the fronto-parallel hypothesis wins for the right
        neighbour and the one below.
    """
    with torch.no_grad():
        H, W = inv_depth.shape[-2:]
        rays = pixel_rays(K.to(normals.dtype), H, W)
        inv = inv_depth + INV_DEPTH_EPS
        c_pp = (normals * rays).sum(1, keepdim=True)
        c_pp = torch.where(c_pp < 0, c_pp.clamp(max=-0.05), c_pp.clamp(min=0.05))
        c_right = (normals[..., :, :-1] * rays[..., :, 1:]).sum(1, keepdim=True)
        c_below = (normals[..., :-1, :] * rays[..., 1:, :]).sum(1, keepdim=True)
        plane_right = (inv[..., :, :-1] * c_right / c_pp[..., :, :-1] - inv[..., :, 1:]).abs()
        plane_below = (inv[..., :-1, :] * c_below / c_pp[..., :-1, :] - inv[..., 1:, :]).abs()
        return ((inv[..., :, :-1] - inv[..., :, 1:]).abs() < plane_right,
                (inv[..., :-1, :] - inv[..., 1:, :]).abs() < plane_below)


def _depth_normal(inv_depth, normals, K, image, alpha, beta, fronto_parallel_alternative=False):
    check_map("inv_depth", inv_depth, 1)
    check_map("normals", normals, 3)
    check_matrix("K", K, 3, batch=inv_depth.shape[0])
    check_same_hw(inv_depth=inv_depth, normals=normals, image=image)
    right, below = depth_normal_residuals(inv_depth, normals, K)
    if fronto_parallel_alternative:
        # Per neighbour pair, the residual of the better of two plane hypotheses: N's, or the fronto-parallel
        # plane's |D_inv(q) - D_inv(p)| (the baseline's prior), chosen by the inverse-depth error each predicts.
        fronto_right, fronto_below = fronto_parallel_choice(inv_depth, normals, K)
        inv = inv_depth + INV_DEPTH_EPS
        right = torch.where(fronto_right, (inv[..., :, 1:] - inv[..., :, :-1]).abs(), right)
        below = torch.where(fronto_below, (inv[..., 1:, :] - inv[..., :-1, :]).abs(), below)
    G = gradient_magnitude_weight(image, alpha, beta)
    right, below = G[..., :, :-1] * right, G[..., :-1, :] * below
    return right.mean() + below.mean(), pad_to_full(right.detach(), below.detach())


def depth_normal_consistency(inv_depth: torch.Tensor, normals: torch.Tensor, K: torch.Tensor,
                             image: torch.Tensor, alpha: float = 1.0, beta: float = 1.0) -> torch.Tensor:
    """L_DN = G(p) sum_{p, q in N(p)} |D_inv(p) c_pq - D_inv(q) c_pp|,  G(p) = exp(-alpha |grad I(p)|^beta)

    (paper Eq. "energy_normal"; N(p) = the right neighbour and the one below). Each neighbour's residual
    is averaged over the pixels that have that neighbour, and the two means are added. With N = (0, 0, -1)
    it equals :func:`~selfsup_geo.losses.inverse_depth_smoothness` with the same alpha and beta.

    Args:
        inv_depth: (B, 1, H, W) predicted inverse depth.
        normals: (B, 3, H, W) predicted unit normals, camera frame, facing the camera.
        K: (B, 3, 3) intrinsics at this resolution.
        image: (B, 3, H, W) reference image for the edge weight.

    Returns:
        Scalar.
    """
    return _depth_normal(inv_depth, normals, K, image, alpha, beta)[0]


def scale_gradient(x: torch.Tensor, scale: float) -> torch.Tensor:
    """``x`` in the forward pass; ``scale`` times its gradient in the backward pass."""
    return x if scale == 1.0 else x.detach() + scale * (x - x.detach())


@register_term("depth_normal")
class DepthNormalConsistency(LossTerm):
    """L_DN, inverse-depth / normal consistency; see :func:`depth_normal_consistency`.

    Args:
        alpha, beta: edge weight ``exp(-alpha |grad I|^beta)``; the paper uses 1 and 1.
        normal_gradient_scale: multiplies the gradient L_DN sends into the normals (NormalNet) and leaves the one
            into the depth and the value alone; 1 is the paper. A term weight the depth can bear (searched) need
            not be the one NormalNet learns best from: ``weight: 0.49, normal_gradient_scale: 26.5`` teaches
            NormalNet with the paper's 13 (docs/losses.md, "L_DN's two sides").
        scale_invariant: the term's value with no gradient along a uniform scaling of the inverse depth
            (:func:`~selfsup_geo.losses.base.without_scale_gradient`), so a strong weight cannot lower it by
            pushing the surfaces away; False (default) is the paper.
        fronto_parallel_alternative: per neighbour pair, the residual of whichever plane explains the
            neighbour's inverse depth better, N's or the fronto-parallel one (:func:`fronto_parallel_choice`;
            there the residual is the baseline's inverse-depth smoothness and NormalNet gets no gradient).
            NormalNet's normals are 80 degrees off on fronto-parallel surfaces at the research preset, where the
            fronto-parallel prior is right within 30 (docs/benchmarks.md); False (default) is the paper.
    """

    def __init__(self, alpha: float = 1.0, beta: float = 1.0, normal_gradient_scale: float = 1.0,
                 scale_invariant: bool = False, fronto_parallel_alternative: bool = False):
        super().__init__()
        if not normal_gradient_scale >= 0:
            raise ValueError(f"normal_gradient_scale must be >= 0, got {normal_gradient_scale}")
        self.alpha, self.beta = float(alpha), float(beta)
        self.normal_gradient_scale = float(normal_gradient_scale)
        self.scale_invariant = bool(scale_invariant)
        self.fronto_parallel_alternative = bool(fronto_parallel_alternative)

    def forward(self, *, inv_depth, normals, K, image) -> TermOutput:
        normals = scale_gradient(normals, self.normal_gradient_scale)
        if self.scale_invariant:
            inv_depth = without_scale_gradient(inv_depth)
        return TermOutput(*_depth_normal(inv_depth, normals, K, image, self.alpha, self.beta,
                                         self.fronto_parallel_alternative))
