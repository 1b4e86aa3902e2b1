"""Does depth learn with a given loss? A plain training loop (no Lightning) printing val abs_rel as it goes.

    python benchmarks/loss_balance.py STEPS [hydra overrides ...]
    python benchmarks/loss_balance.py 100 loss=baseline loss.terms.photometric.intensity_scale=1.0

It composes the trainer's config (conf/train.yaml) with the overrides, trains with the module's own
predict_geometry / compute_loss and the configured optimiser, and every 25 steps prints the unweighted terms
and (abs_rel, mean inverse depth, NormalNet mean error, computed-normal mean error) on one validation batch.
The figures of docs/losses.md, "Units", come from it.
"""

import sys
import time

import torch
from hydra.utils import instantiate

from selfsup_geo.config import compose
from selfsup_geo.data import finish_images


def main(steps: int, overrides: list[str]) -> None:
    cfg = compose(["paths.output_dir=/tmp/loss_balance", *overrides])
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))
    optimizer = model.configure_optimizers()
    optimizer = optimizer["optimizer"] if isinstance(optimizer, dict) else optimizer
    val = next(iter(datamodule.val_dataloader()))

    def evaluate():
        model.eval()
        with torch.no_grad():
            m = model.geometry_metrics(val)
            inv = model(val["image"])["inv_depth"].mean().item()
        model.train()
        return (round(m["abs_rel"], 4), round(inv, 4), round(m.get("normals_net_mean", float("nan")), 2),
                round(m["normals_from_depth_mean"], 2))

    print("untrained", evaluate(), flush=True)
    batches, start = iter(datamodule.train_dataloader()), time.time()
    for i in range(steps):
        batch = finish_images(next(batches))
        out = model.compute_loss(batch, model.predict_geometry(batch))
        optimizer.zero_grad()
        out.total.backward()
        optimizer.step()
        if (i + 1) % 25 == 0:
            raw = {k: round(v.item(), 4) for k, v in out.raw.items()}
            print(i + 1, f"{time.time() - start:.0f}s", raw, evaluate(), flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2:])
