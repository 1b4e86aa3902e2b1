"""Compute timing of ``gpu_bench.py``: the model, its batches, and one training step per precision and memory format.

Shapes: a batch is the dict of ``SyntheticStreetDataset`` samples stacked on a leading batch dimension B: images
(B,3,H,W) in [0,1], K (B,3,3), poses (B,4,4), ground truth (B,1,H,W) / (B,3,H,W). Times are seconds, rates per
second of wall time, memory GiB.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from contextlib import nullcontext

import torch
from hydra.utils import instantiate

from selfsup_geo.config import compose
from selfsup_geo.data import SyntheticStreetDataset

Batch = dict[str, torch.Tensor]
DTYPES = {"fp32": None, "bf16": torch.bfloat16}


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def build_model(model: str, device: torch.device) -> torch.nn.Module:
    """The training config's SelfSupGeoModule (``conf/model/<model>.yaml``, the paper's ``loss=full``) on ``device``."""
    cfg = compose([f"model={model}", "loss=full", "paths.output_dir=/tmp/gpu_bench"])
    return instantiate(cfg.model, loss=instantiate(cfg.loss)).to(device)


def make_batches(n: int, batch: int, height: int, width: int) -> list[Batch]:
    """``n`` training batches of ``batch`` samples, rendered once on the CPU (one process, no cache)."""
    data = SyntheticStreetDataset("train", n * batch, height, width, seed=0)
    out = []
    for i in range(n):
        samples = [data[i * batch + j] for j in range(batch)]
        out.append({k: torch.stack([s[k] for s in samples]) for k in samples[0]})
    return out


def tile_batches(batches: list[Batch], batch: int, n: int = 2) -> list[Batch]:
    """``n`` batches of ``batch`` samples drawn cyclically from the samples of ``batches`` (for sizes larger than
    what was rendered: the speed of a step does not depend on which street it sees)."""
    pool = {k: torch.cat([b[k] for b in batches]) for k in batches[0]}
    total = next(iter(pool.values())).shape[0]
    device = next(iter(pool.values())).device
    return [{k: v[(torch.arange(batch, device=device) + i * batch) % total] for k, v in pool.items()}
            for i in range(n)]


def memory_format(channels_last: bool) -> torch.memory_format:
    return torch.channels_last if channels_last else torch.contiguous_format


def format_batch(batch: Batch, channels_last: bool) -> Batch:
    """The batch with its (B,3,H,W) images in the memory format the nets run in (other tensors as they are)."""
    fmt = memory_format(channels_last)
    return {k: v.contiguous(memory_format=fmt) if k.startswith("image") and v.dim() == 4 else v
            for k, v in batch.items()}


def autocast_for(device: torch.device, precision: str) -> Callable:
    dtype = DTYPES[precision]
    return (lambda: torch.autocast(device.type, dtype=dtype)) if dtype is not None else nullcontext


def train_step_fn(model, optimizer, autocast) -> Callable[[Batch], None]:
    """The training step: nets on t and t-1, PoseNet, the loss on its pyramid (float32), backward, Adam."""
    def train_step(batch: Batch) -> None:
        optimizer.zero_grad(set_to_none=True)
        with autocast():
            out = model.compute_loss(batch, model.predict_geometry(batch))
        out.total.backward()
        optimizer.step()
    return train_step


def nets_only_fn(model, optimizer, autocast) -> Callable[[Batch], None]:
    """The baseline: the same nets' forward + backward + Adam with a trivial loss (the mean of their outputs)."""
    def nets_only(batch: Batch) -> None:
        optimizer.zero_grad(set_to_none=True)
        with autocast():
            pred = model.predict_geometry(batch)
            loss = sum(x.float().mean() for v in pred.values() for x in (v if isinstance(v, list) else [v]))
        loss.backward()
        optimizer.step()
    return nets_only


