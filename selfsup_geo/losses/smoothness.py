"""Edge-aware smoothness priors: L_NS on normals, the baseline's inverse-depth smoothness, and (beyond the paper)
the inverse depth's curvature, the planar prior that has no fronto-parallel bias."""

from __future__ import annotations

import kornia
import torch

from ..geometry._checks import check_map, check_same_hw
from .base import (
    LossTerm,
    TermOutput,
    directional_edge_weights,
    forward_difference_l1,
    gradient_magnitude_weight,
    pad_to_full,
    register_term,
    without_scale_gradient,
)

__all__ = [
    "InverseDepthCurvature",
    "InverseDepthSmoothness",
    "NormalSmoothness",
    "inverse_depth_curvature",
    "inverse_depth_smoothness",
    "normal_smoothness",
]


def _normal_smoothness(normals, image):
    check_map("normals", normals, 3)
    check_same_hw(normals=normals, image=image)
    wx, wy = directional_edge_weights(image)
    right, below = forward_difference_l1(normals)  # |d_x N|_1, |d_y N|_1
    right, below = right * wx, below * wy
    return right.mean() + below.mean(), lambda: pad_to_full(right.detach(), below.detach())


def normal_smoothness(normals: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """L_NS = sum_p |d_x N(p)| e^{-|d_x I(p)|} + |d_y N(p)| e^{-|d_y I(p)|}   (paper Eq. "normal_smooth")

    Forward differences; ``|d N|`` is the L1 norm over the three components, ``|d I|`` the mean over colour
    channels. Each direction is averaged over its pixels and the two means are added.

    Args:
        normals: (B, 3, H, W) predicted normals.
        image: (B, 3, H, W) reference image.

    Returns:
        Scalar.
    """
    return _normal_smoothness(normals, image)[0]


@register_term("normal_smoothness")
class NormalSmoothness(LossTerm):
    """L_NS, edge-aware normal smoothness; see :func:`normal_smoothness`."""

    def forward(self, *, normals, image) -> TermOutput:
        return TermOutput(*_normal_smoothness(normals, image))


_WEIGHTINGS = ("gradient_magnitude", "directional")


def _inverse_depth_smoothness(inv_depth, image, alpha, beta, weighting):
    check_map("inv_depth", inv_depth, 1)
    check_same_hw(inv_depth=inv_depth, image=image)
    dx, dy = forward_difference_l1(inv_depth)  # |d_x D_inv|, |d_y D_inv|
    if weighting == "gradient_magnitude":
        G = gradient_magnitude_weight(image, alpha, beta)
        wx, wy = G[..., :, :-1], G[..., :-1, :]
    elif weighting == "directional":
        wx, wy = directional_edge_weights(image)
    else:
        raise ValueError(f"weighting must be one of {_WEIGHTINGS}, got {weighting!r}")
    right, below = dx * wx, dy * wy
    return right.mean() + below.mean(), lambda: pad_to_full(right.detach(), below.detach())


def inverse_depth_smoothness(inv_depth: torch.Tensor, image: torch.Tensor, alpha: float = 1.0,
                             beta: float = 1.0, weighting: str = "gradient_magnitude") -> torch.Tensor:
    """The baseline prior: G(p) sum_{q in N(p)} |D_inv(q) - D_inv(p)| (Garg, Godard, Zhan et al.).

    With ``weighting="gradient_magnitude"`` the weight is L_DN's ``G(p) = exp(-alpha |grad I(p)|^beta)`` on the
    same right/below neighbours, which is exactly what L_DN reduces to for N = (0, 0, -1) (paper, end of
    Sec. "Depth-Normal Consistency"). ``weighting="directional"`` uses ``e^{-|d_x I|}``, ``e^{-|d_y I|}``
    per direction, as Godard et al. do.

    Args:
        inv_depth: (B, 1, H, W) predicted inverse depth.
        image: (B, 3, H, W) reference image.

    Returns:
        Scalar.
    """
    return _inverse_depth_smoothness(inv_depth, image, alpha, beta, weighting)[0]


@register_term("inv_depth_smoothness")
class InverseDepthSmoothness(LossTerm):
    """The paper's baseline prior ("Stereo + Inv. Depth Smoothness"); see :func:`inverse_depth_smoothness`.

    Args:
        alpha, beta: edge weight parameters (as L_DN's).
        weighting: ``gradient_magnitude`` (L_DN's G(p), default) or ``directional`` (Godard et al.).
        scale_invariant: the term's value with no gradient along a uniform scaling of the inverse depth
            (:func:`~selfsup_geo.losses.base.without_scale_gradient`), so a strong weight cannot lower it by
            pushing the surfaces away; False (default) is the paper.
    """

    def __init__(self, alpha: float = 1.0, beta: float = 1.0, weighting: str = "gradient_magnitude",
                 scale_invariant: bool = False):
        super().__init__()
        if weighting not in _WEIGHTINGS:
            raise ValueError(f"weighting must be one of {_WEIGHTINGS}, got {weighting!r}")
        self.alpha, self.beta, self.weighting = float(alpha), float(beta), weighting
        self.scale_invariant = bool(scale_invariant)

    def forward(self, *, inv_depth, image) -> TermOutput:
        if self.scale_invariant:
            inv_depth = without_scale_gradient(inv_depth)
        return TermOutput(*_inverse_depth_smoothness(inv_depth, image, self.alpha, self.beta, self.weighting))


def _inverse_depth_curvature(inv_depth, image, alpha, beta):
    check_map("inv_depth", inv_depth, 1)
    check_same_hw(inv_depth=inv_depth, image=image)
    if min(inv_depth.shape[-2:]) < 3:
        raise ValueError(f"inv_depth must be at least 3x3 pixels for second differences, got {tuple(inv_depth.shape)}")
    # kornia's 3x3 "diff" kernels, unnormalised: D(x-1) - 2D(x) + D(x+1), the mixed one 4x d2D/dxdy; replicate
    # padding would make a sloped plane bend at the border, so only interior pixels are kept.
    second = kornia.filters.spatial_gradient(inv_depth, mode="diff", order=2, normalized=False)[..., 1:-1, 1:-1]
    dxx, dxy, dyy = second.unbind(2)
    G = gradient_magnitude_weight(image, alpha, beta)[..., 1:-1, 1:-1]
    curvature = (dxx.abs() + 0.5 * dxy.abs() + dyy.abs()) * G  # |H|_1 with the mixed entry counted twice
    return curvature.mean(), lambda: torch.nn.functional.pad(curvature.detach(), (1, 1, 1, 1))


def inverse_depth_curvature(inv_depth: torch.Tensor, image: torch.Tensor, alpha: float = 1.0,
                            beta: float = 1.0) -> torch.Tensor:
    """Edge-aware second-order prior: ``G(p) (|d_xx D_inv(p)| + 2 |d_xy D_inv(p)| + |d_yy D_inv(p)|)``.

    Why: the inverse depth of any plane ``n . X = d`` seen by a pinhole camera is affine in the pixel,
    ``D_inv(p) = n . K^-1 p / d``, so its second differences vanish on every plane whatever its tilt, whereas the
    first-order prior (``inv_depth_smoothness``, and L_DN with NormalNet at (0, 0, -1)) is zero only on
    fronto-parallel ones. It penalises exactly what is not planar: pixel-scale roughness and bends. Central
    second differences (kornia's ``spatial_gradient(mode="diff", order=2)``) at the interior pixels, the mixed one
    as ``(D(x+1,y+1) - D(x+1,y-1) - D(x-1,y+1) + D(x-1,y-1)) / 4``; the weight is L_DN's
    ``G(p) = exp(-alpha |grad I(p)|^beta)``. Averaged over the interior pixels.

    Args:
        inv_depth: (B, 1, H, W) predicted inverse depth, H and W at least 3.
        image: (B, 3, H, W) reference image.

    Returns:
        Scalar.
    """
    return _inverse_depth_curvature(inv_depth, image, alpha, beta)[0]


@register_term("inv_depth_curvature")
class InverseDepthCurvature(LossTerm):
    """Second-order (planar) inverse-depth prior, beyond the paper; see :func:`inverse_depth_curvature`.

    Args:
        alpha, beta: edge weight parameters (as L_DN's).
    """

    def __init__(self, alpha: float = 1.0, beta: float = 1.0):
        super().__init__()
        self.alpha, self.beta = float(alpha), float(beta)

    def forward(self, *, inv_depth, image) -> TermOutput:
        return TermOutput(*_inverse_depth_curvature(inv_depth, image, self.alpha, self.beta))
