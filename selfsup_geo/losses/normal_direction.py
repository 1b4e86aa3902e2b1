"""L_N: fixes the sign ambiguity of the predicted normals with normals computed from the predicted depth."""

from __future__ import annotations

import torch
from kornia.filters import box_blur

from ..geometry import inv_depth_to_depth, normals_from_depth
from ..geometry._checks import check_map, check_same_hw
from .base import LossTerm, TermOutput, channel_squared_l2, register_term

__all__ = ["NormalDirection", "depth_trust_weight", "normal_direction"]


def depth_trust_weight(depth: torch.Tensor, half_weight_depth: float) -> torch.Tensor:
    """``w(p) = 1 / (1 + (D(p) / D_half)^2)``: how far the normals of a stereo-trained depth can be trusted.

    A disparity error of ``s`` pixels is a depth error ``D^2 s / (f b)``; over the ``D / f`` metres one pixel
    spans at that depth it tilts the surface by ``D s / b``. The normals' error grows like the depth, their variance
    like its square, and ``w`` is the inverse-variance weight, 1 near the camera and ``1/2`` at ``D_half``.
    The depth is data here: no gradient flows through the weight.

    Args:
        depth: (B, 1, H, W) z-depth in metres.
        half_weight_depth: ``D_half`` in metres, > 0.

    Returns:
        (B, 1, H, W) weights in (0, 1].
    """
    return (1.0 + (depth.detach() / half_weight_depth).pow(2)).reciprocal()


def _normal_direction(normals, inv_depth, K, detach_target, target_blur=0, half_weight_depth=None):
    check_map("normals", normals, 3)
    check_same_hw(normals=normals, inv_depth=inv_depth)
    depth = inv_depth_to_depth(inv_depth)
    if target_blur:
        # A box filter of the inverse depth keeps a plane exactly (1/D is affine in the pixel on a plane) and
        # averages pixel-to-pixel roughness away before it is differentiated.
        inv_depth = box_blur(inv_depth, (2 * target_blur + 1, 2 * target_blur + 1), border_type="replicate")
        target = normals_from_depth(inv_depth_to_depth(inv_depth), K.to(normals.dtype))
    else:
        target = normals_from_depth(depth, K.to(normals.dtype))
    if detach_target:
        target = target.detach()
    pixel = channel_squared_l2(normals, target, 0.5)  # 1/2 ||N - N_c||^2
    if half_weight_depth is None:
        return pixel.mean(), pixel.detach
    # The inverse-variance weighted mean sum_p w(p) e(p) / sum_p w(p): its weights average to 1, so the term
    # keeps the scale of the paper's plain mean (and a weight searched for it), whatever share of the image is far.
    weight = depth_trust_weight(depth, half_weight_depth)
    return (weight * pixel).sum() / weight.sum(), lambda: (weight * pixel).detach()


def normal_direction(normals: torch.Tensor, inv_depth: torch.Tensor, K: torch.Tensor,
                     detach_target: bool = False) -> torch.Tensor:
    """L_N = 1/(2N) sum_p ||N(p) - N_c(p)||^2   (paper Eq. "normal_Euclidean")

    ``N_c`` are the mean-cross-product normals of the predicted depth (facing the camera), N the pixel count.

    Args:
        normals: (B, 3, H, W) predicted unit normals.
        inv_depth: (B, 1, H, W) predicted inverse depth.
        K: (B, 3, 3) intrinsics.
        detach_target: stop the gradient into the depth through ``N_c`` (off: both nets learn from it).

    Returns:
        Scalar.
    """
    return _normal_direction(normals, inv_depth, K, detach_target)[0]


@register_term("normal_direction")
class NormalDirection(LossTerm):
    """L_N; see :func:`normal_direction`.

    Args:
        detach_target: stop the gradient into DepthNet through the computed normals.
        target_blur: radius r in pixels of a (2r+1)^2 box filter of the inverse depth before ``N_c`` is computed
            from it (0 = the paper). A trained depth is rough from pixel to pixel, and its normals, which
            difference it, lie almost across the line of sight (docs/benchmarks.md); the filter keeps planes.
        half_weight_depth: metres; weight each pixel by :func:`depth_trust_weight` of the predicted depth, the
            inverse variance of a stereo depth's normals, in a weighted mean (null = the paper's plain mean). Far
            away a depth-derived teacher is undetermined: at 64x208 every depth's normals, a supervised depth's
            included, are 76-79 degrees off on far fronto-parallel surfaces (docs/benchmarks.md).
    """

    def __init__(self, detach_target: bool = False, target_blur: int = 0, half_weight_depth: float | None = None):
        super().__init__()
        if isinstance(target_blur, bool) or int(target_blur) != target_blur or target_blur < 0:
            raise ValueError(f"target_blur must be a non-negative integer (pixels), got {target_blur!r}")
        if half_weight_depth is not None and (isinstance(half_weight_depth, bool)
                                              or not isinstance(half_weight_depth, (int, float))
                                              or not half_weight_depth > 0 or half_weight_depth == float("inf")):
            raise ValueError(f"half_weight_depth must be a positive number of metres or null (off), "
                             f"got {half_weight_depth!r}")
        self.detach_target, self.target_blur = bool(detach_target), int(target_blur)
        self.half_weight_depth = None if half_weight_depth is None else float(half_weight_depth)

    def forward(self, *, normals, inv_depth, K) -> TermOutput:
        return TermOutput(*_normal_direction(normals, inv_depth, K, self.detach_target, self.target_blur,
                                             self.half_weight_depth))
