"""Data check of ``gpu_bench.py``: does the training DataLoader keep up with the training step?

The loader is the one training uses, ``SyntheticDataModule(...).train_dataloader()`` (shuffled, augmented,
``num_workers`` persistent workers, ``pin_memory`` on CUDA, 8-bit images as ``conf/data/synthetic.yaml`` delivers them),
with its render cache in a fresh temporary directory, and every batch copied to the device with ``non_blocking=True``
and finished there (``finish_images``: bytes to augmented float images) as the LightningModule does. Two passes, each timed alone
(no training step runs meanwhile):

  1. render: the cache is empty, so each sample is rendered, encoded and written (the first epoch of a run);
  2. cache: a new loader over the same split (same seed, so the same order) reads back the batches pass 1 drew
     (every later epoch). Files written during pass 2 are counted as misses (expected: 0).

Rates are samples/s from the arrival of the first batch to the last (the worker start-up before the first batch
is reported apart, as ``startup_s``: persistent workers pay it once per run).
"""

from __future__ import annotations

import gc
import shutil
import tempfile
import time
from pathlib import Path

import torch

from selfsup_geo.data import SyntheticDataModule, finish_images


def _timed_pass(loader, device: torch.device, seconds: float, max_batches: int | None) -> dict:
    """Draw batches until ``seconds`` have passed since the first one arrived, or ``max_batches`` were drawn."""
    start = time.perf_counter()
    first = None
    batches = samples = 0
    for batch in loader:
        moved = finish_images({k: v.to(device, non_blocking=True) for k, v in batch.items()})
        B = moved["image"].shape[0]
        batches += 1
        if first is None:
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            first = time.perf_counter()
        else:
            samples += B
        if (max_batches is not None and batches >= max_batches) or time.perf_counter() - first > seconds:
            break
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    end = time.perf_counter()
    if first is None:
        raise RuntimeError("the data loader yielded no batch")
    timed = end - first
    return {"batches": batches, "samples_timed": samples, "seconds": timed, "startup_s": first - start,
            "samples_per_s": samples / timed if samples else float("nan")}


def _entries(root: Path) -> int:
    return sum(1 for _ in root.rglob("*.zip"))


def data_check(height: int, width: int, batch: int, workers: int, device: torch.device, seconds: float,
               max_samples: int, cache_root: str | None = None, transfer_8bit: bool = True) -> dict:
    """Time the training loader's two passes (module docstring) at (height, width), ``batch`` samples a batch.

    Args:
        workers: DataLoader workers; seconds: time budget of each pass after its first batch;
        max_samples: size of the training split (bounds pass 1 if rendering is fast);
        cache_root: where the fresh temporary cache directory is made (None: the system's temporary directory);
            it is deleted afterwards.
        transfer_8bit: images from the workers as bytes, finished on the device (training's default), or floats.

    Returns ``{"render": pass 1, "cache": pass 2, "cache_misses", "entry_mb", "workers", ...}``; each pass as
    ``_timed_pass`` (batches, samples_timed, seconds, startup_s, samples_per_s).
    """
    if cache_root:
        Path(cache_root).expanduser().mkdir(parents=True, exist_ok=True)
    root = Path(tempfile.mkdtemp(prefix="gpu_bench_cache_", dir=Path(cache_root).expanduser() if cache_root else None))
    try:
        dm = SyntheticDataModule(height=height, width=width, batch_size=batch, num_workers=workers,
                                 num_train=max(max_samples, 2 * batch), num_val=1, num_test=1,
                                 pin_memory=device.type == "cuda", cache_dir=str(root),
                                 transfer_8bit=transfer_8bit)  # fmt: skip
        loader = dm.train_dataloader()
        render = _timed_pass(loader, device, seconds, None)
        del loader  # shuts its persistent workers down
        gc.collect()
        written = _entries(root)
        loader = dm.train_dataloader()
        cache = _timed_pass(loader, device, seconds, render["batches"])
        del loader
        gc.collect()
        entries = _entries(root)
        size = sum(p.stat().st_size for p in root.rglob("*.zip"))
        return {"workers": workers, "batch": batch, "transfer_8bit": transfer_8bit, "pin_memory": dm.pin_memory, "cache_root": str(root.parent),
                "render": render, "cache": cache, "cache_misses": entries - written,
                "entry_mb": size / max(entries, 1) / 1e6}  # fmt: skip
    finally:
        shutil.rmtree(root, ignore_errors=True)
