"""Where the loss's own time goes: each term's share and each pyramid level's, in CPU time at one thread.

    python benchmarks/loss_breakdown.py [--repeats 7] [--size 128x416] [-- hydra overrides ...]

On one synthetic batch and the untrained nets' predictions, detached (the "loss alone" of bench_step.py: the
loss's forward + backward, the gradient stopping at the predictions), it times, interleaved in rounds:

- the whole loss (every term, every pyramid level), the baseline every ratio is against;
- the loss without each term (leave one out): whole - without = what that term adds, geometry it shares with
  the others (depth, points, the warp to t-1, edge weights: docs/losses.md "Shared geometry") not counted;
- each term alone: what it costs with nothing to share;
- each pyramid level alone (every term at that level's size): the coarse levels' cost is mostly per-operator
  overhead, the same at every size.

CPU time of this process (``time.process_time``) at one torch thread, so that other jobs on a shared machine
slow it less than they would wall time; medians of ``--repeats`` rounds. The figures to read are the ratios.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_step import detached

from selfsup_geo.config import compose
from selfsup_geo.data import finish_images
from selfsup_geo.lightning.pyramid import _batch_at


def loss_without(loss_cfg, drop: str | None = None, keep: str | None = None):
    """The composed loss config's CompositeLoss without term ``drop``, or with term ``keep`` only."""
    spec = OmegaConf.to_container(loss_cfg, resolve=True)
    terms = spec["terms"]
    spec["terms"] = {keep: terms[keep]} if keep else {k: v for k, v in terms.items() if k != drop}
    if not any(t.get("weight", 0) for t in spec["terms"].values()):
        return None  # a loss of zero weights does not build (and costs nothing)
    return instantiate(spec)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--size", default="128x416", help="HxW of the input (default: the CPU default 128x416)")
    parser.add_argument("overrides", nargs="*", help="hydra overrides (default loss=full, small nets, batch 4)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    height, width = (int(x) for x in args.size.split("x"))
    cfg = compose(["paths.output_dir=/tmp/loss_breakdown", "loss=full", "data.num_workers=0",
                   f"data.height={height}", f"data.width={width}", *args.overrides])
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))
    batch = finish_images(next(iter(datamodule.train_dataloader())))
    with torch.no_grad():
        predictions = model.predict_geometry(batch)
    whole = model.loss
    names = list(whole.terms)

    def full_loss(loss) -> Callable[[], None]:
        def run() -> None:
            model.loss = loss
            model.compute_loss(batch, detached(predictions)).total.backward()
        return run

    def one_level(s: int) -> Callable[[], None]:
        level = batch
        for k in range(s + 1):
            level = _batch_at(level, predictions["inv_depth"][k].shape[-2:], full=batch)

        def run() -> None:
            inputs = dict(level)
            inputs.update({k: v[s] if isinstance(v, list) else v for k, v in detached(predictions).items()})
            whole(inputs).total.backward()
        return run

    cases: dict[str, Callable[[], None]] = {"whole loss": full_loss(whole)}
    for name in names:
        without = loss_without(cfg.loss, drop=name)
        if without is not None:
            cases[f"without {name}"] = full_loss(without)
    for name in names:
        alone = loss_without(cfg.loss, keep=name)
        if alone is not None:
            cases[f"{name} alone"] = full_loss(alone)
    levels = len(predictions["inv_depth"])
    for s in range(levels):
        cases[f"level {s} ({'x'.join(map(str, predictions['inv_depth'][s].shape[-2:]))}) alone"] = one_level(s)

    for run in cases.values():  # warm-up: allocator, oneDNN primitives
        run()
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(args.repeats):
        for key, run in cases.items():
            t0 = time.process_time()
            run()
            times[key].append(time.process_time() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    base = med["whole loss"]
    print(f"terms {names}, {height}x{width}, batch "
          f"{batch['image'].shape[0]}, {levels} levels, 1 thread, CPU ms (median of {args.repeats})")
    print(f"{'case':40s} {'CPU ms':>9s} {'/ whole':>8s} {'term adds':>10s}")
    for key, value in med.items():
        adds = ""
        if key.startswith("without "):
            adds = f"{100 * (base - value) / base:9.1f}%"
        print(f"{key:40s} {1e3 * value:9.1f} {value / base:8.2f} {adds:>10s}")
    shared = base - sum(base - med[f"without {n}"] for n in names if f"without {n}" in med)
    print(f"{'in no one term (shared geometry, overhead)':40s} {1e3 * shared:9.1f} {shared / base:8.2f}")


if __name__ == "__main__":
    main()
