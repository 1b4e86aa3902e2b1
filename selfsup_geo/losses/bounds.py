"""Terms that read ground truth: the bounds of the synthetic benchmark, never part of a self-supervised loss.

- ``supervised_depth``: ``mean_p |log D(p) - log D_gt(p)|`` over pixels with ground truth: what the nets reach at
  a budget when they are told the answer (the upper bound of any self-supervised loss with the same nets).
- ``supervised_normals``: ``mean_p (1 - <N(p), N_gt(p)>)``, the same for NormalNet.
- ``depth_normal_gt``: L_DN with the ground-truth normals in place of NormalNet's, i.e. what a perfect NormalNet
  would give the depth through the paper's consistency term.
- ``depth_normal_region_oracle``: L_DN with NormalNet's normals, except on the true fronto-parallel (or tilted)
  surfaces, where the true normals stand in: what NormalNet right on just those surfaces would give the depth.

Ground truth comes at the input resolution; on the coarser levels of the loss pyramid it is resampled here:
depth by nearest neighbour (0 = unknown stays unknown), normals by area averaging and renormalising (pixels
whose average is shorter than 0.5, e.g. next to the sky, are dropped).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ..geometry import inv_depth_to_depth
from ..geometry._checks import check_map
from .base import LossTerm, TermOutput, masked_mean, register_term, without_scale_gradient
from .depth_normal import _depth_normal

__all__ = ["DepthNormalRegionOracle", "DepthNormalWithTrueNormals", "SupervisedDepth", "SupervisedNormals", "depth_at",
           "normals_at"]

ORACLE_REGIONS = ("fronto", "tilted")


def depth_at(depth_gt: torch.Tensor, size) -> torch.Tensor:
    """(B, 1, H, W) ground-truth depth (0 = unknown) at ``size``, nearest neighbour."""
    if tuple(depth_gt.shape[-2:]) == tuple(size):
        return depth_gt
    return F.interpolate(depth_gt, size=tuple(size), mode="nearest")


def normals_at(normals_gt: torch.Tensor, size) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 3, H, W) ground-truth unit normals (0 = unknown) at ``size`` and their (B, 1, H, W) validity."""
    if tuple(normals_gt.shape[-2:]) != tuple(size):
        normals_gt = F.interpolate(normals_gt, size=tuple(size), mode="area")
    length = normals_gt.norm(dim=1, keepdim=True)
    valid = length > 0.5
    return torch.where(valid, normals_gt / length.clamp_min(1e-6), torch.zeros_like(normals_gt)), valid


@register_term("supervised_depth")
class SupervisedDepth(LossTerm):
    """``mean_p |log D(p) - log D_gt(p)|`` over pixels with ``min_depth < D_gt < max_depth``.

    Args:
        min_depth, max_depth: the ground truth that counts (the evaluation's range: 1e-3 and 80 m).
    """

    def __init__(self, min_depth: float = 1e-3, max_depth: float = 80.0):
        super().__init__()
        self.min_depth, self.max_depth = float(min_depth), float(max_depth)

    def forward(self, *, inv_depth: torch.Tensor, depth_gt: torch.Tensor) -> TermOutput:
        check_map("inv_depth", inv_depth, 1)
        check_map("depth_gt", depth_gt, 1)
        gt = depth_at(depth_gt.to(inv_depth.dtype), inv_depth.shape[-2:])
        valid = (gt > self.min_depth) & (gt < self.max_depth)
        error = (inv_depth_to_depth(inv_depth).log() - gt.clamp_min(self.min_depth).log()).abs()
        return TermOutput(masked_mean(error, valid), lambda: (error * valid).detach())


@register_term("supervised_normals")
class SupervisedNormals(LossTerm):
    """``mean_p (1 - <N(p), N_gt(p)>)`` over pixels with ground-truth normals (cosine distance)."""

    def forward(self, *, normals: torch.Tensor, normals_gt: torch.Tensor) -> TermOutput:
        check_map("normals", normals, 3)
        check_map("normals_gt", normals_gt, 3)
        gt, valid = normals_at(normals_gt.to(normals.dtype), normals.shape[-2:])
        error = 1.0 - (normals * gt).sum(1, keepdim=True)
        return TermOutput(masked_mean(error, valid), lambda: (error * valid).detach())


