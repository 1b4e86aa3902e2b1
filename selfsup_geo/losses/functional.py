"""The functional twins of the loss terms: each returns a scalar, the mean over the pixels it is defined on."""

from .depth_normal import depth_normal_consistency
from .normal_direction import normal_direction
from .photometric import photometric_error, photometric_loss
from .smoothness import inverse_depth_curvature, inverse_depth_smoothness, normal_smoothness
from .temporal import depth_temporal_consistency, normal_temporal_consistency

__all__ = [
    "depth_normal_consistency",
    "depth_temporal_consistency",
    "inverse_depth_curvature",
    "inverse_depth_smoothness",
    "normal_direction",
    "normal_smoothness",
    "normal_temporal_consistency",
    "photometric_error",
    "photometric_loss",
]
