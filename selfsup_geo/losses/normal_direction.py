"""L_N: fixes the sign ambiguity of the predicted normals with normals computed from the predicted depth."""

from __future__ import annotations

import torch

from ..geometry import inv_depth_to_depth, normals_from_depth
from ..geometry._checks import check_map, check_same_hw
from .base import LossTerm, TermOutput, register_term

__all__ = ["NormalDirection", "normal_direction"]


def _normal_direction(normals, inv_depth, K, detach_target):
    check_map("normals", normals, 3)
    check_same_hw(normals=normals, inv_depth=inv_depth)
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
    """

    def __init__(self, detach_target: bool = False):
        super().__init__()
        self.detach_target = bool(detach_target)

    def forward(self, *, normals, inv_depth, K) -> TermOutput:
        return TermOutput(*_normal_direction(normals, inv_depth, K, self.detach_target))
