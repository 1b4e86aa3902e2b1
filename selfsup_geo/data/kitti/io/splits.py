"""monodepth2 split files: one ``DATE/DRIVE FRAME [l|r]`` per line."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from ..errors import KittiFormatError, location

__all__ = ["SplitEntry", "read_split_file", "read_split_lines", "write_split_file"]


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
