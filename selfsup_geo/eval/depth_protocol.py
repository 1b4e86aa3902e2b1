"""The Eigen depth protocol of the paper's Table I (Garg et al. / Godard et al., KITTI Eigen test split).

For every test image, with its ground truth at full resolution (velodyne forward distance, 0 = no point):

    1. resize the prediction to the ground truth's size: bilinearly on INVERSE depth (see below);
    2. valid = (min_depth < gt < max_depth) & crop          (crop: Garg's by default, Eigen's, or none);
    3. optionally (median_scaling) pred *= median(gt[valid]) / median(pred[valid])  (per image);
    4. pred = clip(pred, min_depth, max_depth);
    5. abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3 over the valid pixels of that image;
then average each metric over the images. The paper reports metric depth (stereo training fixes the scale), so
median scaling is off by default; the scaling ratios (their median, and their std relative to the median as
monodepth2 prints it) are reported when it is on, and show how far from metric a model is.

Why inverse depth for the resize: DepthNet predicts inverse depth and depth = 1 / (inv + 1e-4) is affine in
1/depth, so resizing 1/depth is exactly resizing the network's output and converting afterwards (what monodepth2
does with its disparities; numbers compare). Bilinear weights are those of ``F.interpolate(align_corners=False)``
(= cv2.resize INTER_LINEAR), the half-pixel convention ``resize_intrinsics`` assumes.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from .metrics import DEPTH_METRICS, compute_depth_metrics

__all__ = ["CROPS", "DepthEvaluator", "crop_mask", "eigen_crop_mask", "evaluate_depth", "garg_crop_mask",
           "resize_depth"]

log = logging.getLogger(__name__)

# Crop boxes as fractions of the ground truth's (H, W): rows [top, bottom), cols [left, right), int() cast.
_GARG = (0.40810811, 0.99189189, 0.03594771, 0.96405229)  # Garg et al. 2016, used by Godard et al. and the paper
_EIGEN = (0.3324324, 0.91351351, 0.0359477, 0.96405229)  # Eigen et al. 2014
CROPS = ("garg", "eigen", None)


def _box_mask(h: int, w: int, box: tuple[float, float, float, float]) -> np.ndarray:
    top, bottom, left, right = box
    mask = np.zeros((h, w), bool)
    mask[int(top * h):int(bottom * h), int(left * w):int(right * w)] = True
    return mask


def garg_crop_mask(h: int, w: int) -> np.ndarray:
    """(h, w) bool: rows [int(0.40810811 h), int(0.99189189 h)), cols [int(0.03594771 w), int(0.96405229 w)).

    For 375x1242 that is rows 153:371, cols 44:1197.
    """
    return _box_mask(h, w, _GARG)


def eigen_crop_mask(h: int, w: int) -> np.ndarray:
    """(h, w) bool: rows [int(0.3324324 h), int(0.91351351 h)), cols [int(0.0359477 w), int(0.96405229 w))."""
    return _box_mask(h, w, _EIGEN)


def crop_mask(crop: str | None, h: int, w: int) -> np.ndarray:
    """The named crop (``"garg"``, ``"eigen"``, or None for the whole image) as an (h, w) bool mask."""
    if crop == "garg":
        return garg_crop_mask(h, w)
    if crop == "eigen":
        return eigen_crop_mask(h, w)
    if crop is None or crop == "none":
        return np.ones((h, w), bool)
    raise ValueError(f"crop must be one of 'garg', 'eigen' or None, got {crop!r}")


def resize_depth(depth, size: tuple[int, int]) -> np.ndarray:
    """Resize a positive (h, w) depth map to ``size`` = (H, W), bilinearly on inverse depth.

    Returns (H, W) float64 (the input itself, as float64, when the size already matches).
    """
    d = torch.as_tensor(np.asarray(depth) if not torch.is_tensor(depth) else depth).double()
    if d.dim() != 2:
        raise ValueError(f"a depth prediction must be (h, w), got shape {tuple(d.shape)}")
    if tuple(d.shape) == tuple(size):
        return d.cpu().numpy()
    inv = F.interpolate((1.0 / d)[None, None], size=tuple(size), mode="bilinear", align_corners=False)
    return (1.0 / inv[0, 0]).cpu().numpy()


@dataclass
class DepthEvaluator:
    """Accumulates the Eigen protocol image by image (``add``), so the ground truth need not all be in memory.

    ``per_image`` holds each scored image's metrics; ``ratios`` the median-scaling ratios; ``skipped`` the
    indices of images with no valid pixel (not averaged; reported).
    """

    min_depth: float = 1e-3
    max_depth: float = 80.0
    crop: str | None = "garg"
    median_scaling: bool = False
    per_image: list[dict[str, float]] = field(default_factory=list)
    ratios: list[float] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    _seen: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.min_depth < self.max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {self.min_depth} and {self.max_depth}")
        crop_mask(self.crop, 1, 1)  # validates the name

    def add(self, gt, pred) -> dict[str, float] | None:
        """Score one image. gt: (H, W) metres, 0 = no ground truth; pred: (h, w) positive depth (any size).

        Returns the image's metrics, or None when it has no valid pixel.
        """
        index, self._seen = self._seen, self._seen + 1
        gt = np.asarray(gt.detach().cpu() if torch.is_tensor(gt) else gt, dtype=np.float64)
        if gt.ndim != 2:
            raise ValueError(f"ground truth of image {index} must be (H, W), got shape {gt.shape}")
        pred = resize_depth(pred, gt.shape)
        if not np.isfinite(pred).all() or (pred <= 0).any():
            raise ValueError(f"prediction of image {index} must be positive and finite "
                             f"(min {np.nanmin(pred)}, {int((~np.isfinite(pred)).sum())} non-finite)")
        valid = (gt > self.min_depth) & (gt < self.max_depth) & crop_mask(self.crop, *gt.shape)
        if not valid.any():
            self.skipped.append(index)
            log.warning("depth evaluation: image %d has no ground truth in (%g, %g) m inside the %s crop; skipped",
                        index, self.min_depth, self.max_depth, self.crop)
            return None
        g, p = gt[valid], pred[valid]
        if self.median_scaling:
            ratio = float(np.median(g) / np.median(p))
            self.ratios.append(ratio)
            p = p * ratio
        metrics = compute_depth_metrics(g, np.clip(p, self.min_depth, self.max_depth))
        self.per_image.append(metrics)
        return metrics

    def result(self) -> dict[str, float]:
        """Metrics averaged over the scored images (paper order), plus n_images, n_skipped and, with median
        scaling, ratio_median and ratio_std (std of ratio / median ratio)."""
        if not self.per_image:
            raise ValueError(f"depth evaluation: none of the {self._seen} images had valid ground truth "
                             f"(in ({self.min_depth}, {self.max_depth}) m inside the {self.crop} crop)")
        out = {k: float(np.mean([m[k] for m in self.per_image])) for k in DEPTH_METRICS}
        out.update(n_images=len(self.per_image), n_skipped=len(self.skipped))
        if self.median_scaling:
            med = float(np.median(self.ratios))
            out.update(ratio_median=med, ratio_std=float(np.std(np.asarray(self.ratios) / med)))
        return out


def evaluate_depth(gt_depths: Sequence | Iterable, pred_depths: Sequence | Iterable, min_depth: float = 1e-3,
                   max_depth: float = 80.0, crop: str | None = "garg", median_scaling: bool = False) -> dict:
    """The Eigen protocol over paired lists of ground truths (H, W) and predictions (h, w), see the module doc.

    Returns:
        dict abs_rel sq_rel rmse rmse_log a1 a2 a3 (averaged over images), n_images, n_skipped, and with
        median scaling ratio_median, ratio_std.
    """
    gt_depths, pred_depths = list(gt_depths), list(pred_depths)
    if len(gt_depths) != len(pred_depths):
        raise ValueError(f"got {len(gt_depths)} ground-truth maps but {len(pred_depths)} predictions")
    evaluator = DepthEvaluator(min_depth, max_depth, crop, median_scaling)
    for gt, pred in zip(gt_depths, pred_depths):
        evaluator.add(gt, pred)
    return evaluator.result()
