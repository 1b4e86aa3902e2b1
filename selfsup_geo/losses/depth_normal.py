"""L_DN: consistency of predicted inverse depth and predicted normals (Weerasekera et al., 2017)."""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable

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

__all__ = ["PLANE_ALTERNATIVES", "DepthNormalConsistency", "depth_normal_consistency", "depth_normal_residuals",
           "plane_prediction_errors"]


def depth_normal_residuals(inv_depth: torch.Tensor, normals: torch.Tensor, K: torch.Tensor):
    """``|D_inv(p) c_pq - D_inv(q) c_pp|`` for q the right neighbour and the one below.

    ``c_pq = <N(p), X~(q)>``, ``c_pp = <N(p), X~(p)>``, ``X~ = K^-1 p``. The inverse depth used is
    ``1/D = D_inv + 1e-4``, the one the depth is made from, so an exact plane gives exactly zero.

    Returns:
        (B, 1, H, W-1) and (B, 1, H-1, W) residuals at pixel p.
    """
    H, W = inv_depth.shape[-2:]
    rays = pixel_rays(K.to(normals.dtype), H, W).expand(normals.shape[0], 3, H, W)
    if torch.compiler.is_compiling():  # a compiled graph fuses the formula itself
        right, below = _plane_residuals(inv_depth + INV_DEPTH_EPS, normals, rays)[:2]
        return right.abs(), below.abs()
    return _PlaneResiduals.apply(inv_depth + INV_DEPTH_EPS, normals, rays)


def _plane_residuals(inv, normals, rays):
    """The residuals of :func:`depth_normal_residuals` from ``1/D``, the normals and the rays (B, 3, H, W)."""
    c_pp = (normals * rays).sum(1, keepdim=True)
    c_right = (normals[..., :, :-1] * rays[..., :, 1:]).sum(1, keepdim=True)
    c_below = (normals[..., :-1, :] * rays[..., 1:, :]).sum(1, keepdim=True)
    right = inv[..., :, :-1] * c_right - inv[..., :, 1:] * c_pp[..., :, :-1]
    below = inv[..., :-1, :] * c_below - inv[..., 1:, :] * c_pp[..., :-1, :]
    return right, below, c_pp, c_right, c_below


class _PlaneResiduals(torch.autograd.Function):
    """:func:`depth_normal_residuals` with the gradient written out.

    With ``r_right = inv(p) c_pq - inv(q) c_pp`` (likewise below) and ``s = sign(r) g``:
    ``g_inv(p) += s c_pq``, ``g_inv(q) -= s c_pp``, ``g_N(p) += s (inv(p) X~(q) - inv(q) X~(p))``. Autograd's record
    of the same gives every shifted slice of the maps its own zero-filled full-size gradient and adds them up;
    here the gradients go into one (B, 1, H, W) and one (B, 3, H, W) buffer.
    """

    @staticmethod
    def forward(ctx, inv, normals, rays):
        right, below, c_pp, c_right, c_below = _plane_residuals(inv, normals, rays)
        ctx.save_for_backward(inv, rays, c_pp, c_right, c_below, right, below)
        return right.abs(), below.abs()

    @staticmethod
    @once_differentiable
    def backward(ctx, g_right, g_below):
        inv, rays, c_pp, c_right, c_below, right, below = ctx.saved_tensors
        need_inv, need_normals = ctx.needs_input_grad[:2]
        g_inv = torch.zeros_like(inv) if need_inv else None
        g_normals = torch.zeros_like(rays) if need_normals else None
        for g, r, c_pq, p, q in ((g_right, right, c_right, (..., slice(None), slice(None, -1)),
                                  (..., slice(None), slice(1, None))),
                                 (g_below, below, c_below, (..., slice(None, -1), slice(None)),
                                  (..., slice(1, None), slice(None)))):
            if g is None:
                continue
            s = torch.sign(r).mul_(g)
            if need_inv:
                g_inv[p] += s * c_pq
                g_inv[q] -= s * c_pp[p]
            if need_normals:
                g_normals[p] += (s * inv[p]) * rays[q]
                g_normals[p] -= (s * inv[q]) * rays[p]
        return g_inv, g_normals, None


# Fixed planes that L_DN's ``plane_alternatives`` offer beside N, as camera-frame normals (x right, y down, z
# forward; a plane's residual does not depend on its normal's sign). The last two assume a camera held level and
# looking along the street, as a car's is: the road, and the walls along the street.
PLANE_ALTERNATIVES = {"fronto_parallel": (0.0, 0.0, -1.0), "ground": (0.0, -1.0, 0.0), "side": (1.0, 0.0, 0.0)}
_EDGE_ON = 0.05  # |c_pp| floor of plane_prediction_errors: a plane within 3 degrees of edge-on predicts nothing


