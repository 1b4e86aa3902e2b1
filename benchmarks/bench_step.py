"""Where a training step's time goes: waiting for data, forward, loss, backward + optimiser step.

    python benchmarks/bench_step.py [--steps 20] [--warmup 3] [hydra overrides ...]

Runs the trainer's composed config (default: synthetic data with 2 workers, small nets, loss=full) in a plain
loop and prints the median seconds of each phase, so one can see whether training waits on the renderer.
"""

import argparse
import statistics
import time

import torch
from hydra.utils import instantiate

from selfsup_geo.config import compose


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    cfg = compose(["paths.output_dir=/tmp/bench_step", *args.overrides])
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))
    optimizer = model.configure_optimizers()
    optimizer = optimizer["optimizer"] if isinstance(optimizer, dict) else optimizer
    batches = iter(datamodule.train_dataloader())
    phases: dict[str, list[float]] = {"data": [], "forward": [], "loss": [], "backward": []}
    for i in range(args.warmup + args.steps):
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
        if i >= args.warmup:
            for name, dt in zip(phases, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                phases[name].append(dt)
    medians = {k: statistics.median(v) for k, v in phases.items()}
    step = sum(medians.values())
    print(f"{cfg.data.height}x{cfg.data.width} batch {cfg.data.batch_size}, workers {cfg.data.num_workers}, "
          f"torch threads {torch.get_num_threads()}, {args.steps} steps")
    for name, value in medians.items():
        print(f"  {name:9s} {value:7.3f} s  ({value / step:5.1%})")
    print(f"  step      {step:7.3f} s  ({cfg.data.batch_size / step:.2f} samples/s)")


if __name__ == "__main__":
    main()
