"""The loss pyramid: a training batch and the nets' predictions at each level of the loss's image pyramid.

Level s has size ceil(H / 2**s) x ceil(W / 2**s), the nets' own convention; images are area-averaged (as integer
average pooling where the factors allow, level by level), intrinsics rescaled to match.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F

from ..geometry import resize_intrinsics
from ..geometry.normals import unit_vectors

__all__ = ["_area_resize", "_batch_at", "_finest", "_level_size", "_pyramid", "_require"]

_IMAGE_KEYS = ("image", "image_stereo", "image_prev", "image_prev_stereo")


def _batch_at(batch: Mapping[str, torch.Tensor], size, full: Mapping[str, torch.Tensor] | None = None
              ) -> dict[str, torch.Tensor]:
    """The batch with its images area-downsampled to ``size`` and ``K`` to match (other keys as they are).

    ``batch`` may itself be a downsampled level of ``full``: it is the source when ``size`` divides its size
    exactly (area resampling composes then, and each level costs a quarter of the one before), else ``full`` is.
    """
    H, W = batch["image"].shape[-2:]
    if tuple(size) == (H, W):
        return dict(batch)
    if full is not None and (H % size[0] or W % size[1]):
        batch, (H, W) = full, full["image"].shape[-2:]
    out = dict(batch)
    for key in _IMAGE_KEYS:
        if key in batch:
            out[key] = _area_resize(batch[key], size)
    out["K"] = resize_intrinsics(batch["K"], (H, W), tuple(size))
    return out


def _area_resize(x: torch.Tensor, size) -> torch.Tensor:
    """``F.interpolate(x, size, mode="area")``: where the factors are integers, the mean of each block as sums of
    strided slices (rows, then columns): the same values to rounding, and some 10x faster forward on the CPU than
    ``avg_pool2d``, whose NCHW kernel took 8 ms of the loss's 150 at 128x416 (docs/benchmarks.md)."""
    H, W = x.shape[-2:]
    if H % size[0] or W % size[1]:
        return F.interpolate(x, size=tuple(size), mode="area")
    fh, fw = H // size[0], W // size[1]
    if fh * fw == 1:
        return x.clone()
    rows = x[..., 0::fh, :]
    for i in range(1, fh):
        rows = rows + x[..., i::fh, :]
    blocks = rows[..., 0::fw]
    for j in range(1, fw):
        blocks = blocks + rows[..., j::fw]
    return blocks.div_(fh * fw)  # a fresh tensor: at least one factor is above 1


def _finest(pred: torch.Tensor | list[torch.Tensor]) -> torch.Tensor:
    """A net's finest prediction: the widest of a list over scales, or the one tensor."""
    return max(pred, key=lambda x: x.shape[-1]) if isinstance(pred, (list, tuple)) else pred


def _pyramid(pred, size, levels: int, renormalise: bool = False) -> list[torch.Tensor]:
    """A net's output at ``levels`` pyramid levels of the input ``size``, finest first: level s is the net's own
    prediction of that size if it has one, else its finest prediction area-downsampled (unit normals renormalised).
    """
    preds = list(pred) if isinstance(pred, (list, tuple)) else [pred]
    by_size = {tuple(x.shape[-2:]): x for x in preds}
    finest = _finest(preds)
    out = []
    for s in range(levels):
        level_size = _level_size(size, s)
        x = by_size.get(level_size)
        if x is None:
            x = _area_resize(finest, level_size)
            if renormalise:
                x = unit_vectors(x, eps=1e-6)
        out.append(x)
    return out


def _level_size(size, s: int) -> tuple[int, int]:
    """Size of pyramid level s: the nets' convention, ceil(H / 2**s) x ceil(W / 2**s)."""
    return (-(-size[0] // 2**s), -(-size[1] // 2**s))


def _require(batch: Mapping[str, torch.Tensor], key: str) -> torch.Tensor:
    """``batch[key]``, or a KeyError that names the key and the keys the batch has."""
    if key not in batch:
        raise KeyError(f"the loss needs batch key {key!r}, which this batch lacks (it has: {', '.join(batch)})")
    return batch[key]
