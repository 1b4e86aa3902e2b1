"""Training and inference speed on an accelerator, fp32 and bf16, in under five minutes.

    python benchmarks/gpu_bench.py                          # paper setting: 160x608, batch 8, ResNet50-1by2 nets
    python benchmarks/gpu_bench.py --device cpu --model small --size 64x192 --batch 2 --steps 2   # smoke test

For each precision it measures, in the same process:
  * a full training step (DepthNet + NormalNet on t and t-1, PoseNet, the six-term loss on a 4-level pyramid,
    backward, Adam) in steps/s and samples/s, with the peak accelerator memory;
  * the baseline: the same nets' forward + backward with a trivial loss (mean of the outputs), so the ratio
    step / nets-only says what the loss toolkit and warping cost on this device;
  * inference: DepthNet + NormalNet on single images and batches, frames/s.
Batches are rendered once on the CPU before timing (the synthetic renderer runs on CPU workers in training),
so the figures are the device's compute. Prints a markdown table; ``--json`` writes the numbers too.
"""

from __future__ import annotations

import argparse
import json
import time
from contextlib import nullcontext

import torch
from hydra.utils import instantiate

from selfsup_geo.config import compose
from selfsup_geo.data import SyntheticStreetDataset


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def make_batches(n: int, batch: int, height: int, width: int) -> list[dict[str, torch.Tensor]]:
    data = SyntheticStreetDataset("train", n * batch, height, width, seed=0)
    out = []
    for i in range(n):
        samples = [data[i * batch + j] for j in range(batch)]
        out.append({k: torch.stack([s[k] for s in samples]) for k in samples[0]})
    return out


def timed_loop(fn, batches, steps: int, warmup: int, device) -> float:
    """Median-free throughput: total wall time of ``steps`` calls after ``warmup`` calls, per call."""
    for i in range(warmup):
        fn(batches[i % len(batches)])
    sync(device)
    start = time.perf_counter()
    for i in range(steps):
        fn(batches[i % len(batches)])
    sync(device)
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--model", default="paper", help="conf/model option (paper = ResNet50-1by2)")
    parser.add_argument("--size", default="160x608")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--precisions", nargs="+", default=["fp32", "bf16"])
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    device = torch.device(args.device)
    height, width = (int(x) for x in args.size.split("x"))
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    cfg = compose([f"model={args.model}", "paths.output_dir=/tmp/gpu_bench"])
    model = instantiate(cfg.model, loss=instantiate(cfg.loss)).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    batches = [{k: v.to(device) for k, v in b.items()} for b in make_batches(4, args.batch, height, width)]
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    print(f"device {name}, model={args.model}, {height}x{width}, batch {args.batch}, torch {torch.__version__}")

    results = []
    for precision in args.precisions:
        dtype = {"fp32": None, "bf16": torch.bfloat16}[precision]
        autocast = (lambda: torch.autocast(device.type, dtype=dtype)) if dtype else nullcontext

        def train_step(batch):
            optimizer.zero_grad(set_to_none=True)
            with autocast():
                out = model.compute_loss(batch, model.predict_geometry(batch))
            out.total.backward()
            optimizer.step()

        def nets_only(batch):
            optimizer.zero_grad(set_to_none=True)
            with autocast():
                pred = model.predict_geometry(batch)
                loss = sum(x.float().mean() for v in pred.values() for x in (v if isinstance(v, list) else [v]))
            loss.backward()
            optimizer.step()

        model.train()
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
        step_s = timed_loop(train_step, batches, args.steps, args.warmup, device)
        peak = torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else float("nan")
        nets_s = timed_loop(nets_only, batches, args.steps, args.warmup, device)

        model.eval()
        images = [b["image"] for b in batches]

        def infer(image):
            with torch.inference_mode(), autocast():
                model.depth_net(image), model.normal_net(image)

        single = [x[:1] for x in images]
        infer_1 = timed_loop(infer, single, args.steps, args.warmup, device)
        infer_b = timed_loop(infer, images, args.steps, args.warmup, device)
        row = {"precision": precision, "train_steps_per_s": 1 / step_s, "train_samples_per_s": args.batch / step_s,
               "nets_only_steps_per_s": 1 / nets_s, "step_over_nets_only": step_s / nets_s, "peak_mem_gib": peak,
               "infer_fps_batch1": 1 / infer_1, "infer_fps_batched": args.batch / infer_b}
        results.append(row)
        print(f"  {precision}: {row['train_steps_per_s']:.2f} steps/s", flush=True)

    print("\n| precision | train steps/s | samples/s | nets-only steps/s | step / nets-only | peak GiB | "
          "inference fps (batch 1) | inference fps (batch %d) |" % args.batch)
    print("|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['precision']} | {r['train_steps_per_s']:.2f} | {r['train_samples_per_s']:.1f} | "
              f"{r['nets_only_steps_per_s']:.2f} | {r['step_over_nets_only']:.2f} | {r['peak_mem_gib']:.2f} | "
              f"{r['infer_fps_batch1']:.1f} | {r['infer_fps_batched']:.1f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"device": name, "size": [height, width], "batch": args.batch, "model": args.model,
                       "results": results}, f, indent=2)


if __name__ == "__main__":
    main()
