"""L_P: photometric consistency with the right image (known baseline) and the previous image (predicted pose)."""

from __future__ import annotations

from typing import NamedTuple

import torch
from kornia.metrics import ssim

from ..geometry import inv_depth_to_depth, project_to_source, sample
from ..geometry._checks import check_map, check_same_hw
from .base import LossTerm, TermOutput, channel_l1, masked_mean, register_term
from .reprojection import automask, min_reprojection, stereo_occlusion

__all__ = ["PhotometricLoss", "PhotometricSelection", "photometric_error", "photometric_loss"]

_IN_FRONT_Z = 1e-3  # metres, as ``project_to_source``: nearer points are behind the source camera


CHANNEL_REDUCTIONS = ("mean", "sum")
AUTOMASK_VIEWS = ("stereo", "temporal")


def photometric_error(target: torch.Tensor, warped: torch.Tensor, ssim_weight: float = 0.0,
                      channel_reduction: str = "mean") -> torch.Tensor:
    """Per-pixel error ``(1 - w) |I - W(I')| + w (1 - SSIM) / 2``, reduced over colour channels.

    ``ssim_weight = 0`` is the paper's plain L1; 0.85 is the SSIM mix of Godard et al. (kornia's SSIM, 3x3).
    ``channel_reduction``: ``"mean"`` over the channels, or ``"sum"`` as a Caffe AbsLoss over all elements counts
    them (Depth-VO-Feat, the setting of the paper's weights; docs/losses.md, "Units").

    Args:
        target, warped: (B, C, H, W) images in [0, 1].

    Returns:
        (B, 1, H, W) error.
    """
    if channel_reduction not in CHANNEL_REDUCTIONS:
        raise ValueError(f"channel_reduction must be one of {CHANNEL_REDUCTIONS}, got {channel_reduction!r}")
    channels = target.shape[1]
    if ssim_weight == 0:  # the paper's plain L1, the channel reduction folded in
        return channel_l1(target, warped, 1.0 if channel_reduction == "sum" else 1.0 / channels)
    error = channel_l1(target, warped, 1.0 / channels)
    dssim = (1.0 - ssim(target, warped, window_size=3, max_val=1.0)).mean(1, keepdim=True) / 2
    error = (1.0 - ssim_weight) * error + ssim_weight * dssim.clamp(0, 1)
    return error * channels if channel_reduction == "sum" else error


def photometric_loss(target: torch.Tensor, warped: torch.Tensor, valid: torch.Tensor,
                     ssim_weight: float = 0.0, channel_reduction: str = "mean") -> torch.Tensor:
    """``sum_p |I(p) - W(I', p')|`` over valid pixels, as a mean (paper Eq. L_P, one of its two halves).

    Args:
        target: (B, C, H, W) reference image I_L^t.
        warped: (B, C, H, W) source image warped into the reference view.
        valid: (B, 1, H, W) bool, where the warp lands in the source view.
        ssim_weight: 0 for the paper's L1; see :func:`photometric_error`.
        channel_reduction: "mean" or "sum" over the colour channels.

    Returns:
        Scalar mean over valid pixels (0 when none is valid).
    """
    check_map("target", target)
    check_same_hw(target=target, warped=warped, valid=valid)
    return masked_mean(photometric_error(target, warped, ssim_weight, channel_reduction), valid)


class PhotometricSelection(NamedTuple):
    """What :class:`PhotometricLoss` compared, per source view (stereo first, then temporal).

    errors, masks: per source (B, 1, H, W) error and bool mask of the pixels it counts (in view, and where
    switched on, not occluded and not auto-masked); with ``min_reprojection`` one entry, the minimum, whose mask
    is where any source counts.
    """

    errors: list[torch.Tensor]
    masks: list[torch.Tensor]


