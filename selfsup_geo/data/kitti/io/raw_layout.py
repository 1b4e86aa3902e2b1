"""The raw data's layout (``DATE/DRIVE/image_0c/data``, ``velodyne_points/data``) and its velodyne scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import KittiFormatError

__all__ = ["load_velodyne_points", "raw_image_path", "velodyne_path", "write_velodyne_points"]


def raw_image_path(root: str | Path, folder: str, frame: int, cam: int = 2) -> Path:
    """``root/folder/image_0{cam}/data/%010d.png``, or the ``.jpg`` next to it when only that exists
    (monodepth2 users often convert the PNGs to JPEG). A missing frame gives the ``.png`` path."""
    png = Path(root) / folder / f"image_0{cam}" / "data" / f"{int(frame):010d}.png"
    jpg = png.with_suffix(".jpg")
    return jpg if not png.exists() and jpg.exists() else png


def velodyne_path(root: str | Path, folder: str, frame: int) -> Path:
    """``root/folder/velodyne_points/data/%010d.bin``."""
    return Path(root) / folder / "velodyne_points" / "data" / f"{int(frame):010d}.bin"


def load_velodyne_points(path: str | Path) -> np.ndarray:
    """A velodyne scan: (N, 4) float32 x y z reflectance, velodyne frame (x forward, y left, z up), metres.

    Raises:
        KittiFormatError: missing file, or a size that is not a whole number of points.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise KittiFormatError(f"{path}: velodyne scan not found") from None
    if size % 16:
        raise KittiFormatError(
            f"{path}: truncated: {size} bytes, expected a multiple of 16 (4 float32 per point)"
        )
    return np.fromfile(path, dtype="<f4").reshape(-1, 4)


def write_velodyne_points(path: str | Path, points: np.ndarray) -> None:
    """Write (N, 4) x y z reflectance as KITTI's little-endian float32 ``.bin``."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 4:
        raise ValueError(f"velodyne points must be (N, 4) x y z reflectance, got {points.shape}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    points.astype("<f4").tofile(path)
