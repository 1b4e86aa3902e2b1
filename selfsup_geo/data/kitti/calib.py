"""KITTI calibration files: the ``key: values`` text format, raw-data rig calibration, odometry calib.txt.

Raw data (``DATE/calib_cam_to_cam.txt``, ``DATE/calib_velo_to_cam.txt``): a velodyne point X_v (x forward,
y left, z up) is in unrectified camera 0 at ``velo_to_cam X_v``, in rectified camera 0 at
``R_rect_00 velo_to_cam X_v``, and its pixel in rectified camera c is ``P_rect_0c R_rect_00 velo_to_cam X_v``
(divided by the third coordinate). ``P_rect_0c = K [I | t_c]``: camera c is rectified camera 0 moved by
``t_c = K^-1 P_rect_0c[:, 3]`` (cam 2 about 6 cm left of cam 0, cam 3 about 47 cm right); all rectified cameras
share K and orientation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import KittiFormatError, location

CAM_TO_CAM = "calib_cam_to_cam.txt"
VELO_TO_CAM = "calib_velo_to_cam.txt"
IMU_TO_VELO = "calib_imu_to_velo.txt"

CalibDict = dict[str, "np.ndarray | str"]


def read_calib_file(path: str | Path) -> CalibDict:
    """Read a KITTI ``key: values`` calibration file.

    Each non-blank line is split at its first colon. Values that are all numbers become float64 1-D arrays;
    anything else (``calib_time: 09-Jan-2012 13:57:47`` holds colons) stays text.

    Raises:
        KittiFormatError: missing or unreadable file, a line without a colon or key, a repeated key, or a file
            with no entries; the message names the file (and the line).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise KittiFormatError(f"{path}: calibration file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise KittiFormatError(f"{path}: cannot read calibration file ({err})") from None
    out: CalibDict = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        key, colon, value = line.partition(":")
        key = key.strip()
        if not colon or not key:
            raise KittiFormatError(
                f"{location(path, number)}: expected 'key: values', got {line.strip()[:80]!r}"
            )
        if key in out:
            raise KittiFormatError(f"{location(path, number)}: key {key!r} appears twice")
        out[key] = _parse_values(value)
    if not out:
        raise KittiFormatError(f"{path}: calibration file is empty, expected 'key: values' lines")
    return out


def _parse_values(value: str) -> np.ndarray | str:
    tokens = value.split()
    try:
        return np.array([float(t) for t in tokens], np.float64) if tokens else value.strip()
    except ValueError:
        return value.strip()


def calib_values(calib: CalibDict, key: str, count: int, path: str | Path) -> np.ndarray:
    """``calib[key]`` as ``count`` numbers; KittiFormatError naming file, key and the expected count otherwise."""
    if key not in calib:
        raise KittiFormatError(f"{path}: key {key!r} is missing, expected {count} values")
    value = calib[key]
    if isinstance(value, str):
        raise KittiFormatError(f"{path}: key {key!r} holds text {value[:60]!r}, expected {count} numbers")
    if value.shape != (count,):
        raise KittiFormatError(f"{path}: key {key!r} has {value.size} values, expected {count}")
    return value


def format_calib_line(key: str, values: np.ndarray | str, fmt: str = "%e") -> str:
    """One ``key: values`` line as KITTI writes it (``%e``, i.e. 7 significant digits, in the raw data)."""
    if isinstance(values, str):
        return f"{key}: {values}"
    return f"{key}: " + " ".join(fmt % v for v in np.asarray(values, np.float64).ravel())


def rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(4,4) ``[[R, t], [0, 1]]`` from (3,3) R and (3,) t."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def projection_offset(P: np.ndarray) -> np.ndarray:
    """t (3,) with ``P = K [I | t]``: the translation from rectified camera 0 into the camera of P."""
    return np.linalg.solve(P[:, :3], P[:, 3])


@dataclass(frozen=True)
class KittiCalibration:
    """The rig of one KITTI raw date (or one stereo 2015 image).

    P_rect: cam -> (3,4) rectified projection (from rectified camera 0 coordinates);
    R_rect_00: (3,3) rectifying rotation of camera 0; velo_to_cam: (4,4) velodyne -> unrectified camera 0;
    image_size: (H, W) of the rectified images (from S_rect_02); source: where it was read from.
    """

    P_rect: dict[int, np.ndarray]
    R_rect_00: np.ndarray
    velo_to_cam: np.ndarray
    image_size: tuple[int, int]
    source: str = ""

    def _P(self, cam: int) -> np.ndarray:
        if cam not in self.P_rect:
            raise KittiFormatError(
                f"{self.source}: no P_rect_0{cam} (cameras with a projection: {sorted(self.P_rect)})"
            )
        return self.P_rect[cam]

    def K(self, cam: int = 2) -> np.ndarray:
        """(3,3) intrinsics of rectified camera ``cam`` (the left 3x3 block of P_rect_0c)."""
        return self._P(cam)[:, :3].copy()

    @property
    def baseline(self) -> float:
        """Stereo baseline of cameras 2 and 3 in metres: (P_rect_02[0,3] - P_rect_03[0,3]) / P_rect_02[0,0]."""
        P2, P3 = self._P(2), self._P(3)
        return float((P2[0, 3] - P3[0, 3]) / P2[0, 0])

    def rect_to_cam(self, cam: int) -> np.ndarray:
        """(4,4) rectified camera 0 -> rectified camera ``cam``: a pure translation ``K^-1 P_rect_0c[:, 3]``."""
        return rigid(np.eye(3), projection_offset(self._P(cam)))

    def velo_to_rect(self) -> np.ndarray:
        """(4,4) velodyne -> rectified camera 0: R_rect_00 (as 4x4) . velo_to_cam."""
        return rigid(self.R_rect_00, np.zeros(3)) @ self.velo_to_cam

    def velo_to_rect_cam(self, cam: int = 2) -> np.ndarray:
        """(4,4) rigid velodyne -> rectified camera ``cam`` (so that ``K(cam)`` projects it)."""
        return self.rect_to_cam(cam) @ self.velo_to_rect()

    def velo_to_rect_image(self, cam: int = 2) -> np.ndarray:
        """(3,4) velodyne (homogeneous) -> pixels of camera ``cam``: P_rect_0c . R_rect_00 . velo_to_cam."""
        return self._P(cam) @ self.velo_to_rect()


def calibration_from_cam_to_cam(
    cam_calib: CalibDict, cam_path: str | Path, velo_to_cam: np.ndarray | None = None
) -> KittiCalibration:
    """KittiCalibration from a parsed calib_cam_to_cam file (raw date or stereo 2015 ``calib_cam_to_cam``).

    Needs R_rect_00 (9 values), P_rect_02 and P_rect_03 (12), S_rect_02 (2, as W H); P_rect_00/01 when present.
    ``velo_to_cam`` defaults to the identity (stereo 2015 ships no velodyne calibration with it).
    """
    P_rect = {2: calib_values(cam_calib, "P_rect_02", 12, cam_path).reshape(3, 4),
              3: calib_values(cam_calib, "P_rect_03", 12, cam_path).reshape(3, 4)}
    for cam in (0, 1):
        if f"P_rect_0{cam}" in cam_calib:
            P_rect[cam] = calib_values(cam_calib, f"P_rect_0{cam}", 12, cam_path).reshape(3, 4)
    R_rect = calib_values(cam_calib, "R_rect_00", 9, cam_path).reshape(3, 3)
    width, height = calib_values(cam_calib, "S_rect_02", 2, cam_path)
    if not (width > 0 and height > 0 and width == int(width) and height == int(height)):
        raise KittiFormatError(f"{cam_path}: S_rect_02 = {width} {height}, expected a positive integer W H")
    for cam, P in P_rect.items():
        if abs(np.linalg.det(P[:, :3])) < 1e-12:
            raise KittiFormatError(f"{cam_path}: P_rect_0{cam} has a singular left 3x3 block, expected K [I | t]")
    return KittiCalibration(
        P_rect=dict(sorted(P_rect.items())),
        R_rect_00=R_rect,
        velo_to_cam=np.eye(4) if velo_to_cam is None else velo_to_cam,
        image_size=(int(height), int(width)),
        source=str(cam_path),
    )


def load_raw_calibration(date_dir: str | Path) -> KittiCalibration:
    """The calibration of one KITTI raw date folder (``DATE/calib_cam_to_cam.txt`` and ``calib_velo_to_cam.txt``).

    Raises:
        KittiFormatError: a missing file, or a missing key naming file, key and the expected count
            (P_rect 12, R_rect 9, R 9, T 3, S_rect 2).
    """
    date_dir = Path(date_dir)
    if not date_dir.is_dir():
        raise KittiFormatError(f"{date_dir}: calibration folder not found (expected DATE/{CAM_TO_CAM} there)")
    cam_path, velo_path = date_dir / CAM_TO_CAM, date_dir / VELO_TO_CAM
    velo = read_calib_file(velo_path)
    R = calib_values(velo, "R", 9, velo_path).reshape(3, 3)
    T = calib_values(velo, "T", 3, velo_path)
    return calibration_from_cam_to_cam(read_calib_file(cam_path), cam_path, rigid(R, T))


def load_stereo2015_calibration(path: str | Path) -> KittiCalibration:
    """The calibration of one KITTI stereo 2015 image, ``training/calib_cam_to_cam/%06d.txt`` of
    data_scene_flow_calib (the raw ``calib_cam_to_cam`` format; no velodyne calibration: velo_to_cam = I)."""
    return calibration_from_cam_to_cam(read_calib_file(path), path)


@dataclass(frozen=True)
class OdometryCalibration:
    """``sequences/XX/calib.txt`` of KITTI odometry: P (cam 0..3 -> (3,4)) and Tr (4,4) velodyne -> camera 0.

    The odometry images are rectified; P_i maps rectified camera 0 coordinates to pixels of camera i, and the
    ground-truth poses are those of (rectified) camera 0.
    """

    P: dict[int, np.ndarray]
    Tr: np.ndarray
    source: str = ""

    def K(self, cam: int = 2) -> np.ndarray:
        """(3,3) intrinsics of camera ``cam``."""
        return self.P[cam][:, :3].copy()

    @property
    def baseline(self) -> float:
        """Baseline of cameras 2 and 3 (m): (P2[0,3] - P3[0,3]) / P2[0,0]."""
        return float((self.P[2][0, 3] - self.P[3][0, 3]) / self.P[2][0, 0])

    def cam0_to_cam(self, cam: int) -> np.ndarray:
        """(4,4) camera 0 -> camera ``cam`` (a translation, ``K^-1 P_i[:, 3]``)."""
        return rigid(np.eye(3), projection_offset(self.P[cam]))


def read_odometry_calib(path: str | Path) -> OdometryCalibration:
    """Read an odometry ``calib.txt``: P0..P3 and Tr with 12 values each (row-major 3x4).

    Raises:
        KittiFormatError: missing file or key, or a wrong number of values, naming the file, the line and key.
    """
    path = Path(path)
    calib = read_calib_file(path)
    lines = _key_lines(path)
    P = {}
    for cam in range(4):
        P[cam] = _values_at(calib, f"P{cam}", 12, path, lines).reshape(3, 4)
    Tr = np.vstack([_values_at(calib, "Tr", 12, path, lines).reshape(3, 4), [0.0, 0.0, 0.0, 1.0]])
    return OdometryCalibration(P, Tr, str(path))


def _key_lines(path: Path) -> dict[str, int]:
    lines = {}
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        lines.setdefault(line.partition(":")[0].strip(), number)
    return lines


def _values_at(calib: CalibDict, key: str, count: int, path: Path, lines: dict[str, int]) -> np.ndarray:
    return calib_values(calib, key, count, location(path, lines[key]) if key in lines else path)
