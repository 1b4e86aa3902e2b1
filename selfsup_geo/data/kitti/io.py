"""KITTI file readers and path layouts: images, velodyne scans, disparity PNGs, split files, odometry poses.

Every malformed or missing file raises ``KittiFormatError`` naming the path (and line) and what was expected.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from .errors import KittiFormatError, location

_PNG_END = b"IEND\xaeB`\x82"  # the IEND chunk (type + CRC) that closes every complete PNG
_JPEG_END = b"\xff\xd9"


# ---- images ----------------------------------------------------------------------------------------------


def _read_bytes(path: Path, what: str) -> bytes:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise KittiFormatError(f"{path}: {what} not found") from None
    except OSError as err:
        raise KittiFormatError(f"{path}: cannot read {what} ({err})") from None
    if not data:
        raise KittiFormatError(f"{path}: {what} is empty (0 bytes)")
    return data


def _check_complete(path: Path, data: bytes, what: str) -> None:
    """Truncated PNG / JPEG files decode to partly grey images without an error in OpenCV; refuse them."""
    if data.startswith(b"\x89PNG") and not data.rstrip(b"\0").endswith(_PNG_END):
        raise KittiFormatError(f"{path}: {what} is truncated (the PNG has no IEND chunk at its end)")
    if data.startswith(b"\xff\xd8") and not data.rstrip(b"\0").endswith(_JPEG_END):
        raise KittiFormatError(f"{path}: {what} is truncated (the JPEG has no end-of-image marker)")


def resize_image(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H, W, C) image resized to the network's ``size`` = (h, w): cv2 INTER_AREA when shrinking (no aliasing),
    INTER_LINEAR otherwise; returned as is when it already has that size. Training (KittiRawDataset) and
    evaluation inputs are both resized by this, so that they look alike."""
    h, w = size
    if image.shape[:2] == (h, w):
        return image
    shrink = h <= image.shape[0] and w <= image.shape[1]
    return cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def read_image(path: str | Path) -> np.ndarray:
    """An image as (H, W, 3) float32 RGB in [0, 1] (grey images are repeated over the three channels).

    Raises:
        KittiFormatError: missing, empty, truncated or undecodable file, naming the path.
    """
    path = Path(path)
    data = _read_bytes(path, "image")
    _check_complete(path, data, "image")
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise KittiFormatError(f"{path}: not a readable image (OpenCV cannot decode it; expected PNG or JPEG)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).astype(np.float32) / np.float32(255.0)


def image_size(path: str | Path) -> tuple[int, int]:
    """(H, W) of an image file (decodes it; KITTI images are small enough)."""
    return read_image(path).shape[:2]


def read_disparity_png(path: str | Path) -> np.ndarray:
    """A KITTI disparity map: (H, W) float32 disparity = uint16 value / 256, 0 = invalid.

    Raises:
        KittiFormatError: missing/unreadable file, or a PNG that is not 16-bit single-channel.
    """
    path = Path(path)
    data = _read_bytes(path, "disparity PNG")
    _check_complete(path, data, "disparity PNG")
    raw = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise KittiFormatError(f"{path}: not a readable PNG (expected a 16-bit KITTI disparity PNG)")
    if raw.dtype != np.uint16:
        bits = {np.dtype(np.uint8): "8-bit"}.get(raw.dtype, str(raw.dtype))
        raise KittiFormatError(f"{path} is {bits}, expected a 16-bit PNG (KITTI disparity = uint16/256)")
    if raw.ndim != 2:
        raise KittiFormatError(
            f"{path} has {raw.shape[2]} channels, expected a single-channel 16-bit PNG (KITTI disparity)"
        )
    return raw.astype(np.float32) / np.float32(256.0)


def write_disparity_png(path: str | Path, disparity: np.ndarray) -> None:
    """Write (H, W) disparity (0 = invalid) as KITTI does: uint16 round(d * 256), d clipped to [0, 255.99]."""
    d = np.clip(np.nan_to_num(np.asarray(disparity, np.float64)), 0.0, 65535.0 / 256.0)
    _imwrite(Path(path), np.round(d * 256.0).astype(np.uint16))


def write_image(path: str | Path, rgb: np.ndarray) -> None:
    """Write (H, W, 3) RGB in [0, 1] as an 8-bit image (PNG or JPEG by the suffix)."""
    bgr = cv2.cvtColor(np.clip(np.round(np.asarray(rgb) * 255.0), 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR)
    _imwrite(Path(path), bgr)


def _imwrite(path: Path, array: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), array):
        raise OSError(f"{path}: OpenCV could not write the image")


# ---- raw data layout -------------------------------------------------------------------------------------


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


# ---- split files -----------------------------------------------------------------------------------------


class SplitEntry(NamedTuple):
    """One line of a monodepth2 split file: ``2011_09_26/2011_09_26_drive_0002_sync 0000000069 l``."""

    folder: str
    frame: int
    side: str  # "l" (image_02 is the reference) or "r" (image_03)

    @property
    def date(self) -> str:
        """The date folder (holding the calibration): the first component of ``folder``."""
        return Path(self.folder).parts[0]

    @property
    def cam(self) -> int:
        """KITTI camera of the reference image: 2 for 'l', 3 for 'r'."""
        return 2 if self.side == "l" else 3


def read_split_lines(path: str | Path) -> list[tuple[int, SplitEntry]]:
    """(line number, entry) for every non-blank line of a split file; see :func:`read_split_file`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise KittiFormatError(f"{path}: split file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise KittiFormatError(f"{path}: cannot read split file ({err})") from None
    out = []
    for number, line in enumerate(text.splitlines(), start=1):
        if line.strip():
            out.append((number, _parse_split_line(line, path, number)))
    if not out:
        raise KittiFormatError(f"{path}: split file is empty, expected lines 'DATE/DRIVE FRAME [l|r]'")
    return out


def _parse_split_line(line: str, path: Path, number: int) -> SplitEntry:
    tokens = line.split()
    expected = "expected 'DATE/DATE_drive_NNNN_sync FRAME [l|r]' (e.g. '2011_09_26/2011_09_26_drive_0002_sync 69 l')"
    if len(tokens) not in (2, 3):
        raise KittiFormatError(f"{location(path, number)}: bad split line {line.strip()!r}, {expected}")
    side = tokens[2] if len(tokens) == 3 else "l"
    if side not in ("l", "r") or not tokens[1].isdigit():
        raise KittiFormatError(f"{location(path, number)}: bad split line {line.strip()!r}, {expected}")
    return SplitEntry(tokens[0], int(tokens[1]), side)


def read_split_file(path: str | Path) -> list[SplitEntry]:
    """Read a monodepth2 split file: one ``folder frame side`` per line (side 'l' or 'r', 'l' when absent).

    Raises:
        KittiFormatError: missing or empty file, or a bad line (naming the file, line number and the line).
    """
    return [entry for _, entry in read_split_lines(path)]


def write_split_file(path: str | Path, entries: list[SplitEntry]) -> None:
    """Write entries in monodepth2's format (frame zero-padded to 10 digits)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{e.folder} {e.frame:010d} {e.side}\n" for e in entries), encoding="utf-8")


# ---- KITTI stereo 2015 -----------------------------------------------------------------------------------


class Stereo2015Paths(NamedTuple):
    """Files of one KITTI stereo 2015 training image (``index`` 0..199), frame 10 of its pair."""

    image_2: Path
    image_3: Path
    disp_noc_0: Path
    calib: Path


def stereo2015_paths(root: str | Path, index: int) -> Stereo2015Paths:
    """``root/training/image_2|image_3/%06d_10.png``, ``disp_noc_0/%06d_10.png`` and the calibration of
    data_scene_flow_calib, ``training/calib_cam_to_cam/%06d.txt`` (it has P_rect_02/03)."""
    training = Path(root) / "training"
    name = f"{int(index):06d}"
    return Stereo2015Paths(
        training / "image_2" / f"{name}_10.png",
        training / "image_3" / f"{name}_10.png",
        training / "disp_noc_0" / f"{name}_10.png",
        training / "calib_cam_to_cam" / f"{name}.txt",
    )


def read_train_mapping(path: str | Path) -> list[tuple[str, str, int] | None]:
    """``devkit/mapping/train_mapping.txt``: per stereo 2015 training image, its raw (date, drive, frame), or
    None for an empty line (an image not taken from the raw recordings).

    Raises:
        KittiFormatError: missing file, or a line that is neither empty nor ``DATE DRIVE FRAME``.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise KittiFormatError(f"{path}: train mapping not found (devkit/mapping/train_mapping.txt)") from None
    out: list[tuple[str, str, int] | None] = []
    for number, line in enumerate(lines, start=1):
        tokens = line.split()
        if not tokens:
            out.append(None)
        elif len(tokens) == 3 and tokens[2].isdigit():
            out.append((tokens[0], tokens[1], int(tokens[2])))
        else:
            raise KittiFormatError(
                f"{location(path, number)}: bad mapping line {line.strip()!r}, expected 'DATE DRIVE FRAME' "
                "(e.g. '2011_09_26 2011_09_26_drive_0009_sync 0000000384') or an empty line"
            )
    if not out:
        raise KittiFormatError(f"{path}: train mapping is empty, expected one line per training image")
    return out


# ---- KITTI odometry --------------------------------------------------------------------------------------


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
