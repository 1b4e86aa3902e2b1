"""KITTI stereo 2015: the files of a training image, and the devkit's mapping to the raw recordings."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from ..errors import KittiFormatError, location

__all__ = ["Stereo2015Paths", "read_train_mapping", "stereo2015_paths"]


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
