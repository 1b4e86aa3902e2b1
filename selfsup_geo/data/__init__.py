"""Datasets: the embedded synthetic street world (default) and, alongside it, real-data modules."""

from .synthetic import (
    RayHits,
    Rendering,
    SyntheticDataModule,
    SyntheticStreetDataset,
    SyntheticWorld,
    kitti_intrinsics,
)

__all__ = [
    "RayHits",
    "Rendering",
    "SyntheticDataModule",
    "SyntheticStreetDataset",
    "SyntheticWorld",
    "kitti_intrinsics",
]
