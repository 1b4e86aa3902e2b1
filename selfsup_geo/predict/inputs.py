"""The frames to predict on: one image, a folder of images (sorted, not recursive) or a video, read with OpenCV."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .errors import PredictError

__all__ = ["IMAGE_EXTENSIONS", "VIDEO_EXTENSIONS", "Frame", "list_frames", "read_image"]

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")
VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")


@dataclass
class Frame:
    """One picture to predict on: ``rgb`` (H, W, 3) uint8, or None and ``error`` saying why it is skipped."""

    name: str
    source: str
    rgb: np.ndarray | None = None
    error: str | None = None


def read_image(path: Path) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB (grey and 16-bit images are converted, alpha is dropped)."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise PredictError(f"cannot read image {str(path)!r}: not an image OpenCV can decode, or corrupt")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _unique_names(paths: list[Path]) -> list[str]:
    stems = [p.stem for p in paths]
    return [p.stem if stems.count(p.stem) == 1 else p.name.replace(".", "_") for p in paths]


def list_frames(input_path: str | Path) -> tuple[int | None, Iterator[Frame]]:
    """The frames of an image, a folder of images (sorted, not recursive) or a video.

    Returns:
        (number of frames, or None when unknown; an iterator of :class:`Frame`). A folder's unreadable image
        comes as a Frame with ``error`` set, so it can be reported and skipped.
    """
    path = Path(str(input_path)).expanduser()
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)
        if not files:
            raise PredictError(
                f"input folder {str(path)!r} has no images (looked for "
                f"{', '.join('*' + e for e in IMAGE_EXTENSIONS)})"
            )
        return len(files), _folder_frames(files)
    if not path.exists():
        raise PredictError(
            f"input {str(path)!r}: no such file or folder; expected an image, a folder of images or a video"
        )
    if path.suffix.lower() in VIDEO_EXTENSIONS:
        return _video_frames(path)
    if path.suffix.lower() in IMAGE_EXTENSIONS:
        return 1, iter([Frame(path.stem, str(path), read_image(path))])
    raise PredictError(
        f"input {str(path)!r}: unknown file type {path.suffix!r}; expected an image "
        f"({', '.join(IMAGE_EXTENSIONS)}) or a video ({', '.join(VIDEO_EXTENSIONS)})"
    )


def _folder_frames(files: list[Path]) -> Iterator[Frame]:
    for name, file in zip(_unique_names(files), files):
        try:
            yield Frame(name, str(file), read_image(file))
        except PredictError as err:
            yield Frame(name, str(file), error=str(err))


def _video_frames(path: Path) -> tuple[int | None, Iterator[Frame]]:
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise PredictError(f"cannot open video {str(path)!r}: not a video OpenCV can decode, or corrupt")
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))

    def frames() -> Iterator[Frame]:
        index = 0
        try:
            while True:
                ok, bgr = capture.read()
                if not ok:
                    break
                yield Frame(f"{index:06d}", f"{path}#{index}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
                index += 1
        finally:
            capture.release()
        if index == 0:
            raise PredictError(f"video {str(path)!r} has no frames that OpenCV can decode")

    return (count if count > 0 else None), frames()
