"""Training speed on an accelerator, in one run of under five minutes: the script a session runs when it is lent one.

    bash benchmarks/gpu_check.sh                     # on the device: nvidia-smi, then this script with a guard
    python benchmarks/gpu_bench.py                   # paper setting: 160x608, batch 8, ResNet50-1by2 nets
    python benchmarks/gpu_bench.py --device cpu --model small --size 64x192 --batch 2 --steps 2 --warmup 1 \
        --goal-batches 4 --data-seconds 1 --data-samples 8 --workers 1 --ddp-procs 2 --channels-last both  # smoke

Sections, all in the same process (the DDP ranks are spawned from it):
  1. precisions x memory formats (``--precisions``, ``--channels-last``): a full training step (DepthNet +
     NormalNet on t and t-1, PoseNet, the six-term loss on a 4-level pyramid in float32, backward, Adam) in
     steps/s and samples/s with the peak accelerator memory; the nets-only baseline (the same nets' forward +
     backward + Adam, trivial loss) and the ratio step / nets-only; inference (DepthNet + NormalNet) frames/s at
     batch 1 and batch B. Then the channels_last / contiguous ratios of each precision.
  2. larger batches (``--goal-batches``): the training step alone in the goal precision (bf16 where measured) and
     the faster memory format, samples tiled from the rendered batches; out of memory is reported, not raised.
  3. data check (``_gpu_data``): the training DataLoader alone (workers, render cache in a fresh temporary
     directory under ``--cache-dir``, pinned memory, non-blocking copies), first pass rendering, second from the
     cache, each for ``--data-seconds``; ratio data samples/s over the goal step's samples/s.
  4. DDP (``_gpu_ddp``): the same step in DistributedDataParallel, 1 process and ``--ddp-procs`` processes.
  5. the goal figure: the best bf16 training samples/s against the issue's goal (>= 1000 samples/s at 160x608
     with the paper's nets, data not the limit), printed, never asserted.
The rendered batches are made once on the CPU before timing, so sections 1, 2 and 4 measure the device's compute.
``--json PATH`` writes every number with the device, the versions and the arguments, after each section (a run
cut short leaves what it measured, ``complete: false``). ``--budget-s`` ends a stuck run with the stacks printed.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import math
import os
import platform
import sys
import time

import torch
from _gpu_data import data_check
from _gpu_ddp import ddp_check
from _gpu_parts import ComputeBench, build_model, make_batches

GOAL_SAMPLES_PER_S = 1000.0


def parse_args(argv=None) -> argparse.Namespace:
    cuda = torch.cuda.is_available()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda" if cuda else "cpu")
    p.add_argument("--model", default="paper", help="conf/model option (paper = ResNet50-1by2)")
    p.add_argument("--size", default="160x608", help="HxW in pixels")
    p.add_argument("--batch", type=int, default=8, help="samples per step (sections 1, 3, 4)")
    p.add_argument("--steps", type=int, default=20, help="timed steps of each measurement")
    p.add_argument("--warmup", type=int, default=5, help="untimed steps before each measurement")
    p.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    p.add_argument("--channels-last", choices=["off", "on", "both"], default=None,
                   help="memory formats of the nets (default: both on cuda, off on cpu)")
    p.add_argument("--goal-batches", type=int, nargs="*", default=None,
                   help="larger batches for the training step alone (default: 32 64 on cuda, none on cpu)")
    p.add_argument("--workers", type=int, default=None, help="DataLoader workers (default: CPUs - 1, at most 15)")
    p.add_argument("--cache-dir", default=None, help="where the data check's fresh temporary render cache goes")
    p.add_argument("--data-seconds", type=float, default=20.0, help="time budget of each data pass (0: skip)")
    p.add_argument("--data-samples", type=int, default=2048, help="training split size of the data check")
    p.add_argument("--ddp-procs", type=int, default=None,
                   help="DDP processes (default: the GPUs on cuda, 2 with gloo on cpu; 0: skip)")
    p.add_argument("--ddp-steps", type=int, default=None, help="timed DDP steps per rank (default: --steps)")
    p.add_argument("--ddp-seconds", type=float, default=150.0, help="wall-time limit of the whole DDP check")
    p.add_argument("--budget-s", type=float, default=450.0, help="dump stacks and exit after this long (0: off)")
    p.add_argument("--json", help="write the results to this file (after every section)")
    args = p.parse_args(argv)
    on_cuda = args.device.startswith("cuda")
    if args.channels_last is None:
        args.channels_last = "both" if on_cuda else "off"
    if args.goal_batches is None:
        args.goal_batches = [32, 64] if on_cuda else []
    if args.workers is None:
        args.workers = max(1, min(15, (os.cpu_count() or 2) - 1))
    if args.ddp_steps is None:
        args.ddp_steps = args.steps
    if args.ddp_procs is None:
        args.ddp_procs = torch.cuda.device_count() if on_cuda else 2
    return args


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or "?"


def finite(x):
    """``x`` with every NaN as None (null in strict JSON)."""
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite(v) for v in x]
    return None if isinstance(x, float) and math.isnan(x) else x


def fmt(x, spec=".1f") -> str:
    return "-" if x is None or math.isnan(x) else format(x, spec)


def print_compute(rows: list[dict], batch: int) -> None:
    print("\n## Precisions and memory formats\n")
    print("| precision | memory format | train steps/s | samples/s | nets-only steps/s | step / nets-only | "
          f"peak GiB | inference fps (batch 1) | inference fps (batch {batch}) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['precision']} | {r['memory_format']} | {r['train_steps_per_s']:.2f} | "
              f"{r['train_samples_per_s']:.1f} | {r['nets_only_steps_per_s']:.2f} | {r['step_over_nets_only']:.2f} | "
              f"{fmt(r['peak_mem_gib'], '.2f')} | {r['infer_fps_batch1']:.1f} | {r['infer_fps_batched']:.1f} |")


def channels_last_ratios(rows: list[dict]) -> list[dict]:
    """channels_last / contiguous rate ratios per precision (> 1: channels_last is faster)."""
    out = []
    for precision in dict.fromkeys(r["precision"] for r in rows):
        by = {r["memory_format"]: r for r in rows if r["precision"] == precision}
        if len(by) == 2:
            cl, co = by["channels_last"], by["contiguous"]
            out.append({"precision": precision, **{k: cl[k] / co[k] for k in
                        ("train_steps_per_s", "nets_only_steps_per_s", "infer_fps_batch1", "infer_fps_batched")}})
    print("\n## channels_last / contiguous (rate ratios, > 1: channels_last faster)\n")
    print("| precision | train step | nets only | inference (batch 1) | inference (batched) |\n|---|---|---|---|---|")
    for r in out:
        print(f"| {r['precision']} | {r['train_steps_per_s']:.2f} | {r['nets_only_steps_per_s']:.2f} | "
              f"{r['infer_fps_batch1']:.2f} | {r['infer_fps_batched']:.2f} |")
    if not out:
        print("| (one memory format measured: `--channels-last both` for the ratio) | - | - | - | - |")
    return out


def print_data(d: dict, step_rate: float) -> None:
    print(f"\n## Data check (training DataLoader alone: {d['workers']} workers, batch {d['batch']}, "
          f"pin_memory={d['pin_memory']}, cache under {d['cache_root']})\n")
    print("| pass | batches | samples/s | worker start-up s | data / step samples/s |\n|---|---|---|---|---|")
    for name, label in (("render", "1: rendering into a fresh cache"), ("cache", "2: from the cache")):
        r = d[name]
        print(f"| {label} | {r['batches']} | {fmt(r['samples_per_s'])} | {r['startup_s']:.1f} | "
              f"{fmt(r.get(name + '_over_step'), '.2f')} |")
    print(f"\nstep (the goal figure below): {step_rate:.1f} samples/s; cache misses in pass 2: {d['cache_misses']}; "
          f"entry {d['entry_mb']:.2f} MB. From the cache, {limit(d['cache']['cache_over_step'])}; while it renders "
          f"(first epoch), {limit(d['render']['render_over_step'])}.")


def limit(ratio: float) -> str:
    """The verdict on a data / step ratio of samples/s."""
    if math.isnan(ratio):
        return "data speed not measured (one batch only: raise --data-seconds)"
    return f"data is {'not ' if ratio >= 1 else ''}the limit ({ratio:.2f}x the step)"


def print_ddp(d: dict) -> None:
    print(f"\n## DDP on one node ({d['precision']}, {d['memory_format']})\n")
    print("| processes | backend | samples/s (total) | step s | wall s (start to exit) | error or warning |\n|---|---|---|---|---|---|")
    for g in d["groups"]:
        step = g["seconds"] / g["steps"] if "seconds" in g else None
        print(f"| {g['procs']} ({g['where']}) | {g['backend']} | {fmt(g.get('samples_per_s'))} | {fmt(step, '.3f')} | "
              f"{g['wall_s']:.1f} | {g.get('error', g.get('warning', ''))} |")
    scaling = d.get("scaling")
    print(f"\nscaling {d['ideal']} / 1 process: {fmt(scaling, '.2f')} (ideal {d['ideal']}). {d['note']}".rstrip())


def main(argv=None) -> None:
    args = parse_args(argv)
    if args.budget_s > 0:
        faulthandler.dump_traceback_later(args.budget_s, exit=True)
    began = time.monotonic()
    device = torch.device(args.device)
    height, width = (int(x) for x in args.size.split("x"))
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True
        torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = True
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else f"CPU ({cpu_model()})"
    report = {"device": name, "torch": torch.__version__, "cuda": torch.version.cuda, "python": sys.version.split()[0],
              "cpus": os.cpu_count(), "args": vars(args), "size": [height, width], "complete": False}

    def save():
        report["elapsed_s"] = time.monotonic() - began
        if args.json:
            with open(args.json, "w") as f:
                json.dump(finite(report), f, indent=2)

    print(f"device {name}, model={args.model}, {height}x{width}, batch {args.batch}, torch {torch.__version__}, "
          f"{os.cpu_count()} CPUs", flush=True)
    save()
    cpu_batches = make_batches(4, args.batch, height, width)
    bench = ComputeBench(build_model(args.model, device), [{k: v.to(device) for k, v in b.items()}
                                                           for b in cpu_batches], device, args.steps, args.warmup)
    formats = {"off": [False], "on": [True], "both": [False, True]}[args.channels_last]
    rows = []
    for precision in args.precisions:
        for cl in formats:
            rows.append(bench.row(precision, cl))
            print(f"  {precision} {rows[-1]['memory_format']}: {rows[-1]['train_steps_per_s']:.2f} steps/s "
                  f"({time.monotonic() - began:.0f} s)", flush=True)
    report["compute"] = rows
    print_compute(rows, args.batch)
    report["channels_last_ratio"] = channels_last_ratios(rows)
    save()

    goal_precision = "bf16" if "bf16" in args.precisions else args.precisions[0]
    best = max((r for r in rows if r["precision"] == goal_precision), key=lambda r: r["train_samples_per_s"])
    best_cl = best["memory_format"] == "channels_last"
    report["goal_batches"] = [bench.train_only(goal_precision, best_cl, b) for b in args.goal_batches]
    if args.goal_batches:
        print(f"\n## Larger batches ({goal_precision}, {best['memory_format']}, training step alone)\n")
        print("| batch | train steps/s | samples/s | peak GiB | error |\n|---|---|---|---|---|")
        for r in report["goal_batches"]:
            print(f"| {r['batch']} | {fmt(r.get('train_steps_per_s'), '.2f')} | {fmt(r.get('train_samples_per_s'))} "
                  f"| {fmt(r.get('peak_mem_gib'), '.2f')} | {r.get('error', '')} |")
    goal_rows = [best, *(r for r in report["goal_batches"] if "error" not in r)]
    goal = max(goal_rows, key=lambda r: r["train_samples_per_s"])
    del bench
    if device.type == "cuda":
        torch.cuda.empty_cache()
    save()

    if args.data_seconds > 0:
        d = data_check(height, width, args.batch, args.workers, device, args.data_seconds, args.data_samples,
                       args.cache_dir)  # fmt: skip
        for name_ in ("render", "cache"):
            d[name_][name_ + "_over_step"] = d[name_]["samples_per_s"] / goal["train_samples_per_s"]
        d["step_samples_per_s"] = goal["train_samples_per_s"]
        ratio = d["cache"]["cache_over_step"]
        d["data_is_the_limit"] = None if math.isnan(ratio) else bool(ratio < 1)
        report["data"] = d
        print_data(d, goal["train_samples_per_s"])
        save()

    if args.ddp_procs > 0:
        report["ddp"] = ddp_check(args.ddp_procs, args.model, cpu_batches[:2], device, goal_precision, best_cl,
                                  args.ddp_steps, args.warmup, args.ddp_seconds)  # fmt: skip
        print_ddp(report["ddp"])
        save()

    data_ok = {False: "yes", True: "no", None: "not measured"}[report.get("data", {}).get("data_is_the_limit")]
    report["goal"] = {"samples_per_s": goal["train_samples_per_s"], "batch": goal["batch"],
                      "precision": goal["precision"], "memory_format": goal["memory_format"],
                      "goal_samples_per_s": GOAL_SAMPLES_PER_S, "data_keeps_up": data_ok == "yes"}  # fmt: skip
    print(f"\n## Goal\n\ntraining {goal['train_samples_per_s']:.1f} samples/s at {height}x{width}, {goal['precision']}, "
          f"{goal['memory_format']}, batch {goal['batch']}, model={args.model} (goal: >= {GOAL_SAMPLES_PER_S:.0f} "
          f"samples/s at 160x608 bf16 with --model paper, data not the limit; data keeps up: "
          f"{data_ok if 'data' in report else 'not checked'})")
    report["complete"] = True
    save()
    print(f"\ndone in {time.monotonic() - began:.0f} s", flush=True)


if __name__ == "__main__":
    main()
