"""``packed_collate``: a batch of dict samples stacked into one shared-memory buffer per dtype.

torch's default collation gives every key of a batch its own shared-memory segment when it runs in a DataLoader
worker, and each segment is created, passed as a file descriptor and mapped again by the main process. A synthetic
sample has 11-13 keys, so at 128x416 that hand-over cost more than reading the sample from the render cache
(docs/benchmarks.md, "8-bit transfer and packed batches"). Here all tensors of one dtype are stacked into
consecutive, disjoint views of a single segment: one segment per dtype (two or three per batch), the same tensors
and dict as ``default_collate`` gives.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch.utils.data import default_collate, get_worker_info

__all__ = ["packed_collate"]


def _buffer(like: torch.Tensor, numel: int) -> torch.Tensor:
    """A 1-D tensor of ``numel`` elements of ``like``'s dtype, in shared memory when called in a worker (allocated
    there directly, as ``default_collate`` does, so the hand-over copies nothing)."""
    if get_worker_info() is None:
        return torch.empty(numel, dtype=like.dtype)
    storage = like._typed_storage()._new_shared(numel, device=like.device)
    return like.new(storage)[:numel]


def packed_collate(samples: Sequence[Mapping[str, torch.Tensor]]):
    """Stack dict samples of CPU tensors key by key, as ``default_collate``, into one buffer per dtype.

    Samples that are not dicts of CPU tensors with the same keys and shapes go to ``default_collate`` (which also
    raises its usual errors for mismatched samples).

    Returns:
        {key: (B, *shape)} with the keys in the first sample's order; tensors of one dtype are views of one buffer.
    """
    first = samples[0] if len(samples) else None
    if not isinstance(first, Mapping) or not all(
        isinstance(s, Mapping) and s.keys() == first.keys()
        and all(torch.is_tensor(v) and v.device.type == "cpu" and v.shape == first[k].shape for k, v in s.items())
        for s in samples
    ):
        return default_collate(samples)
    by_dtype: dict[torch.dtype, list[str]] = {}
    for key, value in first.items():
        by_dtype.setdefault(value.dtype, []).append(key)
    batch, B = {}, len(samples)
    for keys in by_dtype.values():
        flat = _buffer(first[keys[0]], sum(B * first[k].numel() for k in keys))
        offset = 0
        for key in keys:
            size = B * first[key].numel()
            view = flat[offset:offset + size].view(B, *first[key].shape)
            torch.stack([s[key] for s in samples], out=view)
            batch[key], offset = view, offset + size
    return {key: batch[key] for key in first}
