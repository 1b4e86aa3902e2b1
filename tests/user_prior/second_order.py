"""What a user writes to add a prior: this file, plus one YAML file (see docs/extending.md)."""

import torch

from selfsup_geo.lightning import SelfSupGeoModule
from selfsup_geo.losses import LossTerm, TermOutput, register_term
from selfsup_geo.losses.base import directional_edge_weights


def second_order_smoothness(inv_depth: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """sum_p |d_xx D_inv(p)| e^{-|d_x I(p)|} + |d_yy D_inv(p)| e^{-|d_y I(p)|}: penalises curvature, not slope,
    so slanted planes cost nothing (unlike first-order inverse-depth smoothness)."""
    wx, wy = directional_edge_weights(image)
    dxx = inv_depth[..., 2:] - 2 * inv_depth[..., 1:-1] + inv_depth[..., :-2]
    dyy = inv_depth[..., 2:, :] - 2 * inv_depth[..., 1:-1, :] + inv_depth[..., :-2, :]
    return (dxx.abs() * wx[..., 1:]).mean() + (dyy.abs() * wy[..., 1:, :]).mean()


@register_term("second_order_smoothness")
class SecondOrderSmoothness(LossTerm):
    """Edge-aware second-order inverse-depth smoothness; see :func:`second_order_smoothness`."""

    def forward(self, *, inv_depth, image) -> TermOutput:
        return TermOutput(second_order_smoothness(inv_depth, image))


class SecondOrderModule(SelfSupGeoModule):
    """The same prior added by subclassing the LightningModule instead of as a loss term."""

    def __init__(self, *args, second_order_weight: float = 1.0, **kwargs):
        super().__init__(*args, **kwargs)
        self.second_order_weight = second_order_weight

    def extra_losses(self, inputs):
        return {"second_order": self.second_order_weight * second_order_smoothness(inputs["inv_depth"],
                                                                                    inputs["image"])}
