"""Metrics by region, from exact ground truth: where photometric matching is ambiguous, and where inverse-depth
smoothness is biased.

The paper's argument is that normals help exactly where (1) photometric matching is ambiguous, i.e. on
low-texture surfaces, and (2) an inverse-depth smoothness prior is wrong, i.e. on planes that are not
fronto-parallel (on a plane, 1/D is affine in the pixel and its gradient vanishes only when the plane faces the
camera). :func:`region_masks` splits the pixels with ground truth accordingly:

- ``low_texture``: the image's gradient magnitude, after a Gaussian blur (sigma 1 px, so the sensor noise does
  not count as texture), is below ``texture_threshold`` (in [0, 1] intensity per pixel; 0.01 = 2.55 grey levels);
  ``textured`` is the rest;
- ``tilted``: the true normal is more than ``tilt_deg`` (30) degrees from the fronto-parallel (0, 0, -1);
  ``fronto`` is the rest;
- and their four intersections (``low_texture_tilted`` ...);
- where the sample says which pixels move on their own (the moving street, ``moving_mask``): ``moving`` and
  ``static`` (:data:`MOTION_REGIONS`), where photometric consistency with the ego motion is wrong;
- where the true depth is given: ``near`` (closer than ``near_m``, 20 m) and ``far`` (:data:`DISTANCE_REGIONS`).
  A surface's slope is a sub-pixel disparity far away (at 64x208 the stereo disparity beyond 20 m is one or two
  pixels), so normals, from depth or from NormalNet, are judged fairly on the near pixels (docs/benchmarks.md).
"""

from __future__ import annotations

import math

import torch
from kornia.color import rgb_to_grayscale
from kornia.filters import gaussian_blur2d, spatial_gradient

from .metrics import angular_error_deg, compute_depth_metrics

__all__ = ["DISTANCE_REGIONS", "MOTION_REGIONS", "REGIONS", "region_masks", "region_metrics",
           "tilt_from_fronto_parallel_deg"]

REGIONS = ("low_texture", "textured", "tilted", "fronto", "low_texture_tilted", "low_texture_fronto",
           "textured_tilted", "textured_fronto")
MOTION_REGIONS = ("moving", "static")
DISTANCE_REGIONS = ("near", "far")


def tilt_from_fronto_parallel_deg(normals: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) unit normals facing the camera -> (B, 1, H, W) angle to (0, 0, -1), degrees."""
    return torch.rad2deg(torch.arccos((-normals[:, 2:3]).clamp(-1.0, 1.0)))


def texture_magnitude(image: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) image in [0, 1] -> (B, 1, H, W) normalised Sobel gradient magnitude of its blurred grey."""
    grey = gaussian_blur2d(rgb_to_grayscale(image.float()), (5, 5), (1.0, 1.0), border_type="replicate")
    return spatial_gradient(grey, "sobel", normalized=True).pow(2).sum(2).sqrt()


def region_masks(image: torch.Tensor, normals_gt: torch.Tensor, valid: torch.Tensor,
                 texture_threshold: float = 0.01, tilt_deg: float = 30.0,
                 moving: torch.Tensor | None = None, depth_gt: torch.Tensor | None = None,
                 near_m: float = 20.0) -> dict[str, torch.Tensor]:
    """(B, 1, H, W) bool masks of :data:`REGIONS` (and :data:`MOTION_REGIONS` when ``moving`` is given,
    :data:`DISTANCE_REGIONS` when ``depth_gt`` is), each within ``valid``.

    Args:
        image: (B, 3, H, W) reference image in [0, 1].
        normals_gt: (B, 3, H, W) true unit normals.
        valid: (B, 1, H, W) bool, pixels with ground truth.
        moving: (B, 1, H, W) bool, pixels whose surface moves independently of the static world, or None.
        depth_gt: (B, 1, H, W) true depth in metres, or None; ``near`` is ``depth_gt < near_m``.
    """
    if not (texture_threshold > 0 and 0 < tilt_deg < 90 and math.isfinite(texture_threshold)):
        raise ValueError(f"texture_threshold must be > 0 and tilt_deg in (0, 90), got {texture_threshold}, "
                         f"{tilt_deg}")
    if not (near_m > 0 and math.isfinite(near_m)):
        raise ValueError(f"near_m must be a positive distance in metres, got {near_m}")
    low = texture_magnitude(image) < texture_threshold
    tilted = tilt_from_fronto_parallel_deg(normals_gt.float()) > tilt_deg
    base = {"low_texture": low, "textured": ~low, "tilted": tilted, "fronto": ~tilted}
    masks = dict(base)
    for t in ("low_texture", "textured"):
        for g in ("tilted", "fronto"):
            masks[f"{t}_{g}"] = base[t] & base[g]
    if moving is not None:
        moving = moving.bool()
        masks.update(moving=moving, static=~moving)
    if depth_gt is not None:
        near = depth_gt < near_m
        masks.update(near=near, far=~near)
    return {k: m & valid for k, m in masks.items()}


def region_metrics(image: torch.Tensor, normals_gt: torch.Tensor, gt: torch.Tensor, depth: torch.Tensor,
                   valid: torch.Tensor, sources: dict[str, torch.Tensor],
                   moving: torch.Tensor | None = None) -> dict[str, float]:
    """One image's depth abs_rel / a1 and normals' mean angular errors within each region of :func:`region_masks`,
    and each region's share of the valid pixels (``<region>_fraction``); the distance regions come from ``gt``.

    Args:
        image, normals_gt: (1, 3, H, W); gt, depth: (1, 1, H, W) depths in metres; valid: (1, 1, H, W) bool;
        sources: name -> (1, 3, H, W) predicted normals (e.g. ``normals_net``, ``normals_from_depth``).
        moving: (1, 1, H, W) bool or None, see :func:`region_masks`.
    """
    out = {}
    for region, mask in region_masks(image, normals_gt, valid, moving=moving, depth_gt=gt).items():
        out[f"{region}_fraction"] = float(mask.sum() / valid.sum().clamp_min(1))
        if mask.any():
            m = compute_depth_metrics(gt[mask], depth[mask])
            out.update({f"{region}_abs_rel": m["abs_rel"], f"{region}_a1": m["a1"]})
            for name, normals in sources.items():
                err = angular_error_deg(normals_gt[0].float(), normals[0].float(), dim=0)[mask[0, 0]]
                out[f"{region}_{name}_mean"] = float(err.mean())
    return out
