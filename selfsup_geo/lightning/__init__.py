"""Lightning wiring: the LightningModule that trains the three nets, and its callbacks."""

from .callbacks import DepthProtocolCallback, NormalProtocolCallback
from .module import SelfSupGeoModule

__all__ = ["DepthProtocolCallback", "NormalProtocolCallback", "SelfSupGeoModule"]
