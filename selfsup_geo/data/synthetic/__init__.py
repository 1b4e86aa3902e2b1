"""Synthetic street world: procedural KITTI-like drives rendered on the fly with exact ground truth.

See docs/data.md. ``python -m selfsup_geo.data.synthetic --preview out.png`` writes a contact sheet.
"""

from .camera import BASELINE, CAMERA_HEIGHT, kitti_intrinsics
from .datamodule import SyntheticDataModule
from .dataset import SPLITS, SyntheticStreetDataset
from .render import Rendering
from .world import RayHits, SyntheticWorld

__all__ = [
    "BASELINE",
    "CAMERA_HEIGHT",
    "SPLITS",
    "RayHits",
    "Rendering",
    "SyntheticDataModule",
    "SyntheticStreetDataset",
    "SyntheticWorld",
    "kitti_intrinsics",
]
