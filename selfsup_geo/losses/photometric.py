"""L_P: photometric consistency with the right image (known baseline) and the previous image (predicted pose)."""

from __future__ import annotations

import torch
from kornia.metrics import ssim

from ..geometry import inv_depth_to_depth, inverse_warp
from ..geometry._checks import check_map, check_same_hw
from .base import LossTerm, TermOutput, masked_mean, register_term

__all__ = ["PhotometricLoss", "photometric_error", "photometric_loss"]


CHANNEL_REDUCTIONS = ("mean", "sum")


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
    error = (target - warped).abs().mean(1, keepdim=True)
    if ssim_weight > 0:
        dssim = (1.0 - ssim(target, warped, window_size=3, max_val=1.0)).mean(1, keepdim=True) / 2
        error = (1.0 - ssim_weight) * error + ssim_weight * dssim.clamp(0, 1)
    return error * target.shape[1] if channel_reduction == "sum" else error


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

    The paper's weights were found with Depth-VO-Feat's units: intensities x 1.02 summed over the three channels
    (``intensity_scale=1.02, channel_reduction="sum"``, the shipped configs); docs/losses.md, "Units".
    """

    def __init__(self, stereo: bool = True, temporal: bool = True, ssim_weight: float = 0.0,
                 intensity_scale: float = 1.0, channel_reduction: str = "mean"):
        super().__init__()
        if not (stereo or temporal):
            raise ValueError("PhotometricLoss needs stereo=true or temporal=true (both false leaves nothing to warp)")
        if not 0.0 <= ssim_weight <= 1.0:
            raise ValueError(f"ssim_weight must be in [0, 1], got {ssim_weight}")
        if not intensity_scale > 0:
            raise ValueError(f"intensity_scale must be positive, got {intensity_scale}")
        self.stereo, self.temporal, self.ssim_weight = stereo, temporal, float(ssim_weight)
        if channel_reduction not in CHANNEL_REDUCTIONS:
            raise ValueError(f"channel_reduction must be one of {CHANNEL_REDUCTIONS}, got {channel_reduction!r}")
        self.intensity_scale, self.channel_reduction = float(intensity_scale), channel_reduction

    def needs(self) -> set[str]:
        names = {"image", "inv_depth", "K"}
        if self.stereo:
            names |= {"image_stereo", "T_stereo"}
        if self.temporal:
            names |= {"image_prev", "T_t_to_prev"}
        return names

    def forward(self, *, image: torch.Tensor, inv_depth: torch.Tensor, K: torch.Tensor,
                image_stereo: torch.Tensor | None = None, T_stereo: torch.Tensor | None = None,
                image_prev: torch.Tensor | None = None, T_t_to_prev: torch.Tensor | None = None) -> TermOutput:
        depth = inv_depth_to_depth(inv_depth)
        pairs = []
        if self.stereo:
            pairs.append(("image_stereo", image_stereo, "T_stereo", T_stereo))
        if self.temporal:
            pairs.append(("image_prev", image_prev, "T_t_to_prev", T_t_to_prev))
        total, pixel_map = image.new_zeros(()), image.new_zeros(depth.shape)
        for src_name, src, pose_name, pose in pairs:
            if src is None or pose is None:
                raise KeyError(f"PhotometricLoss({src_name.split('_')[-1]}=true) needs {src_name!r} and "
                               f"{pose_name!r} in its inputs")
            warped, valid = inverse_warp(src, depth, pose, K)
            error = self.intensity_scale * photometric_error(image, warped, self.ssim_weight,
                                                             self.channel_reduction)
            total = total + masked_mean(error, valid)
            pixel_map = pixel_map + error.detach() * valid
        return TermOutput(total, pixel_map)
