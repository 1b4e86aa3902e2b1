"""Synthetic renderer before / after a change: samples/s of two implementations, back to back in one run.

The old implementation is a ``git worktree`` of an earlier commit (its own ``selfsup_geo`` package), the new one
this checkout. Each measurement runs in a fresh Python process with ``selfsup_geo`` imported from one of the two
trees (a renderer may change process-wide state, e.g. how malloc keeps freed memory, so they must not share a
process), and rounds alternate between the two, so a machine that gets busier or quieter during the run affects
both alike. Per round and implementation, on one thread, after one warm-up sample:

- ``dataset``: ``SyntheticStreetDataset.__getitem__`` of that tree with augment and sensor effects on (the training
  default), i.e. what a DataLoader worker does per sample;
- ``render``: the renderer alone, what a sample asks of it: the sample's world plus its views (stereo pairs at t
  and t-1; ``--training``: the training config's three, without the right image at t-1), without the dataset's
  sensor noise, augmentation and tensor conversion.

Printed: medians over the rounds of samples per wall-clock second and per CPU second of the process (the latter
is less sensitive to other jobs on a shared machine), and new / old; and the median (range) of the rounds' own
new / old CPU ratios (each round renders the same samples with both trees, back to back).

    git worktree add --detach /tmp/renderer_old <commit>
    OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/bench_renderer_speedup.py --old /tmp/renderer_old
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# Runs in a fresh interpreter: argv = root, height, width, first index, count, dataset options (JSON; those the
# tree's dataset does not take are dropped).
WORKER = r"""
import inspect, json, os, sys, time
root, height, width, first, count = sys.argv[1], *map(int, sys.argv[2:6])
options = json.loads(sys.argv[6])
sys.path.insert(0, root)
import numpy as np
import torch
torch.set_num_threads(1)
import selfsup_geo.data.synthetic as syn
if not os.path.samefile(os.path.dirname(syn.__file__), os.path.join(root, "selfsup_geo", "data", "synthetic")):
    raise SystemExit(f"selfsup_geo imported from {syn.__file__}, not from {root}")
Dataset = syn.SyntheticStreetDataset
accepted = inspect.signature(Dataset).parameters
extra = {k: v for k, v in {"cache_dir": None, **options}.items() if k in accepted}
indices = range(first, first + count)
def timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    for i in indices:
        fn(i)
    return count / (time.perf_counter() - wall), count / (time.process_time() - cpu)
ds = Dataset("train", first + count + 1, height, width, augment=True, **extra)
def render(i):
    world = ds.world(i)
    for j, frame in enumerate(ds.frames(i)):
        pose = world.camera_pose(frame)
        world.render(pose, ds.K, height, width)
        if j == 0 or getattr(ds, "prev_stereo", True):
            world.render(ds.T_stereo @ pose, ds.K, height, width)
ds[first + count]  # warm-up: first-call costs
render(first + count)
print(json.dumps({"dataset": timed(ds.__getitem__), "render": timed(render)}))
"""


def measure(root: Path, height: int, width: int, first: int, count: int, options: dict) -> dict[str, list[float]]:
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env.pop("PYTHONPATH", None)
    out = subprocess.run([sys.executable, "-c", WORKER, str(root), str(height), str(width), str(first), str(count),
                          json.dumps(options)],
                         capture_output=True, text=True, env=env, cwd=root, check=False)  # fmt: skip
    if out.returncode != 0:
        raise RuntimeError(f"worker for {root} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def describe(root: Path) -> str:
    def git(*a: str) -> str:
        return subprocess.run(
            ["git", "-C", str(root), *a], capture_output=True, text=True, check=False
        ).stdout.strip()

    dirty = git("status", "--porcelain", "--", "selfsup_geo/data/synthetic")
    return git("rev-parse", "--short", "HEAD") + (
        " + uncommitted changes in selfsup_geo/data/synthetic" if dirty else ""
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--old", type=Path, required=True, help="root of a git worktree with the old implementation"
    )
    parser.add_argument(
        "--new", type=Path, default=REPO, help="root of the new implementation (default: this checkout)"
    )
    parser.add_argument("--sizes", nargs="+", default=["128x416", "160x608"], help="HxW")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds per size")
    parser.add_argument(
        "--n", type=int, default=6, help="samples per round and implementation (new ones each round)"
    )
    parser.add_argument("--training", action="store_true",
                        help="the training config's sample (conf/data/synthetic.yaml: no right images and no truth at "
                             "t-1, 8-bit delivery) instead of the dataset's defaults (all four views)")
    args = parser.parse_args()
    options = {"prev_stereo": False, "prev_ground_truth": False, "deliver_8bit": True} if args.training else {}
    roots = {"old": args.old.resolve(), "new": args.new.resolve()}
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}; "
          f"{time.strftime('%Y-%m-%d %H:%M')}; one thread per process; dataset options {options or 'defaults'}")
    for name, root in roots.items():
        print(f"{name}: {root} ({describe(root)})")
    for size in args.sizes:
        height, width = (int(s) for s in size.split("x"))
        rates = {name: {"dataset": [], "render": []} for name in roots}
        for r in range(args.rounds):
            for name in list(roots) if r % 2 == 0 else list(roots)[::-1]:
                result = measure(roots[name], height, width, r * args.n, args.n, options)
                for what, rate in result.items():
                    rates[name][what].append(rate)
        for what in ("dataset", "render"):
            line = [f"{size} {what:7s}"]
            for i, clock in enumerate(("wall", "cpu")):
                old, new = (statistics.median(x[i] for x in rates[name][what]) for name in ("old", "new"))
                line.append(f"{clock}: old {old:6.2f}, new {new:6.2f} samples/s = {new / old:.2f}x")
                if clock == "wall":
                    spread = {n: [round(x[0], 2) for x in rates[n][what]] for n in ("old", "new")}
            # Each round renders the same samples with both trees, back to back: its ratio is paired, and the median
            # of the rounds' ratios is less sensitive to a machine whose speed drifts than the ratio of medians.
            paired = [n[1] / o[1] for o, n in zip(rates["old"][what], rates["new"][what])]
            line.append(f"paired cpu ratio: median {statistics.median(paired):.2f}x "
                        f"({min(paired):.2f}-{max(paired):.2f})")
            print("  ".join(line) + f"  (wall per round: old {spread['old']}, new {spread['new']})")


if __name__ == "__main__":
    main()
