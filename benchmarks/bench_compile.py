"""The loss under ``torch.compile`` (``CompositeLoss(compile=True)``, inductor on the CPU) against the eager loss.

    python benchmarks/bench_compile.py [--size 128x416] [--batch 4] [--repeats 10] [--warmup 2] [--warm-cache]
                                       [hydra overrides ...]

The module's 4-level loss (``compute_loss``, default ``loss=full``) on one batch of the synthetic world and the
untrained small nets' predictions, detached, so that its forward + backward stops at them (as "loss alone" in
bench_step.py). It times:

- the first call of the compiled loss, forward + backward: compiling its four graphs (one per pyramid level)
  and their backward, plus the one trial run per level; with a fresh inductor cache unless ``--warm-cache``
  (then inductor's cache, ``TORCHINDUCTOR_CACHE_DIR`` or its default, as an earlier run left it);
- then, interleaved on the same predictions, medians of ``--repeats`` forward + backward after ``--warmup``
  untimed ones: eager with shared geometry (the default), compiled, and eager with sharing off (what the
  compiled graph's own common-subexpression elimination has to recover).

It first checks that the compiled and eager totals and gradients agree.
"""

from __future__ import annotations

import os
import sys
import tempfile

if "--warm-cache" not in sys.argv:  # before torch is imported: compile from scratch, as a first run does
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = tempfile.mkdtemp(prefix="bench_compile_inductor_")

import argparse
import statistics
import time
import warnings
from pathlib import Path

import torch
from hydra.utils import instantiate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_step import detached

from selfsup_geo.config import compose
from selfsup_geo.data import finish_images
from selfsup_geo.geometry.memo import shared_geometry


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", default="128x416")
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--warm-cache", action="store_true", help="reuse inductor's on-disk cache of earlier runs")
    parser.add_argument("--seed", type=int, default=0, help="the nets' initial weights and the batch")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    H, W = (int(x) for x in args.size.split("x"))
    torch.manual_seed(args.seed)
    cfg = compose(["paths.output_dir=/tmp/bench_compile", "loss=full", f"data.height={H}", f"data.width={W}",
                   "data.num_workers=0", f"data.batch_size={args.batch}", *args.overrides])
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    eager_loss, compiled_loss = instantiate(cfg.loss), instantiate(cfg.loss, compile=True)
    model = instantiate(cfg.model, loss=eager_loss)
    batch = finish_images(next(iter(datamodule.train_dataloader())))
    with torch.no_grad():
        predictions = model.predict_geometry(batch)
    levels = [tuple(x.shape[-2:]) for x in predictions["inv_depth"]]
    print(f"{H}x{W}, batch {args.batch}, loss pyramid {', '.join(f'{h}x{w}' for h, w in levels)}, "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads, inductor cache "
          f"{'as found' if args.warm_cache else 'fresh'} ({os.environ.get('TORCHINDUCTOR_CACHE_DIR', 'default')})")

    def run(loss, sharing=True):
        model.loss = loss
        leaves = detached(predictions)
        with shared_geometry(enabled=sharing):
            out = model.compute_loss(batch, leaves)
        out.total.backward()
        grads = [x.grad for v in leaves.values() for x in (v if isinstance(v, list) else [v]) if x.grad is not None]
        return out.total.detach(), grads

    t = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        total_c, grads_c = run(compiled_loss)
    first = time.perf_counter() - t
    for w in caught:
        if "CompositeLoss" in str(w.message):
            print(f"warning: {w.message}")
    if compiled_loss._compile_failed:
        print("compilation failed: the compiled loss ran eagerly; nothing to compare")
        return
    print(f"first compiled call (compile 4 levels' forward + backward, trial runs, the call): {first:.1f} s")
    total_e, grads_e = run(eager_loss)
    rel = [(gc - ge).abs() / ge.abs().max().clamp_min(1e-30) for gc, ge in zip(grads_c, grads_e)]
    off = sum(int((r > 1e-5).sum()) for r in rel)
    print(f"total: compiled {total_c.item():.6f}, eager {total_e.item():.6f} "
          f"(relative difference {abs(total_c - total_e).item() / abs(total_e).item():.1e}); gradients of the "
          f"{len(rel)} prediction tensors: largest difference {max(r.max().item() for r in rel):.1e} of the "
          f"tensor's largest gradient, {off} of {sum(r.numel() for r in rel)} elements off by more than 1e-5 "
          "(a pixel whose warp lands within rounding of the image edge can be valid in one and not the other)")

    fns = {"eager (shared geometry)": lambda: run(eager_loss), "compiled": lambda: run(compiled_loss),
           "eager, sharing off": lambda: run(eager_loss, sharing=False)}
    times = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for i in range(args.warmup + args.repeats):
        for name, fn in fns.items():
            t, c = time.perf_counter(), time.process_time()
            fn()
            if i >= args.warmup:
                times[name].append(time.perf_counter() - t)
                cpu[name].append(time.process_time() - c)
    med = {k: statistics.median(v) for k, v in times.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    base, base_cpu = med["eager (shared geometry)"], med_cpu["eager (shared geometry)"]
    print(f"forward + backward of the {len(levels)}-level loss, medians of {args.repeats} "
          f"after {args.warmup} warm-up, interleaved (wall time; the process's CPU time, which other "
          "processes on the machine do not inflate):")
    for name, m in med.items():
        print(f"  {name:24s} {m * 1e3:8.1f} ms  ({m / base:.2f} x eager)   CPU {med_cpu[name] * 1e3:8.1f} ms  "
              f"({med_cpu[name] / base_cpu:.2f} x eager)   fastest {min(times[name]) * 1e3:8.1f} ms")
    print(f"compiled / eager = {med['compiled'] / base:.2f}; compile time {first:.0f} s = "
          f"{first / max(base - med['compiled'], 1e-9):.0f} calls' saving" if med["compiled"] < base else
          f"compiled / eager = {med['compiled'] / base:.2f} (no saving); compile time {first:.0f} s")


if __name__ == "__main__":
    main()
