"""Depth and normal error metrics, as reported in the paper's Tables I and II.

Depth (Eigen et al.): abs_rel, sq_rel, rmse, rmse_log and the thresholds a_k = mean(max(gt/pred, pred/gt) < 1.25^k).
Normals: mean and median angular error in degrees and the fractions under 11.25, 22.5 and 30 degrees.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = [
    "DEPTH_METRICS",
    "NORMAL_METRICS",
    "angular_error_deg",
    "compute_depth_metrics",
    "compute_normal_metrics",
]

DEPTH_METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
NORMAL_METRICS = ("mean", "median", "a11", "a22", "a30")


def _as_tensor(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x).double()


def compute_depth_metrics(gt, pred) -> dict[str, float]:
    """Depth errors over pixels the caller has already selected (valid, cropped, capped).

    Args:
        gt, pred: arrays or tensors of the same shape, e.g. (H, W) or (N,), positive depths in metres.

    Returns:
        dict with abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3 (floats). NaN for every metric if empty.
    """
    gt, pred = _as_tensor(gt).flatten(), _as_tensor(pred).flatten()
    if gt.shape != pred.shape:
        raise ValueError(f"gt and pred must have the same number of pixels, got {gt.numel()} and {pred.numel()}")
    if gt.numel() == 0:
        return {k: float("nan") for k in DEPTH_METRICS}
    if (gt <= 0).any() or (pred <= 0).any():
        raise ValueError("compute_depth_metrics takes positive depths only: select valid pixels and clip first")
    ratio = torch.maximum(gt / pred, pred / gt)
    return {
        "abs_rel": ((gt - pred).abs() / gt).mean().item(),
        "sq_rel": ((gt - pred).pow(2) / gt).mean().item(),
        "rmse": (gt - pred).pow(2).mean().sqrt().item(),
        "rmse_log": (gt.log() - pred.log()).pow(2).mean().sqrt().item(),
        "a1": (ratio < 1.25).double().mean().item(),
        "a2": (ratio < 1.25**2).double().mean().item(),
        "a3": (ratio < 1.25**3).double().mean().item(),
    }


def angular_error_deg(gt: torch.Tensor, pred: torch.Tensor, dim: int = 0) -> torch.Tensor:
    """``degrees(arccos(clip(<n_gt, n_pred>, -1, 1)))`` along ``dim`` (both unit vectors)."""
    cos = (gt * pred).sum(dim).clamp(-1.0, 1.0)
    return torch.rad2deg(torch.arccos(cos))


def compute_normal_metrics(gt, pred, mask=None) -> dict[str, float]:
    """Angular errors of normals.

    Args:
        gt, pred: (3, H, W) or (H, W, 3) unit normals (channel axis found by its size 3).
        mask: (H, W) bool of pixels to score; all pixels when None.

    Returns:
        dict with mean and median (degrees) and a11, a22, a30 (fractions below 11.25, 22.5, 30 degrees).
    """
    gt, pred = _as_tensor(gt), _as_tensor(pred)
    if gt.shape != pred.shape or gt.dim() != 3 or 3 not in (gt.shape[0], gt.shape[-1]):
        raise ValueError(f"normals must be (3, H, W) or (H, W, 3) and match, got {tuple(gt.shape)} and "
                         f"{tuple(pred.shape)}")
    dim = 0 if gt.shape[0] == 3 else -1
    err = angular_error_deg(gt, pred, dim=dim)
    if mask is not None:
        err = err[_as_tensor(mask).bool()]
    err = err.flatten()
    if err.numel() == 0:
        return {k: float("nan") for k in NORMAL_METRICS}
    return {
        "mean": err.mean().item(),
        # numpy's median, as the field's evaluation code computes it: the mean of the two middle values for an
        # even count (torch.median returns the lower one).
        "median": float(np.median(err.detach().cpu().numpy())),
        "a11": (err < 11.25).double().mean().item(),
        "a22": (err < 22.5).double().mean().item(),
        "a30": (err < 30.0).double().mean().item(),
    }