@register_term("photometric")
class PhotometricLoss(LossTerm):
    """L_P = sum_p |I_L^t(p) - W(I_R^t, p')| + |I_L^t(p) - W(I_L^{t-1}, p'')|   (paper, Eq. for L_P)

    with ``p' = K T_{L->R} D(p) K^-1 p`` (known baseline) and ``p'' = K T_{t->t-1} D(p) K^-1 p`` (PoseNet).
    Each half is a mean over the pixels whose warp lands in view and in front of the source camera.

    Args:
        stereo: use the right image at t.
        temporal: use the left image at t-1 with the predicted pose.
        ssim_weight: 0 (paper) for plain L1; 0.85 mixes in SSIM.
        intensity_scale: unit of the images' intensities: 1 for [0, 1], 255 for 8-bit grey levels, 1.02 for
            Depth-VO-Feat's 0.004 x grey level.
        channel_reduction: ``"mean"`` or ``"sum"`` over the colour channels.
        min_reprojection: the per-pixel minimum over the source views instead of the sum of their means
            (Godard et al. 2019): one mean over the pixels that any source sees.
        automask: count a pixel only where the warped source matches better than the unwarped one (Godard et al.
            2019); with ``min_reprojection``, the minimum against the minimum of the unwarped errors.
        automask_views: the source views auto-masking tests, of ``("stereo", "temporal")`` (both, as Godard et al.
            on their sources). ``["temporal"]`` leaves the stereo half whole (the stereo pair is taken at one
            instant, so independent motion never breaks its warp); on the moving street it loses to masking both
            views, on the moving cars too (docs/benchmarks.md, the moving street).
        occlusion_mask: drop target pixels hidden in the stereo view (:func:`~.reprojection.stereo_occlusion`).

    The paper's weights were found with Depth-VO-Feat's units: intensities x 1.02 summed over the three channels
    (``intensity_scale=1.02, channel_reduction="sum"``, the shipped configs); docs/losses.md, "Units". The three
    refinements are off in the paper's configs (docs/losses.md, "Photometric refinements").
    """

    def __init__(self, stereo: bool = True, temporal: bool = True, ssim_weight: float = 0.0,
                 intensity_scale: float = 1.0, channel_reduction: str = "mean", min_reprojection: bool = False,
                 automask: bool = False, occlusion_mask: bool = False,
                 automask_views: tuple[str, ...] | list[str] = ("stereo", "temporal")):
        super().__init__()
        if not (stereo or temporal):
            raise ValueError("PhotometricLoss needs stereo=true or temporal=true (both false leaves nothing to warp)")
        if not 0.0 <= ssim_weight <= 1.0:
            raise ValueError(f"ssim_weight must be in [0, 1], got {ssim_weight}")
        if not intensity_scale > 0:
            raise ValueError(f"intensity_scale must be positive, got {intensity_scale}")
        if occlusion_mask and not stereo:
            raise ValueError("PhotometricLoss(occlusion_mask=true) masks the stereo view; it needs stereo=true")
        self.stereo, self.temporal, self.ssim_weight = stereo, temporal, float(ssim_weight)
        if channel_reduction not in CHANNEL_REDUCTIONS:
            raise ValueError(f"channel_reduction must be one of {CHANNEL_REDUCTIONS}, got {channel_reduction!r}")
        self.intensity_scale, self.channel_reduction = float(intensity_scale), channel_reduction
        self.min_reprojection, self.automask, self.occlusion_mask = (bool(min_reprojection), bool(automask),
                                                                     bool(occlusion_mask))
        views = tuple(automask_views)
        if not views or any(v not in AUTOMASK_VIEWS for v in views) or len(set(views)) != len(views):
            raise ValueError(f"automask_views must name distinct views of {AUTOMASK_VIEWS}, got {automask_views!r}")
        if automask and not any((v == "stereo" and stereo) or (v == "temporal" and temporal) for v in views):
            raise ValueError(f"automask_views={list(views)} names no view this PhotometricLoss uses "
                             f"(stereo={stereo}, temporal={temporal})")
        self.automask_views = views

    def needs(self) -> set[str]:
        names = {"image", "inv_depth", "K"}
        if self.stereo:
            names |= {"image_stereo", "T_stereo"}
        if self.temporal:
            names |= {"image_prev", "T_t_to_prev"}
        return names

    def _error(self, image: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
        return self.intensity_scale * photometric_error(image, other, self.ssim_weight, self.channel_reduction)

    def select(self, *, image: torch.Tensor, inv_depth: torch.Tensor, K: torch.Tensor,
               image_stereo: torch.Tensor | None = None, T_stereo: torch.Tensor | None = None,
               image_prev: torch.Tensor | None = None, T_t_to_prev: torch.Tensor | None = None
               ) -> PhotometricSelection:
        """The per-source errors and the masks of the pixels they count (same inputs as ``forward``)."""
        depth = inv_depth_to_depth(inv_depth)
        pairs = []
        if self.stereo:
            pairs.append(("stereo", "image_stereo", image_stereo, "T_stereo", T_stereo))
        if self.temporal:
            pairs.append(("temporal", "image_prev", image_prev, "T_t_to_prev", T_t_to_prev))
        errors, masks, identities = [], [], []
        for view, src_name, src, pose_name, pose in pairs:
            if src is None or pose is None:
                raise KeyError(f"PhotometricLoss({view}=true) needs {src_name!r} and "
                               f"{pose_name!r} in its inputs")
            pixels, points_src, valid = project_to_source(depth, pose, K)
            errors.append(self._error(image, sample(src, pixels)))
            if self.occlusion_mask and view == "stereo":
                in_front = points_src[:, 2:3] > _IN_FRONT_Z
                valid = valid & ~stereo_occlusion(pixels, in_front, pose[..., 0, 3].expand(depth.shape[0]))
            masks.append(valid)
            tested = self.automask and view in self.automask_views
            identities.append(self._error(image, src).detach() if tested else None)  # None: not auto-masked
        if self.min_reprojection:
            error, usable = min_reprojection(errors, masks)
            if self.automask:
                identity = torch.stack([i for i in identities if i is not None]).min(0).values
                usable = usable & automask(error, identity)
            return PhotometricSelection([error], [usable])
        masks = [m if i is None else m & automask(e, i) for e, m, i in zip(errors, masks, identities, strict=True)]
        return PhotometricSelection(errors, masks)

    def forward(self, *, image: torch.Tensor, inv_depth: torch.Tensor, K: torch.Tensor,
                image_stereo: torch.Tensor | None = None, T_stereo: torch.Tensor | None = None,
                image_prev: torch.Tensor | None = None, T_t_to_prev: torch.Tensor | None = None) -> TermOutput:
        errors, masks = self.select(image=image, inv_depth=inv_depth, K=K, image_stereo=image_stereo,
                                    T_stereo=T_stereo, image_prev=image_prev, T_t_to_prev=T_t_to_prev)
        total = sum(masked_mean(e, m) for e, m in zip(errors, masks, strict=True))
        return TermOutput(total, lambda: sum(e.detach() * m for e, m in zip(errors, masks, strict=True)))
