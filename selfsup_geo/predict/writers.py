"""One frame's output files: depth and normals as ``.npy``, coloured ``.png`` pictures, the ``.ply`` point cloud;
and its entry of predictions.json."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import DictConfig, ListConfig

from ..visualize import add_depth_colorbar, colorize_depth, normals_to_rgb, save_png, write_ply
from .errors import PredictError
from .inputs import Frame
from .pointcloud import point_cloud
from .predictor import Prediction

__all__ = ["depth_display_range", "save_frame"]


def depth_display_range(cfg: DictConfig) -> list:
    """``depth_range`` of the config as [min, max] metres, or [None, None] for each frame's own range."""
    value = cfg.get("depth_range")
    if value is None:
        return [None, None]
    value = list(value) if isinstance(value, (list, tuple, ListConfig)) else [value]
    if len(value) != 2 or not all(isinstance(v, (int, float)) for v in value) or not 0 < value[0] < value[1]:
        raise PredictError(
            f"depth_range={value!r}: expected [min_depth, max_depth] in metres, 0 < min < max, "
            "or null for each frame's own range"
        )
    return [float(v) for v in value]


def save_frame(out_dir: Path, frame: Frame, pred: Prediction, K: np.ndarray, cfg: DictConfig) -> dict:
    """Write one frame's outputs; returns its entry of predictions.json."""
    save = cfg.save
    depth_range = depth_display_range(cfg)
    files = []
    if save.npy:
        np.save(out_dir / f"{frame.name}_depth.npy", pred.depth.astype(np.float32))
        files.append(f"{frame.name}_depth.npy")
        if pred.normals is not None:
            np.save(out_dir / f"{frame.name}_normals.npy", pred.normals.transpose(1, 2, 0).astype(np.float32))
            files.append(f"{frame.name}_normals.npy")
    colored, (lo, hi) = colorize_depth(pred.depth, *depth_range, cmap=cfg.colormap)
    if save.depth_png:
        save_png(out_dir / f"{frame.name}_depth.png", add_depth_colorbar(colored, lo, hi, cfg.colormap))
        files.append(f"{frame.name}_depth.png")
    if save.normals_png and pred.normals is not None:
        save_png(out_dir / f"{frame.name}_normals.png", normals_to_rgb(pred.normals))
        files.append(f"{frame.name}_normals.png")
    if save.ply:
        points, colors = point_cloud(pred.depth, K, frame.rgb, cfg.ply.max_depth, int(cfg.ply.stride))
        write_ply(out_dir / f"{frame.name}.ply", points, colors, binary=bool(cfg.ply.binary))
        files.append(f"{frame.name}.ply")
    return {
        "name": frame.name,
        "source": frame.source,
        "size": list(pred.depth.shape),
        "K": K.tolist(),
        "depth_display_range_m": [lo, hi],
        "files": files,
    }
