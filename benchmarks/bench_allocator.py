"""A training step with glibc's malloc defaults against freed memory kept (``keep_freed_memory``), fresh processes.

    python benchmarks/bench_allocator.py [--sizes 128x416 160x608] [--rounds 2] [--steps 5] [--threads 2]

Each measurement is one fresh process (the allocator cannot be put back once a process has run with it) that
builds the trainer's composed config (small nets, the default loss, batch 4, the batches drawn first), runs two
warm-up steps (forward, loss, backward, Adam) and then ``--steps`` timed ones, and reports per step: wall time,
user and system CPU time and minor page faults (``getrusage``), and the process's peak resident size. The two
settings alternate within each round; the last lines are the medians over the rounds and the ratios kept /
defaults. The page faults and the system time are the mechanism (selfsup_geo/allocator.py); the wall time is what
they cost on this machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

CHILD = r"""
import json, resource, sys, time
import torch
from hydra.utils import instantiate
from selfsup_geo.allocator import keep_freed_memory
from selfsup_geo.config import compose
from selfsup_geo.data import finish_images

mode, height, width, steps, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
kept = keep_freed_memory() if mode == "kept" else False
torch.set_num_threads(threads)
cfg = compose(["paths.output_dir=/tmp/bench_allocator", "data.num_workers=0", "data.cache_dir=null",
               f"data.height={height}", f"data.width={width}"])
datamodule = instantiate(cfg.data)
datamodule.setup("fit")
model = instantiate(cfg.model, loss=instantiate(cfg.loss))
optimizer = torch.optim.Adam(model.parameters(), 1e-4)
loader = iter(datamodule.train_dataloader())
batches = [finish_images(next(loader)) for _ in range(steps + 2)]

def step(batch):
    optimizer.zero_grad(set_to_none=True)
    model.compute_loss(batch, model.predict_geometry(batch)).total.backward()
    optimizer.step()

for batch in batches[:2]:
    step(batch)
before, start = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
for batch in batches[2:]:
    step(batch)
wall, after = time.perf_counter() - start, resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"kept": kept, "wall": wall / steps, "user": (after.ru_utime - before.ru_utime) / steps,
                  "system": (after.ru_stime - before.ru_stime) / steps,
                  "faults": (after.ru_minflt - before.ru_minflt) / steps, "peak_mib": after.ru_maxrss / 1024}))
"""

MODES = ("defaults", "kept")


def measure(mode: str, size: str, steps: int, threads: int) -> dict[str, float]:
    height, width = size.split("x")
    out = subprocess.run([sys.executable, "-c", CHILD, mode, height, width, str(steps), str(threads)],
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=["128x416", "160x608"])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    print(f"{args.steps} steps after 2 warm-up per process, {args.threads} torch threads, {args.rounds} rounds")
    for size in args.sizes:
        runs: dict[str, list[dict[str, float]]] = {m: [] for m in MODES}
        for r in range(args.rounds):
            for mode in MODES if r % 2 == 0 else MODES[::-1]:  # alternate which goes first
                result = measure(mode, size, args.steps, args.threads)
                runs[mode].append(result)
                print(f"{size} round {r + 1} {mode:8s}: {result['wall']:.3f} s/step, user {result['user']:.3f} s, "
                      f"system {result['system']:.3f} s, {result['faults']:,.0f} page faults/step, peak "
                      f"{result['peak_mib']:.0f} MiB{'' if mode == 'defaults' or result['kept'] else ' (not glibc)'}",
                      flush=True)
        med = {m: {k: statistics.median(r[k] for r in runs[m]) for k in runs[m][0] if k != "kept"} for m in MODES}
        d, k = med["defaults"], med["kept"]
        print(f"{size} medians: defaults {d['wall']:.3f} s/step ({d['system']:.3f} s system, {d['faults']:,.0f} "
              f"faults), kept {k['wall']:.3f} s/step ({k['system']:.3f} s system, {k['faults']:,.0f} faults); "
              f"kept / defaults: wall {k['wall'] / d['wall']:.2f}x, CPU "
              f"{(k['user'] + k['system']) / (d['user'] + d['system']):.2f}x, peak memory "
              f"{k['peak_mib'] / d['peak_mib']:.2f}x")


if __name__ == "__main__":
    main()
