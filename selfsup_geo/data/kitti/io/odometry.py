"""KITTI odometry: the sequences' file layout and the ground-truth pose files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import KittiFormatError, location

__all__ = [
    "odometry_calib_path",
    "odometry_image_path",
    "odometry_poses_path",
    "read_odometry_poses",
    "write_odometry_poses",
]


def _seq(seq: int | str) -> str:
    return f"{int(seq):02d}"


def odometry_image_path(root: str | Path, seq: int | str, frame: int, cam: int = 2) -> Path:
    """``root/sequences/XX/image_{cam}/%06d.png``."""
    return Path(root) / "sequences" / _seq(seq) / f"image_{cam}" / f"{int(frame):06d}.png"


def odometry_calib_path(root: str | Path, seq: int | str) -> Path:
    """``root/sequences/XX/calib.txt``."""
    return Path(root) / "sequences" / _seq(seq) / "calib.txt"


def odometry_poses_path(root: str | Path, seq: int | str) -> Path:
    """``root/poses/XX.txt``."""
    return Path(root) / "poses" / f"{_seq(seq)}.txt"


def read_odometry_poses(path: str | Path) -> np.ndarray:
    """Ground-truth poses: (N, 4, 4) float64, line i = row-major 3x4 pose of camera 0 at frame i in frame 0's
    coordinates (T_cam_i_to_cam_0, i.e. T_cam_to_world with the world = camera 0 at frame 0).

    Raises:
        KittiFormatError: missing or empty file, or a line without exactly 12 numbers (naming file and line).
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise KittiFormatError(f"{path}: pose file not found") from None
    poses = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            values = []
        if len(values) != 12:
            raise KittiFormatError(
                f"{location(path, number)}: expected 12 numbers (a row-major 3x4 pose), got {line.strip()[:80]!r}"
            )
        pose = np.eye(4)
        pose[:3] = np.reshape(values, (3, 4))
        poses.append(pose)
    if not poses:
        raise KittiFormatError(f"{path}: pose file is empty, expected one 3x4 pose (12 numbers) per line")
    return np.stack(poses)


def write_odometry_poses(path: str | Path, poses: np.ndarray) -> None:
    """Write (N, 4, 4) poses as KITTI does: the top 3x4 rows, 12 values per line, ``%e``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        "".join(" ".join(f"{v:e}" for v in p[:3].ravel()) + "\n" for p in np.asarray(poses)), encoding="utf-8"
    )
