"""Where a training step's time goes: data, forward, loss, backward + optimiser step.

    python benchmarks/bench_step.py [--steps 15] [--warmup 3] [--sizes 128x416 160x608] [--threads 1 2]
                                    [--malloc keep|default] [overrides ...]

For each input size it builds the trainer's composed config (default: synthetic data with 2 workers, small nets,
loss=full with its 4-level pyramid) and first draws all the batches from the data loader, timing each: that is
the data cost, measured alone. The compute is then timed on those batches in a plain loop, with nothing else
running: the data workers of a live run render while the step computes, and on a 2-core machine they would
take CPU from whichever phase they overlap (an earlier version of this script measured that way, and charged
the renderer's CPU time to the full step but not to its baseline). Interleaved with the steps, on the same
batches, it times two baselines:

- nets only: the nets' forward + backward alone (a trivial loss, the mean of their outputs) with the same
  optimiser, so ``step / nets-only`` says what the loss toolkit costs on top of the nets;
- loss alone: the loss's forward + backward on the step's predictions, detached (so no gradient goes on into
  the nets), which is the loss and its warps' own share of a step.

It prints medians, samples/s and the process's peak resident memory. ``--threads`` times the compute at each torch
thread count in turn (the loss's many small elementwise operators gain less from a second thread than the nets'
convolutions do, so the loss's share depends on it). ``--malloc keep`` (default) sets glibc's malloc as training
does (``keep_freed_memory: true``, selfsup_geo/allocator.py); ``default`` leaves glibc's page-faulting defaults.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time

import torch
from hydra.utils import instantiate

from selfsup_geo.allocator import keep_freed_memory
from selfsup_geo.config import compose
from selfsup_geo.data import finish_images


def nets_only_loss(predictions) -> torch.Tensor:
    return sum(x.mean() for v in predictions.values() for x in (v if isinstance(v, list) else [v]))


def detached(predictions):
    """The predictions as new leaves that require grad (float tensors; others as they are): the loss's backward
    stops at them."""
    def leaf(x):
        return x.detach().requires_grad_() if torch.is_tensor(x) and x.is_floating_point() else x
    return {k: [leaf(x) for x in v] if isinstance(v, list) else leaf(v) for k, v in predictions.items()}


def bench_size(height: int, width: int, steps: int, warmup: int, overrides: list[str]) -> dict[str, float]:
    cfg = compose(["paths.output_dir=/tmp/bench_step", "loss=full", f"data.height={height}", f"data.width={width}", *overrides])
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))
    optimizer = model.configure_optimizers()
    optimizer = optimizer["optimizer"] if isinstance(optimizer, dict) else optimizer
    loader, batches, data_times = iter(datamodule.train_dataloader()), [], []
    for _ in range(warmup + steps):
        t0 = time.perf_counter()
        batches.append(finish_images(next(loader)))  # as the module does after the transfer
        data_times.append(time.perf_counter() - t0)
    del loader  # stops the workers: nothing else runs while the compute is timed
    phases: dict[str, list[float]] = {"forward": [], "loss": [], "backward": [], "nets_only": [], "loss_alone": []}
    for i, batch in enumerate(batches):
        t1 = time.perf_counter()
        predictions = model.predict_geometry(batch)
        t2 = time.perf_counter()
        out = model.compute_loss(batch, predictions)
        t3 = time.perf_counter()
        optimizer.zero_grad()
        out.total.backward()
        optimizer.step()
        t4 = time.perf_counter()
        optimizer.zero_grad()
        nets_only_loss(model.predict_geometry(batch)).backward()
        optimizer.step()
        t5 = time.perf_counter()
        with torch.no_grad():
            leaves = detached(model.predict_geometry(batch))
        t6 = time.perf_counter()
        model.compute_loss(batch, leaves).total.backward()
        t7 = time.perf_counter()
        if i >= warmup:
            for name, dt in zip(phases, (t2 - t1, t3 - t2, t4 - t3, t5 - t4, t7 - t6)):
                phases[name].append(dt)
    result = {k: statistics.median(v) for k, v in phases.items()}
    result["data"] = statistics.median(data_times[warmup:])
    result["batch_size"] = cfg.data.batch_size
    result["workers"] = cfg.data.num_workers
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=15)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--sizes", nargs="+", default=["128x416", "160x608"])
    parser.add_argument("--threads", nargs="+", type=int, default=[torch.get_num_threads()],
                        help="torch thread counts to time the compute at, each in turn (default: torch's own)")
    parser.add_argument("--malloc", choices=["keep", "default"], default="keep",
                        help="keep: glibc keeps freed memory, as training sets it (selfsup_geo/allocator.py); "
                             "default: glibc's own thresholds")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    kept = args.malloc == "keep" and keep_freed_memory()
    print(f"torch threads {args.threads}, {args.steps} steps after {args.warmup} warm-up, "
          f"malloc: {'freed memory kept' if kept else 'defaults'}, overrides: {args.overrides or 'none'}")
    for size in args.sizes:
        for threads in args.threads:
            torch.set_num_threads(threads)
            report(size, threads, bench_size(*(int(x) for x in size.split("x")), args.steps, args.warmup,
                                             args.overrides))


def report(size: str, threads: int, r: dict[str, float]) -> None:
    """Prints one size and thread count's phases, the baselines and the two ratios of the loss."""
    step = r["forward"] + r["loss"] + r["backward"]
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\n{size}, batch {r['batch_size']}, {r['workers']} data workers, {threads} torch threads "
          f"(peak RSS of the process so far: {peak_mib:.0f} MiB)")
    print(f"  data      {r['data']:7.3f} s  per batch from the loader, measured alone")
    for name in ("forward", "loss", "backward"):
        print(f"  {name:9s} {r[name]:7.3f} s  ({r[name] / step:5.1%} of the step)")
    print(f"  step      {step:7.3f} s  ({r['batch_size'] / step:.2f} samples/s, compute only)")
    print(f"  nets only {r['nets_only']:7.3f} s  (forward + backward + Adam, trivial loss)")
    print(f"  loss alone {r['loss_alone']:6.3f} s  (loss forward + backward on detached predictions)")
    print(f"  step / nets-only = {step / r['nets_only']:.2f}; (step - nets-only) / step = "
          f"{1 - r['nets_only'] / step:.1%}; loss alone / step = {r['loss_alone'] / step:.1%}")


if __name__ == "__main__":
    main()
