"""The surface-normal protocol of the paper's Table II (KITTI stereo 2015, after Yang et al.).

For each of the 200 KITTI stereo 2015 training images that train_mapping.txt does NOT map to a frame of the
Eigen training split (the paper keeps 108, drops 92):

    depth      = fx * baseline / disparity         (disp_noc_0 PNG: uint16 / 256, 0 = no LiDAR)
    dense      = fill_depth_colorization(left image, depth)          (NYU toolbox inpainting)
    GT normals = normals_from_depth(dense, K at full size)           (mean cross product, facing the camera)
    scored     = (disparity > 0) & Garg crop                         (only where LiDAR measured depth)

fx, baseline and K come from the image's ``calib_cam_to_cam/%06d.txt`` (P_rect_02, P_rect_03) when present, else
KITTI's 721.5377 px, 0.54 m and the 2011_09_26 principal point (reported per run). Two predictions are scored:
NormalNet's normals resized to the GT size (bilinear, renormalised) and normals computed from the predicted
depth (resized to GT size on inverse depth, then ``normals_from_depth`` with the full-size K).

Averaging: the angular errors of all scored pixels of all images are pooled, then mean, median and the
fractions under 11.25, 22.5 and 30 degrees taken, as the NYU normal benchmarks (Eigen & Fergus, Fouhey et al.)
that Yang et al. and the paper follow do; the paper's text does not say otherwise. ``average="images"``
averages per-image metrics instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..geometry import normals_from_depth
from .depth_protocol import crop_mask, resize_depth
from .inpaint import fill_depth_colorization
from .metrics import NORMAL_METRICS, compute_normal_metrics

__all__ = ["DEFAULT_BASELINE", "DEFAULT_FX", "NormalEvaluator", "StereoCalibration", "disparity_to_depth",
           "normal_ground_truth", "normals_from_depth_prediction", "resize_normals", "select_normal_eval_images",
           "stereo2015_calibration"]

DEFAULT_FX = 721.5377  # px, P_rect_02[0, 0] of 2011_09_26 (most stereo 2015 images)
DEFAULT_BASELINE = 0.54  # m
_DEFAULT_PRINCIPAL_POINT = (609.5593, 172.854)  # 2011_09_26 P_rect_02, for 375x1242 images


@dataclass(frozen=True)
class StereoCalibration:
    """fx (px), baseline (m) and the full-size K (3,3) of one stereo 2015 image; ``source`` says where from."""

    fx: float
    baseline: float
    K: np.ndarray
    source: str


def stereo2015_calibration(calib_path: str | Path | None, image_hw: tuple[int, int]) -> StereoCalibration:
    """Calibration of a stereo 2015 image from its calib_cam_to_cam file, or KITTI's defaults if it is absent.

    Defaults: fx = fy = 721.5377, baseline 0.54 m, principal point (609.5593, 172.854) scaled to the image size
    (exact for 375x1242; other sizes come from other dates, whose real calibration should then be supplied).
    """
    if calib_path is not None and Path(calib_path).is_file():
        from ..data.kitti import read_calib_file
        from ..data.kitti.calib import calib_values

        calib = read_calib_file(calib_path)
        P2 = calib_values(calib, "P_rect_02", 12, calib_path).reshape(3, 4)
        P3 = calib_values(calib, "P_rect_03", 12, calib_path).reshape(3, 4)
        fx = float(P2[0, 0])
        baseline = float((P2[0, 3] - P3[0, 3]) / fx)
        return StereoCalibration(fx, baseline, P2[:, :3].copy(), f"{calib_path}")
    H, W = image_hw
    cx, cy = _DEFAULT_PRINCIPAL_POINT[0] * W / 1242, _DEFAULT_PRINCIPAL_POINT[1] * H / 375
    K = np.array([[DEFAULT_FX, 0.0, cx], [0.0, DEFAULT_FX, cy], [0.0, 0.0, 1.0]])
    return StereoCalibration(DEFAULT_FX, DEFAULT_BASELINE, K, "default")


def select_normal_eval_images(mapping: Sequence[tuple[str, str, int] | None], train_entries: Sequence,
                              match: str = "frame") -> tuple[list[int], list[int]]:
    """Split the stereo 2015 images into (kept, dropped) indices by the Eigen training split.

    Args:
        mapping: train_mapping.txt as read by ``read_train_mapping``: (date, drive, frame) or None per image.
        train_entries: the training split's entries (``SplitEntry``: folder "date/drive", frame).
        match: ``"frame"`` drops an image whose raw (drive, frame) is a training frame; ``"drive"`` drops every
            image from a drive that has any training frame (stricter: neighbouring frames look alike).
    """
    if match not in ("frame", "drive"):
        raise ValueError(f"match must be 'frame' or 'drive', got {match!r}")
    frames = {(Path(e.folder).name, int(e.frame)) for e in train_entries}
    drives = {d for d, _ in frames}
    kept, dropped = [], []
    for index, entry in enumerate(mapping):
        if entry is None:
            kept.append(index)
            continue
        _, drive, frame = entry
        hit = (drive, int(frame)) in frames if match == "frame" else drive in drives
        (dropped if hit else kept).append(index)
    return kept, dropped


def disparity_to_depth(disparity: np.ndarray, fx: float, baseline: float) -> np.ndarray:
    """depth = fx * baseline / disparity where disparity > 0, else 0 (no measurement). (H, W) float64."""
    disparity = np.asarray(disparity, np.float64)
    depth = np.zeros_like(disparity)
    valid = disparity > 0
    depth[valid] = fx * baseline / disparity[valid]
    return depth


def normal_ground_truth(rgb: np.ndarray, disparity: np.ndarray, calib: StereoCalibration, crop: str | None = "garg",
                        inpaint_solver: str = "mixed_precision") -> tuple[np.ndarray, np.ndarray]:
    """GT normals of one stereo 2015 image and the pixels to score.

    Args:
        rgb: (H, W, 3) left image in [0, 1]; disparity: (H, W), 0 = invalid.

    Returns:
        normals (3, H, W) float32 (unit, camera frame, facing the camera) and mask (H, W) bool.
    """
    depth = disparity_to_depth(disparity, calib.fx, calib.baseline)
    if not (depth > 0).any():
        raise ValueError("normal ground truth: the disparity map has no valid pixel")
    dense = fill_depth_colorization(rgb, depth, solver=inpaint_solver)
    # x lies between the smallest and largest known depth (discrete maximum principle: an M-matrix with
    # non-negative row sums); the floor only guards rounding before normals_from_depth.
    dense = np.maximum(dense, 1e-3)
    K = torch.as_tensor(calib.K, dtype=torch.float64)[None]
    normals = normals_from_depth(torch.from_numpy(dense)[None, None], K)[0].float().numpy()
    mask = (depth > 0) & crop_mask(crop, *depth.shape)
    return normals, mask


def resize_normals(normals, size: tuple[int, int]) -> torch.Tensor:
    """(3, h, w) unit normals -> (3, H, W): bilinear (half-pixel centres), then renormalised to unit length."""
    n = torch.as_tensor(normals).float()
    if n.dim() != 3 or n.shape[0] != 3:
        raise ValueError(f"normals must be (3, h, w), got shape {tuple(n.shape)}")
    if tuple(n.shape[1:]) != tuple(size):
        n = F.interpolate(n[None], size=tuple(size), mode="bilinear", align_corners=False)[0]
    return F.normalize(n, dim=0, eps=1e-8)


def normals_from_depth_prediction(depth, K_full: np.ndarray, size: tuple[int, int]) -> torch.Tensor:
    """Normals (3, H, W) of a predicted (h, w) depth map resized to ``size`` (on inverse depth), with the K of
    that size (the full-resolution camera)."""
    dense = torch.from_numpy(resize_depth(depth, size))[None, None]
    K = torch.as_tensor(K_full, dtype=torch.float64)[None]
    return normals_from_depth(dense, K)[0].float()


@dataclass
class NormalEvaluator:
    """Accumulates angular errors per prediction source (e.g. "normalnet", "from_depth") image by image.

    ``average="pixels"`` pools the scored pixels of all images (default, see the module doc); ``"images"``
    averages each image's metrics.
    """

    average: str = "pixels"
    gt: dict[str, list[torch.Tensor]] = field(default_factory=dict)
    pred: dict[str, list[torch.Tensor]] = field(default_factory=dict)
    per_image: dict[str, list[dict[str, float]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.average not in ("pixels", "images"):
            raise ValueError(f"average must be 'pixels' or 'images', got {self.average!r}")

    def add(self, source: str, gt, pred, mask) -> dict[str, float]:
        """Score one image of one source. gt, pred: (3, H, W) unit normals; mask: (H, W) bool."""
        gt, pred = torch.as_tensor(gt).float(), torch.as_tensor(pred).float()
        mask = torch.as_tensor(np.asarray(mask) if not torch.is_tensor(mask) else mask).bool()
        if gt.shape != pred.shape or gt.dim() != 3 or gt.shape[0] != 3 or tuple(mask.shape) != tuple(gt.shape[1:]):
            raise ValueError(f"{source}: normals must be (3, H, W) alike and the mask (H, W); got gt "
                             f"{tuple(gt.shape)}, pred {tuple(pred.shape)}, mask {tuple(mask.shape)}")
        self.gt.setdefault(source, []).append(gt[:, mask].cpu())
        self.pred.setdefault(source, []).append(pred[:, mask].cpu())
        metrics = compute_normal_metrics(gt, pred, mask)
        self.per_image.setdefault(source, []).append(metrics)
        return metrics

    def result(self) -> dict[str, dict[str, float]]:
        """{source: {mean, median, a11, a22, a30, n_images, n_pixels}}."""
        out = {}
        for source in self.gt:
            gt, pred = torch.cat(self.gt[source], 1), torch.cat(self.pred[source], 1)
            if self.average == "pixels":
                metrics = compute_normal_metrics(gt[:, :, None], pred[:, :, None])  # (3, N, 1): all pixels
            else:
                scored = [m for m in self.per_image[source] if np.isfinite(m["mean"])]
                metrics = {k: float(np.mean([m[k] for m in scored])) if scored else float("nan")
                           for k in NORMAL_METRICS}
            out[source] = {**metrics, "n_images": len(self.per_image[source]), "n_pixels": int(gt.shape[1])}
        return out
