"""CPU-time profile of a training step against the nets alone (torch.profiler, one thread).

    python benchmarks/profile_step.py [--runs 4] [--top 15] [hydra overrides ...]

Compares the self-CPU totals of a full step (nets + loss + backward) and of the nets with a trivial loss (the mean
of their outputs) on the same batch, minimum of ``--runs`` profiled runs each, then lists the operators whose CPU
time differs most: what the loss and its warps cost, by kernel. One thread, so that thread scheduling on a shared
machine does not blur it.
"""

from __future__ import annotations

import argparse

import torch
from hydra.utils import instantiate

from selfsup_geo.config import compose
from selfsup_geo.data import finish_images


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--top", type=int, default=15)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = compose(["paths.output_dir=/tmp/profile_step", "loss=full", "data.num_workers=0", *args.overrides])
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))
    batch = finish_images(next(iter(datamodule.train_dataloader())))

    def step(trivial: bool) -> None:
        predictions = model.predict_geometry(batch)
        if trivial:
            loss = sum(x.mean() for v in predictions.values() for x in (v if isinstance(v, list) else [v]))
        else:
            loss = model.compute_loss(batch, predictions).total
        loss.backward()

    def profiled(trivial: bool) -> dict[str, float]:
        """Self-CPU milliseconds per operator of the cheapest of ``--runs`` profiled steps."""
        best: dict[str, float] | None = None
        for _ in range(args.runs):
            with torch.profiler.profile() as prof:
                step(trivial)
            per_op = {e.key: e.self_cpu_time_total / 1e3 for e in prof.key_averages()}
            if best is None or sum(per_op.values()) < sum(best.values()):
                best = per_op
        return best

    for trivial in (False, True):  # warm-up
        step(trivial)
    full, nets = profiled(False), profiled(True)
    total_full, total_nets = sum(full.values()), sum(nets.values())
    print(f"self-CPU per step, one thread, minimum of {args.runs}: full step {total_full:.0f} ms, "
          f"nets only {total_nets:.0f} ms; full / nets-only = {total_full / total_nets:.2f} "
          f"(loss and warps {1 - total_nets / total_full:.1%} of the step's CPU time)")
    print(f"operators that differ most (full minus nets only), top {args.top}:")
    extra = sorted(((full.get(k, 0.0) - nets.get(k, 0.0), k) for k in set(full) | set(nets)), reverse=True)
    for ms, name in extra[:args.top]:
        print(f"  {name:45s} {ms:+8.1f} ms")


if __name__ == "__main__":
    main()
