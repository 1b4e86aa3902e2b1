"""The loss before / after a change: CPU time of the module's loss alone from two trees, back to back in one run.

The old implementation is a ``git worktree`` of an earlier commit (its own ``selfsup_geo`` package), the new one
this checkout. Each measurement runs in a fresh Python process with ``selfsup_geo`` imported from one tree, and
rounds alternate between the two, so a machine that gets busier or quieter affects both alike. A process builds
one synthetic batch (cache off, the same seed and index in both trees), the untrained small nets' predictions
(seeded, so the same in both trees), and times the "loss alone" of ``bench_step.py``: the composed loss's forward
+ backward on those predictions detached (every pyramid level), in CPU time of the process at one thread, the
fastest of ``--repeats`` calls after two warm-up calls (other jobs on a shared machine only ever add time: cache
and memory-bandwidth contention reach CPU time too); printed is the median of these over the rounds. It also
prints the loss total, which must agree between the trees for the comparison to mean anything.

    git worktree add --detach /tmp/loss_old <commit>
    python benchmarks/bench_loss_speedup.py --old /tmp/loss_old [--sizes 128x416 160x608] [-- hydra overrides]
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

# Runs in a fresh interpreter: argv = root, height, width, repeats, overrides (JSON).
WORKER = r"""
import json, os, sys, time
root, height, width, repeats, overrides = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), json.loads(sys.argv[5])
sys.path.insert(0, root)
import torch
torch.set_num_threads(1)
import selfsup_geo
if not os.path.samefile(os.path.dirname(selfsup_geo.__file__), os.path.join(root, "selfsup_geo")):
    raise SystemExit(f"selfsup_geo imported from {selfsup_geo.__file__}, not from {root}")
from hydra.utils import instantiate
from selfsup_geo.config import compose
cfg = compose(["paths.output_dir=/tmp/bench_loss_speedup", "loss=full", f"data.height={height}",
               f"data.width={width}", "data.num_workers=0", "data.cache_dir=null", *overrides])
dm = instantiate(cfg.data)
dm.setup("fit")
batch = torch.utils.data.default_collate([dm.train_set[i] for i in range(4)])
try:  # trees from before 8-bit transfer deliver float images already
    from selfsup_geo.data import finish_images
    batch = finish_images(batch)
except ImportError:
    pass
torch.manual_seed(0)
model = instantiate(cfg.model, loss=instantiate(cfg.loss))
with torch.no_grad():
    predictions = model.predict_geometry(batch)
def leaf(x):
    return x.detach().requires_grad_() if torch.is_tensor(x) and x.is_floating_point() else x
def once():
    p = {k: [leaf(x) for x in v] if isinstance(v, list) else leaf(v) for k, v in predictions.items()}
    out = model.compute_loss(batch, p)
    out.total.backward()
    return float(out.total)
for _ in range(2):
    total = once()
times = []
for _ in range(repeats):
    t = time.process_time()
    once()
    times.append(time.process_time() - t)
print(json.dumps({"cpu_ms": 1000 * min(times), "total": total}))
"""


def measure(root: Path, height: int, width: int, repeats: int, overrides: list[str]) -> dict[str, float]:
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env.pop("PYTHONPATH", None)
    out = subprocess.run([sys.executable, "-c", WORKER, str(root), str(height), str(width), str(repeats),
                          json.dumps(overrides)], capture_output=True, text=True, env=env, cwd=root, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"worker for {root} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def describe(root: Path) -> str:
    def git(*a: str) -> str:
        return subprocess.run(["git", "-C", str(root), *a], capture_output=True, text=True, check=False).stdout.strip()

    dirty = git("status", "--porcelain", "--", "selfsup_geo")
    return git("rev-parse", "--short", "HEAD") + (" + uncommitted changes in selfsup_geo" if dirty else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=Path, required=True, help="root of a git worktree with the old implementation")
    parser.add_argument("--new", type=Path, default=REPO, help="root of the new implementation (default: this checkout)")
    parser.add_argument("--sizes", nargs="+", default=["128x416", "160x608"], help="HxW")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds (fresh processes) per size")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per process (the median is kept)")
    parser.add_argument("overrides", nargs="*", help="hydra overrides for both trees (default loss=full)")
    args = parser.parse_args()
    roots = {"old": args.old.resolve(), "new": args.new.resolve()}
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}; "
          f"{time.strftime('%Y-%m-%d %H:%M')}; one thread per process; load average {os.getloadavg()[0]:.1f}")
    for name, root in roots.items():
        print(f"{name}: {root} ({describe(root)})")
    for size in args.sizes:
        height, width = (int(s) for s in size.split("x"))
        runs: dict[str, list[dict[str, float]]] = {name: [] for name in roots}
        for r in range(args.rounds):
            for name in list(roots) if r % 2 == 0 else list(roots)[::-1]:
                runs[name].append(measure(roots[name], height, width, args.repeats, args.overrides))
        old, new = (statistics.median(x["cpu_ms"] for x in runs[name]) for name in ("old", "new"))
        totals = {name: runs[name][0]["total"] for name in roots}
        rel = abs(totals["new"] - totals["old"]) / max(abs(totals["old"]), 1e-30)
        each = {name: ", ".join(f"{x['cpu_ms']:.0f}" for x in runs[name]) for name in roots}
        print(f"{size}: loss alone, CPU ms per call: old {old:.1f} ({each['old']}), new {new:.1f} ({each['new']})"
              f" = {new / old:.2f}x; totals {totals['old']:.6g} / {totals['new']:.6g} (relative difference {rel:.1e})")


if __name__ == "__main__":
    main()
