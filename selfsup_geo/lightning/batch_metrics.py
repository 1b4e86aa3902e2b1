"""The depth and normal metrics of one batch against its ground truth: what validation and test log per batch."""

from __future__ import annotations

from collections.abc import Mapping

import torch

from ..eval import compute_depth_metrics, compute_normal_metrics
from ..eval.regions import region_metrics
from ..geometry import normals_from_depth

__all__ = ["batch_geometry_metrics"]


def batch_geometry_metrics(batch: Mapping[str, torch.Tensor], depth: torch.Tensor, normals_net: torch.Tensor | None,
                           min_depth: float, max_depth: float, by_region: bool = False) -> dict[str, float]:
    """Depth metrics of the (B, 1, H, W) predicted ``depth`` (clamped to [min_depth, max_depth], metric scale) on
    the pixels whose ``depth_gt`` lies inside that range, and, where the batch has ``normals_gt``, the angular
    errors of the normals from that depth (``normals_from_depth_*``) and of ``normals_net`` (``normals_net_*``,
    when given): per image, averaged over the images that have them (see
    :meth:`~selfsup_geo.lightning.SelfSupGeoModule.geometry_metrics`, which also documents ``by_region``).
    """
    depth = depth.float().clamp(min_depth, max_depth)
    gt = batch["depth_gt"].float()
    valid = (gt > min_depth) & (gt < max_depth)
    per_image: list[dict[str, float]] = []
    for b in range(gt.shape[0]):
        m = compute_depth_metrics(gt[b][valid[b]], depth[b][valid[b]]) if valid[b].any() else {}
        per_image.append(dict(m))
    if "normals_gt" in batch:
        K = batch["K"].to(depth.dtype)
        sources = {"normals_from_depth": normals_from_depth(depth, K)}
        if normals_net is not None:
            sources["normals_net"] = normals_net.float()
        for name, normals in sources.items():
            for b in range(gt.shape[0]):
                if valid[b].any():
                    m = compute_normal_metrics(batch["normals_gt"][b], normals[b], valid[b, 0])
                    per_image[b].update({f"{name}_{k}": v for k, v in m.items()})
        if by_region:
            for b, metrics in enumerate(per_image):
                moving = batch["moving_mask"][b:b + 1] if "moving_mask" in batch else None
                metrics.update(region_metrics(batch["image"][b:b + 1], batch["normals_gt"][b:b + 1], gt[b:b + 1],
                                               depth[b:b + 1], valid[b:b + 1], {k: v[b:b + 1] for k, v in
                                                                                 sources.items()}, moving))
    keys = sorted({k for d in per_image for k in d})
    return {k: sum(d[k] for d in per_image if k in d) / max(1, sum(k in d for d in per_image)) for k in keys}
