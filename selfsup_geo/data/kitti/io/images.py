"""KITTI images and disparity PNGs: reading (refusing empty, truncated and undecodable files), writing, and the
one resize rule of training and evaluation inputs."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import KittiFormatError

__all__ = ["image_size", "read_disparity_png", "read_image", "resize_image", "write_disparity_png", "write_image"]

_PNG_END = b"IEND\xaeB`\x82"  # the IEND chunk (type + CRC) that closes every complete PNG
_JPEG_END = b"\xff\xd9"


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
