"""Where a training step's time goes: waiting for data, forward, loss, backward + optimiser step.

    python benchmarks/bench_step.py [--steps 15] [--warmup 3] [--sizes 128x416 160x608] [hydra overrides ...]

For each input size it runs the trainer's composed config (default: synthetic data with 2 workers, small nets,
loss=full with its 4-level pyramid) in a plain loop and prints the median seconds of each phase, samples/s and
the process's peak resident memory. Interleaved with those steps, on the same batches, it times the baseline:
the nets' forward + backward alone (a trivial loss, the mean of their outputs) with the same optimiser, so
``step / nets-only`` says what the loss toolkit costs on top of the nets, in the same run.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time

import torch
from hydra.utils import instantiate

from selfsup_geo.config import compose


def nets_only_loss(predictions) -> torch.Tensor:
    return sum(x.mean() for v in predictions.values() for x in (v if isinstance(v, list) else [v]))


def bench_size(height: int, width: int, steps: int, warmup: int, overrides: list[str]) -> dict[str, float]:
    cfg = compose(["paths.output_dir=/tmp/bench_step", f"data.height={height}", f"data.width={width}", *overrides])
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))
    optimizer = model.configure_optimizers()
    optimizer = optimizer["optimizer"] if isinstance(optimizer, dict) else optimizer
    batches = iter(datamodule.train_dataloader())
    phases: dict[str, list[float]] = {"data": [], "forward": [], "loss": [], "backward": [], "nets_only": []}
    for i in range(warmup + steps):
        t0 = time.perf_counter()
        batch = next(batches)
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
        if i >= warmup:
            for name, dt in zip(phases, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)):
                phases[name].append(dt)
    result = {k: statistics.median(v) for k, v in phases.items()}
    result["batch_size"] = cfg.data.batch_size
    result["workers"] = cfg.data.num_workers
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=15)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--sizes", nargs="+", default=["128x416", "160x608"])
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    print(f"torch threads {torch.get_num_threads()}, {args.steps} steps after {args.warmup} warm-up, "
          f"overrides: {args.overrides or 'none'}")
    for size in args.sizes:
        height, width = (int(x) for x in size.split("x"))
        r = bench_size(height, width, args.steps, args.warmup, args.overrides)
        step = r["data"] + r["forward"] + r["loss"] + r["backward"]
        peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"\n{height}x{width}, batch {r['batch_size']}, {r['workers']} data workers "
              f"(peak RSS of the process so far: {peak_mib:.0f} MiB)")
        for name in ("data", "forward", "loss", "backward"):
            print(f"  {name:9s} {r[name]:7.3f} s  ({r[name] / step:5.1%})")
        print(f"  step      {step:7.3f} s  ({r['batch_size'] / step:.2f} samples/s)")
        print(f"  nets only {r['nets_only']:7.3f} s  (forward + backward + Adam, trivial loss)")
        print(f"  step / nets-only = {step / r['nets_only']:.2f}; loss share of the step = {r['loss'] / step:.1%}")


if __name__ == "__main__":
    main()