def plane_prediction_errors(inv_depth: torch.Tensor, normals: torch.Tensor, K: torch.Tensor):
    """How well the plane through ``X(p)`` with normal ``N(p)`` predicts the neighbours' inverse depth.

    The plane predicts ``D_inv(q) = D_inv(p) c_pq / c_pp``; L_DN's residual is that prediction's error times
    ``|c_pp|``, so plane hypotheses are compared by the unscaled error (for ``N = (0, 0, -1)``, ``c_pq = c_pp = -1``:
    ``|D_inv(p) - D_inv(q)|``). ``|c_pp|`` is floored at 0.05. Data only: no gradient flows through it.

    Args:
        inv_depth: (B, 1, H, W); normals: (B, 3, H, W) or (1, 3, 1, 1) for one plane orientation everywhere.

    Returns:
        (B, 1, H, W-1) and (B, 1, H-1, W): the error for the right neighbour and for the one below.
    """
    with torch.no_grad():
        H, W = inv_depth.shape[-2:]
        rays = pixel_rays(K.to(inv_depth.dtype), H, W)
        inv = inv_depth + INV_DEPTH_EPS
        c = (normals * rays).sum(1, keepdim=True)  # (B, 1, H, W): c_pp, and c_pq read at q
        c_pp = torch.where(c < 0, c.clamp(max=-_EDGE_ON), c.clamp(min=_EDGE_ON))
        n_right, n_below = ((normals, normals) if normals.shape[-2:] == (1, 1)
                            else (normals[..., :, :-1], normals[..., :-1, :]))
        c_right = (n_right * rays[..., :, 1:]).sum(1, keepdim=True)
        c_below = (n_below * rays[..., 1:, :]).sum(1, keepdim=True)
        right = (inv[..., :, :-1] * c_right / c_pp[..., :, :-1] - inv[..., :, 1:]).abs()
        below = (inv[..., :-1, :] * c_below / c_pp[..., :-1, :] - inv[..., 1:, :]).abs()
        return right, below


def _check_alternatives(alternatives) -> tuple[str, ...]:
    names = tuple(alternatives or ())
    unknown = [n for n in names if n not in PLANE_ALTERNATIVES]
    if unknown or len(set(names)) != len(names):
        raise ValueError(f"plane_alternatives must be distinct names of {sorted(PLANE_ALTERNATIVES)}, "
                         f"got {list(names)!r}")
    return names


def _depth_normal(inv_depth, normals, K, image, alpha, beta, plane_alternatives=()):
    check_map("inv_depth", inv_depth, 1)
    check_map("normals", normals, 3)
    check_matrix("K", K, 3, batch=inv_depth.shape[0])
    check_same_hw(inv_depth=inv_depth, normals=normals, image=image)
    right, below = depth_normal_residuals(inv_depth, normals, K)
    if plane_alternatives:
        # Per neighbour pair, the residual (in the paper's scale) of whichever plane hypothesis, N's or a fixed
        # one, predicts the neighbour's inverse depth best; N gets a gradient only where its plane wins.
        best_right, best_below = plane_prediction_errors(inv_depth, normals, K)
        H, W = inv_depth.shape[-2:]
        for name in plane_alternatives:
            plane = inv_depth.new_tensor(PLANE_ALTERNATIVES[name]).view(1, 3, 1, 1)
            err_right, err_below = plane_prediction_errors(inv_depth, plane, K)
            res_right, res_below = depth_normal_residuals(inv_depth, plane.expand(inv_depth.shape[0], 3, H, W), K)
            wins_right, wins_below = err_right < best_right, err_below < best_below
            right, below = torch.where(wins_right, res_right, right), torch.where(wins_below, res_below, below)
            best_right = torch.where(wins_right, err_right, best_right)
            best_below = torch.where(wins_below, err_below, best_below)
    G = gradient_magnitude_weight(image, alpha, beta)
    right, below = G[..., :, :-1] * right, G[..., :-1, :] * below
    return right.mean() + below.mean(), lambda: pad_to_full(right.detach(), below.detach())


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
        plane_alternatives: fixed planes offered beside N's, of :data:`PLANE_ALTERNATIVES` (``fronto_parallel``,
            ``ground``, ``side``); per neighbour pair the residual of whichever plane predicts the neighbour's
            inverse depth best (:func:`plane_prediction_errors`) is the term, and NormalNet gets no gradient where a
            fixed plane wins. With ``[fronto_parallel]`` the term is the baseline's smoothness wherever the
            fronto-parallel plane explains the depth better: NormalNet is 80 degrees off on fronto-parallel
            surfaces at the research preset, where that prior is right within 30 (docs/losses.md, "Plane
            hypotheses"). Empty (default) is the paper.
    """

    def __init__(self, alpha: float = 1.0, beta: float = 1.0, normal_gradient_scale: float = 1.0,
                 scale_invariant: bool = False, plane_alternatives: tuple[str, ...] | list[str] = ()):
        super().__init__()
        if not normal_gradient_scale >= 0:
            raise ValueError(f"normal_gradient_scale must be >= 0, got {normal_gradient_scale}")
        self.alpha, self.beta = float(alpha), float(beta)
        self.normal_gradient_scale = float(normal_gradient_scale)
        self.scale_invariant = bool(scale_invariant)
        self.plane_alternatives = _check_alternatives(plane_alternatives)

    def forward(self, *, inv_depth, normals, K, image) -> TermOutput:
        normals = scale_gradient(normals, self.normal_gradient_scale)
        if self.scale_invariant:
            inv_depth = without_scale_gradient(inv_depth)
        return TermOutput(*_depth_normal(inv_depth, normals, K, image, self.alpha, self.beta,
                                         self.plane_alternatives))
