"""Lightning wiring: the LightningModule that trains the three nets, and its callbacks."""

from .module import SelfSupGeoModule

__all__ = ["SelfSupGeoModule"]