def timed_loop(fn: Callable, inputs: list, steps: int, warmup: int, device: torch.device) -> float:
    """Seconds per call: total wall time of ``steps`` calls after ``warmup`` untimed calls, synchronised."""
    for i in range(warmup):
        fn(inputs[i % len(inputs)])
    sync(device)
    start = time.perf_counter()
    for i in range(steps):
        fn(inputs[i % len(inputs)])
    sync(device)
    return (time.perf_counter() - start) / steps


class ComputeBench:
    """One model, timed in several precisions and memory formats from the same initial weights.

    Args:
        model: a SelfSupGeoModule on ``device``; batches: the device batches it is timed on (B samples each).
    """

    def __init__(self, model, batches: list[Batch], device: torch.device, steps: int, warmup: int):
        self.model, self.batches, self.device = model, batches, device
        self.steps, self.warmup = steps, warmup
        self.initial = copy.deepcopy(model.state_dict())

    def _prepare(self, channels_last: bool) -> torch.optim.Optimizer:
        """The model in the memory format, back at its initial weights, with a fresh Adam."""
        self.model.to(memory_format=memory_format(channels_last))
        self.model.load_state_dict(self.initial)  # copies into the parameters: their memory format stays
        self.model.train()
        return torch.optim.Adam(self.model.parameters(), lr=1e-4)

    def row(self, precision: str, channels_last: bool) -> dict:
        """Training step, nets-only baseline and inference of one precision and memory format.

        Returns train_steps_per_s, train_samples_per_s, nets_only_steps_per_s, step_over_nets_only (time ratio),
        peak_mem_gib (NaN off CUDA), infer_fps_batch1, infer_fps_batched.
        """
        device, model, B = self.device, self.model, self.batches[0]["image"].shape[0]
        optimizer = self._prepare(channels_last)
        autocast = autocast_for(device, precision)
        batches = [format_batch(b, channels_last) for b in self.batches]
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
        step_s = timed_loop(train_step_fn(model, optimizer, autocast), batches, self.steps, self.warmup, device)
        peak = torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else float("nan")
        nets_s = timed_loop(nets_only_fn(model, optimizer, autocast), batches, self.steps, self.warmup, device)
        del optimizer
        model.eval()

        def infer(image: torch.Tensor) -> None:
            with torch.inference_mode(), autocast():
                model.depth_net(image), model.normal_net(image)

        images = [b["image"] for b in batches]
        infer_1 = timed_loop(infer, [x[:1] for x in images], self.steps, self.warmup, device)
        infer_b = timed_loop(infer, images, self.steps, self.warmup, device)
        return {"precision": precision, "memory_format": "channels_last" if channels_last else "contiguous",
                "batch": B, "train_steps_per_s": 1 / step_s, "train_samples_per_s": B / step_s,
                "nets_only_steps_per_s": 1 / nets_s, "step_over_nets_only": step_s / nets_s, "peak_mem_gib": peak,
                "infer_fps_batch1": 1 / infer_1, "infer_fps_batched": B / infer_b}  # fmt: skip

    def train_only(self, precision: str, channels_last: bool, batch: int) -> dict:
        """The training step alone at another batch size (samples tiled from the rendered ones); an out-of-memory
        error is reported in the row (``error``) rather than raised."""
        optimizer = self._prepare(channels_last)
        batches = [format_batch(b, channels_last) for b in tile_batches(self.batches, batch)]
        row = {"precision": precision, "memory_format": "channels_last" if channels_last else "contiguous",
               "batch": batch}  # fmt: skip
        if self.device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(self.device)
        try:
            step = train_step_fn(self.model, optimizer, autocast_for(self.device, precision))
            step_s = timed_loop(step, batches, self.steps, self.warmup, self.device)
        except torch.cuda.OutOfMemoryError as err:
            row["error"] = f"out of memory: {str(err).splitlines()[0]}"
        else:
            row.update(train_steps_per_s=1 / step_s, train_samples_per_s=batch / step_s)
        finally:
            del optimizer, batches
            if self.device.type == "cuda":
                row["peak_mem_gib"] = torch.cuda.max_memory_allocated(self.device) / 2**30
                torch.cuda.empty_cache()
        return row
