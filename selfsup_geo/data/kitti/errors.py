"""The one error type of the KITTI readers."""

from __future__ import annotations

from pathlib import Path


class KittiFormatError(ValueError):
    """A KITTI file is missing or malformed; the message names the path and what was expected."""


def location(path: str | Path, line: int | None = None) -> str:
    """``path`` or ``path:line`` (1-based), the prefix of every message."""
    return f"{path}" if line is None else f"{path}:{line}"
