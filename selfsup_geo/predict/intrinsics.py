"""Camera intrinsics at the input's size: ``[fx, fy, cx, cy]``, a 3x3 text file or a KITTI calibration file,
else KITTI's normalised ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import ListConfig

from .errors import PredictError

__all__ = ["default_intrinsics", "load_intrinsics"]


def load_intrinsics(spec) -> np.ndarray | None:
    """Intrinsics (3, 3) at the input image's size, from ``[fx, fy, cx, cy]``, a text file holding a 3x3
    matrix, or a KITTI calibration file (``P_rect_02`` of the raw data's calib_cam_to_cam.txt, or ``P2`` of
    an odometry calib.txt: K is the left 3x3 of the projection). None gives None.
    """
    if spec is None:
        return None
    if isinstance(spec, (list, tuple, ListConfig)):
        values = list(spec)
        if len(values) != 4 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in values
        ):
            raise PredictError(
                f"intrinsics={values!r}: expected [fx, fy, cx, cy] (4 numbers, pixels at the "
                "input image's size) or the path of a calibration file"
            )
        fx, fy, cx, cy = (float(v) for v in values)
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return _check_K(K, f"intrinsics={values!r}")
    path = Path(str(spec)).expanduser()
    if not path.is_file():
        raise PredictError(f"intrinsics file {str(path)!r}: no such file")
    text = path.read_text(errors="replace")
    if ":" in text:
        return _check_K(_kitti_K(path), f"intrinsics file {str(path)!r}")
    try:
        values = np.loadtxt(path, dtype=np.float64, ndmin=1).ravel()
    except ValueError as err:
        raise PredictError(f"intrinsics file {str(path)!r}: not a matrix of numbers ({err})") from None
    if values.size != 9:
        raise PredictError(
            f"intrinsics file {str(path)!r}: expected a 3x3 matrix (9 numbers), got "
            f"{values.size} numbers; or give a KITTI calib file with P_rect_02 / P2"
        )
    return _check_K(values.reshape(3, 3), f"intrinsics file {str(path)!r}")


def _kitti_K(path: Path) -> np.ndarray:
    from ..data.kitti.calib import read_calib_file  # the KITTI reader's parser and errors
    from ..data.kitti.errors import KittiFormatError

    try:
        calib = read_calib_file(path)
    except KittiFormatError as err:
        raise PredictError(f"intrinsics file: {err}") from None
    for key in ("P_rect_02", "P2"):
        value = calib.get(key)
        if value is None:
            continue
        if isinstance(value, str) or value.shape != (12,):
            size = "text" if isinstance(value, str) else f"{value.size} values"
            raise PredictError(f"intrinsics file {str(path)!r}: {key} has {size}, expected 12 numbers (3x4)")
        return value.reshape(3, 4)[:, :3].copy()
    raise PredictError(
        f"intrinsics file {str(path)!r}: no P_rect_02 (raw calib_cam_to_cam.txt) or P2 "
        f"(odometry calib.txt) entry; it has: {', '.join(calib)}"
    )


def _check_K(K: np.ndarray, what: str) -> np.ndarray:
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise PredictError(
            f"{what}: not a camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0: {K.tolist()}"
        )
    return K


def default_intrinsics(height: int, width: int) -> np.ndarray:
    """KITTI's normalised intrinsics at (height, width), as the nets saw them on KITTI-like data."""
    from ..data import kitti_intrinsics

    return kitti_intrinsics(height, width)
