"""Loss terms of Zhan et al. (ICRA 2019) as composable modules, their functional twins, and CompositeLoss.

To add a prior: subclass :class:`LossTerm`, decorate it with ``@register_term("my_prior")`` (or point a config
at it with ``_target_``), and list it in a ``conf/loss/*.yaml``. See docs/losses.md.
"""

from . import functional
from .base import LossTerm, TermOutput, available_terms, masked_mean, register_term
from .bounds import DepthNormalRegionOracle, DepthNormalWithTrueNormals, SupervisedDepth, SupervisedNormals
from .composite import CompositeLoss, CompositeOutput, LossConfigError
from .depth_normal import DepthNormalConsistency
from .normal_direction import NormalDirection
from .photometric import PhotometricLoss
from .smoothness import InverseDepthCurvature, InverseDepthSmoothness, NormalSmoothness
from .temporal import DepthTemporalConsistency, NormalTemporalConsistency

__all__ = [
    "CompositeLoss",
    "CompositeOutput",
    "DepthNormalConsistency",
    "DepthNormalRegionOracle",
    "DepthNormalWithTrueNormals",
    "DepthTemporalConsistency",
    "InverseDepthCurvature",
    "InverseDepthSmoothness",
    "LossConfigError",
    "LossTerm",
    "NormalDirection",
    "NormalSmoothness",
    "NormalTemporalConsistency",
    "PhotometricLoss",
    "SupervisedDepth",
    "SupervisedNormals",
    "TermOutput",
    "available_terms",
    "functional",
    "masked_mean",
    "register_term",
]
