"""Pictures and point clouds of predictions: colour maps, normal maps, titled grids, colour bars, PLY files.

Everything here works on NumPy arrays and returns RGB ``uint8`` images (H, W, 3); :func:`save_png` writes them
(cv2 wants BGR, so it converts). Conventions:

- Depth is coloured by *inverse* depth, linearly between ``1/max_depth`` and ``1/min_depth``: near is bright,
  far is dark, and the resolution goes where depth is small, as in disparity maps (perceptual maps: magma,
  inferno, turbo, viridis, plasma from OpenCV).
- Normals (unit, camera frame x right, y down, z forward, facing the camera) map to RGB as an OpenGL normal
  map seen from the camera: ``R = (1 + n_x) / 2``, ``G = (1 - n_y) / 2``, ``B = (1 - n_z) / 2`` (x right =
  red, up = green, towards the viewer = blue). A wall facing the camera (0, 0, -1) is lavender
  (128, 128, 255), the road (0, -1, 0) light green (128, 255, 128), a wall on the left facing right (1, 0, 0)
  pink (255, 128, 128).
  Invalid normals (norm < 0.5, e.g. the zeros of sky in ground truth) are black.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "COLORMAPS",
    "TITLE_HEIGHT",
    "add_depth_colorbar",
    "colorize",
    "colorize_depth",
    "depth_display_range",
    "image_to_uint8",
    "normals_to_rgb",
    "save_png",
    "titled_grid",
    "write_ply",
]

COLORMAPS = {
    "magma": cv2.COLORMAP_MAGMA,
    "inferno": cv2.COLORMAP_INFERNO,
    "turbo": cv2.COLORMAP_TURBO,
    "viridis": cv2.COLORMAP_VIRIDIS,
    "plasma": cv2.COLORMAP_PLASMA,
}
TITLE_HEIGHT = 18  # pixels of the title band above each grid column
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _colormap(name: str) -> int:
    if name not in COLORMAPS:
        raise ValueError(f"unknown colour map {name!r}; choose one of: {', '.join(COLORMAPS)}")
    return COLORMAPS[name]


def colorize(values: np.ndarray, vmin: float, vmax: float, cmap: str = "magma") -> np.ndarray:
    """Map (H, W) values linearly from [vmin, vmax] (clipped) to colours; non-finite values are black.

    Returns:
        (H, W, 3) uint8 RGB.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"colorize expects an (H, W) array, got shape {values.shape}")
    finite = np.isfinite(values)
    span = vmax - vmin if vmax > vmin else 1.0
    t = np.clip((np.where(finite, values, vmin) - vmin) / span, 0.0, 1.0)
    bgr = cv2.applyColorMap(np.round(t * 255).astype(np.uint8), _colormap(cmap))
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    rgb[~finite] = 0
    return rgb


def depth_display_range(
    depth: np.ndarray, percentiles: tuple[float, float] = (2.0, 98.0)
) -> tuple[float, float]:
    """A robust (min_depth, max_depth) for display: percentiles of the finite positive depths."""
    valid = depth[np.isfinite(depth) & (depth > 0)]
    if valid.size == 0:
        return 1.0, 2.0
    lo, hi = (float(x) for x in np.percentile(valid, percentiles))
    return lo, max(hi, lo * 1.01)


def colorize_depth(
    depth: np.ndarray, min_depth: float | None = None, max_depth: float | None = None, cmap: str = "magma"
) -> tuple[np.ndarray, tuple[float, float]]:
    """Colour a (H, W) depth map by inverse depth (near bright); depth <= 0 (unknown) is black.

    Args:
        min_depth, max_depth: display range in metres; None takes :func:`depth_display_range` of this map.

    Returns:
        (H, W, 3) uint8 RGB, and the (min_depth, max_depth) used.
    """
    depth = np.asarray(depth, dtype=np.float64)
    auto_lo, auto_hi = depth_display_range(depth) if min_depth is None or max_depth is None else (None, None)
    lo = float(min_depth if min_depth is not None else auto_lo)
    hi = float(max_depth if max_depth is not None else auto_hi)
    if not 0 < lo < hi:
        raise ValueError(f"depth display range needs 0 < min_depth < max_depth, got {lo} and {hi}")
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(depth > 0, 1.0 / depth, np.nan)
    return colorize(inv, 1.0 / hi, 1.0 / lo, cmap), (lo, hi)


