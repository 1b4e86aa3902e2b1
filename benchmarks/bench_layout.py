"""The nets' memory layout: a training step with NHWC-strided (channels_last) nets against NCHW ones.

    python benchmarks/bench_layout.py [--sizes 128x416 64x208] [--steps 4] [-- hydra overrides ...]

Two copies of the composed module (default: the main job's, ``model=small`` with ``loss=tuned_full_research``)
with the same weights, one with ``model.channels_last=false`` and one with ``true``, take alternating training
steps (nets forward, the loss, backward, Adam) on the same synthetic batch; each copy has its own optimiser, so
both follow the same trajectory to rounding. Printed per size: the first step's loss in both (they must agree),
CPU time of this process per step for each layout (the fastest of ``--steps`` after one warm-up step: other jobs on
a shared machine only ever add time) and the ratio. Run it with the thread count of interest
(``OMP_NUM_THREADS``); the figures to compare are the ratios.
"""

from __future__ import annotations

import argparse
import time

import torch
from hydra.utils import instantiate

from selfsup_geo.config import compose
from selfsup_geo.data import finish_images


def bench_size(height: int, width: int, steps: int, overrides: list[str]) -> dict[str, float]:
    cfg = compose(["paths.output_dir=/tmp/bench_layout", f"data.height={height}", f"data.width={width}",
                   "data.num_workers=0", "data.cache_dir=null", *overrides])
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    batch = finish_images(next(iter(datamodule.train_dataloader())))
    models = {}
    for channels_last in (False, True):
        torch.manual_seed(0)
        models[channels_last] = instantiate(cfg.model, loss=instantiate(cfg.loss), channels_last=channels_last)
    models[True].load_state_dict(models[False].state_dict())
    optimizers = {}
    for key, model in models.items():
        optimizer = model.configure_optimizers()
        optimizers[key] = optimizer["optimizer"] if isinstance(optimizer, dict) else optimizer

    def step(key: bool) -> float:
        model = models[key]
        out = model.compute_loss(batch, model.predict_geometry(batch))
        optimizers[key].zero_grad()
        out.total.backward()
        optimizers[key].step()
        return float(out.total.detach())

    first = {key: step(key) for key in models}
    times: dict[bool, list[float]] = {key: [] for key in models}
    for i in range(steps):
        for key in (False, True) if i % 2 == 0 else (True, False):
            t = time.process_time()
            step(key)
            times[key].append(time.process_time() - t)
    return {"loss_nchw": first[False], "loss_nhwc": first[True], "nchw": min(times[False]), "nhwc": min(times[True])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=["128x416", "64x208"], help="HxW")
    parser.add_argument("--steps", type=int, default=4, help="timed steps per layout and size")
    parser.add_argument("overrides", nargs="*", help="hydra overrides (default: the main job's config)")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU s per training step (fastest of "
          f"{args.steps}), overrides {args.overrides}")
    print("size      first loss NCHW / NHWC     NCHW step  NHWC step  NHWC / NCHW")
    for size in args.sizes:
        height, width = (int(s) for s in size.split("x"))
        r = bench_size(height, width, args.steps, args.overrides)
        print(f"{size:9s} {r['loss_nchw']:.6f} / {r['loss_nhwc']:.6f}   {r['nchw']:8.3f}   {r['nhwc']:8.3f}   "
              f"{r['nhwc'] / r['nchw']:.3f}")


if __name__ == "__main__":
    main()