@register_term("depth_normal_gt")
class DepthNormalWithTrueNormals(LossTerm):
    """L_DN (:func:`~selfsup_geo.losses.depth_normal_consistency`) with the ground-truth normals as N; where
    there is none (the sky) N = 0, which leaves those pixels free, as no normal constrains them.

    Args:
        alpha, beta: edge weight ``exp(-alpha |grad I|^beta)``, as L_DN's.
        scale_invariant: the term's value with no gradient along a uniform scaling of the inverse depth
            (:func:`~selfsup_geo.losses.base.without_scale_gradient`), so a strong weight cannot lower it by
            pushing the surfaces away; False (default) is the paper.
    """

    def __init__(self, alpha: float = 1.0, beta: float = 1.0, scale_invariant: bool = False):
        super().__init__()
        self.alpha, self.beta = float(alpha), float(beta)
        self.scale_invariant = bool(scale_invariant)

    def forward(self, *, inv_depth, normals_gt, K, image) -> TermOutput:
        normals, _ = normals_at(normals_gt.to(inv_depth.dtype), inv_depth.shape[-2:])
        if self.scale_invariant:
            inv_depth = without_scale_gradient(inv_depth)
        return TermOutput(*_depth_normal(inv_depth, normals, K, image, self.alpha, self.beta))


@register_term("depth_normal_region_oracle")
class DepthNormalRegionOracle(LossTerm):
    """L_DN with NormalNet's normals, except on one region of the true surfaces, where the true normals are N.

    ``region="fronto"``: pixels whose true normal is at most ``tilt_deg`` from the fronto-parallel (0, 0, -1)
    (the evaluation's split, :func:`~selfsup_geo.eval.regions.tilt_from_fronto_parallel_deg`); ``"tilted"``: the
    rest of the pixels with a true normal. The two bounds split the gap between the full model (NormalNet's
    normals everywhere) and bound (b) (``depth_normal_gt``, true normals everywhere) by where NormalNet is wrong.
    NormalNet gets L_DN's gradient only where its own normals are used.

    Args:
        region: ``"fronto"`` or ``"tilted"``: where the true normals replace NormalNet's.
        tilt_deg: the split, degrees from fronto-parallel (30, as the evaluation's regions).
        alpha, beta, scale_invariant: as L_DN's (:class:`~selfsup_geo.losses.DepthNormalConsistency`).
    """

    def __init__(self, region: str = "fronto", tilt_deg: float = 30.0, alpha: float = 1.0, beta: float = 1.0,
                 scale_invariant: bool = False):
        super().__init__()
        if region not in ORACLE_REGIONS:
            raise ValueError(f"region must be one of {ORACLE_REGIONS}, got {region!r}")
        if not 0.0 < tilt_deg < 90.0:
            raise ValueError(f"tilt_deg must be in (0, 90) degrees, got {tilt_deg!r}")
        self.region, self.tilt_deg = region, float(tilt_deg)
        self.alpha, self.beta, self.scale_invariant = float(alpha), float(beta), bool(scale_invariant)

    def forward(self, *, inv_depth, normals, normals_gt, K, image) -> TermOutput:
        check_map("normals", normals, 3)
        true, valid = normals_at(normals_gt.to(normals.dtype), normals.shape[-2:])
        # The evaluation's own split (imported here: the loss package does not load the evaluation's at import).
        from ..eval.regions import tilt_from_fronto_parallel_deg

        fronto = tilt_from_fronto_parallel_deg(true) <= self.tilt_deg
        replace = valid & (fronto if self.region == "fronto" else ~fronto)
        mixed = torch.where(replace, true, normals)
        if self.scale_invariant:
            inv_depth = without_scale_gradient(inv_depth)
        return TermOutput(*_depth_normal(inv_depth, mixed, K, image, self.alpha, self.beta))
