"""Score one model output against one evaluation item (the keys of ``eval.datasets``), for the CLI and callbacks.

``model_outputs`` runs the module on a batch of network inputs; ``add_depth`` and ``add_normals`` feed one item's
prediction into a DepthEvaluator / NormalEvaluator: the depth is resized to the GT size inside the depth
protocol; NormalNet's normals are resized to the GT size (bilinear, renormalised) and normals from the predicted
depth are computed at the GT size with the GT-size K.
"""

from __future__ import annotations

from contextlib import nullcontext

import torch

from .datasets import ground_truth_of
from .depth_protocol import DepthEvaluator
from .normal_protocol import NormalEvaluator, normals_from_depth_prediction, resize_normals

__all__ = ["add_depth", "add_normals", "has_trained_normal_net", "model_outputs"]


def has_trained_normal_net(module) -> bool:
    """Whether the module's NormalNet was trained (the baseline loss leaves it untouched: not worth scoring)."""
    return getattr(module, "normal_net", None) is not None and bool(getattr(module, "uses_normals", True))


@torch.no_grad()
def model_outputs(module, images: torch.Tensor, context=None) -> list[dict[str, torch.Tensor]]:
    """Per-image CPU float outputs (``depth`` (h, w), ``normals`` (3, h, w) if any) of ``module`` on (B, 3, h, w).

    ``context``: e.g. the trainer's precision-plugin forward context (autocast under mixed precision).
    """
    device = next(module.parameters()).device
    with context or nullcontext():
        out = module(images.to(device))
    depth = out["depth"][:, 0].float().cpu()
    normals = out["normals"].float().cpu() if "normals" in out else None
    return [{"depth": depth[b], **({"normals": normals[b]} if normals is not None else {})}
            for b in range(depth.shape[0])]


def add_depth(evaluator: DepthEvaluator, output: dict[str, torch.Tensor], sample: dict) -> dict | None:
    """Score one item's depth prediction (Eigen protocol); returns its metrics, None if it has no valid GT."""
    return evaluator.add(ground_truth_of(sample)["depth"], output["depth"])


def add_normals(evaluator: NormalEvaluator, output: dict[str, torch.Tensor], sample: dict, crop: str | None = None,
                use_normal_net: bool = True) -> None:
    """Score one item's normals: ``normalnet`` (if the output has normals and ``use_normal_net``) and
    ``from_depth`` (normals of the predicted depth at the GT size)."""
    gt = ground_truth_of(sample, crop)
    size = tuple(gt["normals"].shape[1:])
    if use_normal_net and "normals" in output:
        evaluator.add("normalnet", gt["normals"], resize_normals(output["normals"], size), gt["normals_mask"])
    from_depth = normals_from_depth_prediction(output["depth"].double(), gt["K"].numpy(), size)
    evaluator.add("from_depth", gt["normals"], from_depth, gt["normals_mask"])
