"""L_N: fixes the sign ambiguity of the predicted normals with normals computed from the predicted depth."""

from __future__ import annotations

import torch
from kornia.filters import box_blur

from ..geometry import inv_depth_to_depth, normals_from_depth
from ..geometry._checks import check_map, check_same_hw
from .base import LossTerm, TermOutput, register_term

__all__ = ["NormalDirection", "normal_direction"]


def _normal_direction(normals, inv_depth, K, detach_target, target_blur=0):
    check_map("normals", normals, 3)
    check_same_hw(normals=normals, inv_depth=inv_depth)
    if target_blur:
        # A box filter of the inverse depth keeps a plane exactly (1/D is affine in the pixel on a plane) and
        # averages pixel-to-pixel roughness away before it is differentiated.
        inv_depth = box_blur(inv_depth, (2 * target_blur + 1, 2 * target_blur + 1), border_type="replicate")
    target = normals_from_depth(inv_depth_to_depth(inv_depth), K.to(normals.dtype))
    if detach_target:
        target = target.detach()
    pixel = 0.5 * (normals - target).pow(2).sum(1, keepdim=True)
    return pixel.mean(), pixel.detach()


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
    """

    def __init__(self, detach_target: bool = False, target_blur: int = 0):
        super().__init__()
        if isinstance(target_blur, bool) or int(target_blur) != target_blur or target_blur < 0:
            raise ValueError(f"target_blur must be a non-negative integer (pixels), got {target_blur!r}")
        self.detach_target, self.target_blur = bool(detach_target), int(target_blur)

    def forward(self, *, normals, inv_depth, K) -> TermOutput:
        return TermOutput(*_normal_direction(normals, inv_depth, K, self.detach_target, self.target_blur))