def add_depth_colorbar(
    rgb: np.ndarray, min_depth: float, max_depth: float, cmap: str = "magma", ticks: int = 5
) -> np.ndarray:
    """Append a vertical colour bar, labelled in metres, to the right of a :func:`colorize_depth` picture.

    Top is ``min_depth`` (bright), bottom ``max_depth``; the labels sit at equal steps of inverse depth, where
    the colours change evenly.
    """
    H = rgb.shape[0]
    inv_top, inv_bottom = 1.0 / min_depth, 1.0 / max_depth
    column = np.linspace(inv_top, inv_bottom, H)[:, None]
    bar = colorize(np.repeat(column, 12, axis=1), inv_bottom, inv_top, cmap)
    scale = float(np.clip(H / 400.0, 0.3, 0.6))
    labels = [f"{1.0 / (inv_top + (inv_bottom - inv_top) * f):.1f} m" for f in np.linspace(0.0, 1.0, ticks)]
    label_w = max(cv2.getTextSize(s, _FONT, scale, 1)[0][0] for s in labels) + 8
    panel = np.full((H, 4 + bar.shape[1] + label_w, 3), 255, np.uint8)
    panel[:, 4 : 4 + bar.shape[1]] = bar
    text_h = cv2.getTextSize("0", _FONT, scale, 1)[0][1]
    for f, label in zip(np.linspace(0.0, 1.0, ticks), labels):
        y = round(f * (H - 1))
        y_text = int(np.clip(y + text_h // 2, text_h + 1, H - 2))
        cv2.putText(panel, label, (4 + bar.shape[1] + 4, y_text), _FONT, scale, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([rgb, panel], axis=1)


def normals_to_rgb(normals: np.ndarray) -> np.ndarray:
    """Colour a (3, H, W) normal map (see the module docstring for the mapping).

    Returns:
        (H, W, 3) uint8 RGB.
    """
    normals = np.asarray(normals, dtype=np.float64)
    if normals.ndim != 3 or normals.shape[0] != 3:
        raise ValueError(f"normals_to_rgb expects a (3, H, W) array, got shape {normals.shape}")
    x, y, z = normals
    rgb = np.stack([(1.0 + x) / 2.0, (1.0 - y) / 2.0, (1.0 - z) / 2.0], axis=-1)
    out = np.round(np.clip(rgb, 0.0, 1.0) * 255).astype(np.uint8)
    out[np.linalg.norm(normals, axis=0) < 0.5] = 0
    return out


def image_to_uint8(image: np.ndarray) -> np.ndarray:
    """A (3, H, W) float image in [0, 1] as (H, W, 3) uint8 (rounded, clipped)."""
    image = np.asarray(image, dtype=np.float64)
    if image.ndim != 3 or image.shape[0] != 3:
        raise ValueError(f"image_to_uint8 expects a (3, H, W) array, got shape {image.shape}")
    return np.round(np.clip(image.transpose(1, 2, 0), 0.0, 1.0) * 255).astype(np.uint8)


def titled_grid(
    rows: Sequence[Sequence[np.ndarray]],
    titles: Sequence[str],
    columns: int | None = None,
    title_height: int = TITLE_HEIGHT,
) -> np.ndarray:
    """Tile equally sized (H, W, 3) uint8 pictures, each under its title, one block of lines per input row.

    Args:
        rows: R rows (e.g. one per image) of P tiles each.
        titles: P titles, one per tile of a row.
        columns: tiles per line; a row of P tiles wraps onto ceil(P / columns) lines (None: P, no wrapping).
            Cells left over on a row's last line are white.

    Returns:
        (R * L * (title_height + H), C * W, 3) uint8 with L = ceil(P / C) lines per row and C = columns.
        Tile p of row r sits on line ``r * L + p // C`` (each line is a title band, then the tiles) in
        column ``p % C``.
    """
    if not rows or any(len(r) != len(titles) for r in rows):
        raise ValueError(
            f"titled_grid needs rows of {len(titles)} tiles (one per title), "
            f"got rows of {[len(r) for r in rows]}"
        )
    H, W = rows[0][0].shape[:2]
    for r, row in enumerate(rows):
        for p, tile in enumerate(row):
            if tile.shape != (H, W, 3) or tile.dtype != np.uint8:
                raise ValueError(
                    f"tile ({r}, {p}) '{titles[p]}' is {tile.shape} {tile.dtype}, "
                    f"expected ({H}, {W}, 3) uint8 like the first"
                )
    P = len(titles)
    C = P if columns is None else int(columns)
    if C < 1:
        raise ValueError(f"columns must be a positive integer or None, got {columns!r}")
    C = min(C, P)
    L = -(-P // C)
    line_h = title_height + H
    grid = np.full((len(rows) * L * line_h, C * W, 3), 255, np.uint8)
    for r, row in enumerate(rows):
        for p, (tile, title) in enumerate(zip(row, titles)):
            top, left = (r * L + p // C) * line_h, (p % C) * W
            scale = 0.4
            width = cv2.getTextSize(title, _FONT, scale, 1)[0][0]
            if width > W - 4:
                scale *= (W - 4) / width
            origin = (left + 2, top + title_height - 5)
            cv2.putText(grid, title, origin, _FONT, scale, (0, 0, 0), 1, cv2.LINE_AA)
            grid[top + title_height : top + line_h, left : left + W] = tile
    return grid


def save_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 RGB picture as PNG (folders created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {str(path)!r}")
    return path


def write_ply(path: str | Path, points: np.ndarray, colors: np.ndarray, binary: bool = True) -> Path:
    """Write a coloured point cloud as PLY (x, y, z float32; red, green, blue uint8).

    Args:
        points: (N, 3) coordinates (camera frame, metres).
        colors: (N, 3) uint8 RGB.
        binary: binary little-endian (compact, fast) or ASCII (readable).
    """
    points = np.asarray(points, dtype=np.float32)
    colors = np.asarray(colors, dtype=np.uint8)
    if points.ndim != 2 or points.shape[1] != 3 or colors.shape != points.shape:
        raise ValueError(
            f"write_ply needs points (N, 3) and colors (N, 3), got {points.shape} and {colors.shape}"
        )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = "binary_little_endian" if binary else "ascii"
    header = (
        f"ply\nformat {fmt} 1.0\nelement vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        if binary:
            vertex = np.dtype([("xyz", "<f4", 3), ("rgb", "u1", 3)])
            records = np.empty(len(points), vertex)
            records["xyz"], records["rgb"] = points, colors
            f.write(records.tobytes())
        else:
            lines = (
                f"{x:.6g} {y:.6g} {z:.6g} {r} {g} {b}\n"
                for (x, y, z), (r, g, b) in zip(points.tolist(), colors.tolist())
            )
            f.write("".join(lines).encode("ascii"))
    return path
