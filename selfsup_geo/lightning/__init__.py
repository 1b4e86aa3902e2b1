"""Lightning wiring: the LightningModule that trains the three nets, and its callbacks and plugins."""

from .callbacks import DepthProtocolCallback, NormalProtocolCallback
from .curves import LearningCurves
from .module import SelfSupGeoModule
from .reliability import AtomicCheckpointIO, LastCheckpoint, NonFiniteError, NonFiniteGuard
from .visualization import VisualizationCallback

__all__ = [
    "AtomicCheckpointIO",
    "DepthProtocolCallback",
    "LastCheckpoint",
    "LearningCurves",
    "NonFiniteError",
    "NonFiniteGuard",
    "NormalProtocolCallback",
    "SelfSupGeoModule",
    "VisualizationCallback",
]
