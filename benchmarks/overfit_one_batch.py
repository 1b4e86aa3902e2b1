"""Can a loss config move the depth at all? Overfit one synthetic batch and print the photometric error and abs_rel.

    python benchmarks/overfit_one_batch.py [--steps 150] [--every 50] [hydra overrides ...]
    python benchmarks/overfit_one_batch.py -- loss.terms.normal_direction.detach_target=true

One training batch (2 samples at 64x192, the trainer's config otherwise: small nets, loss=full, Adam 1e-3, no
schedule, seed 0, one thread) is trained on for ``--steps`` steps; every ``--every`` steps the unweighted
photometric term and the depth's abs_rel on that same batch are printed. A prior that outweighs the photometric
term shows as an abs_rel that does not fall (or rises) while the photometric error falls a little; the
photometric term alone takes abs_rel from about 1.2 to under 0.4 here. It is the cheapest check of a weighting
(about a minute of one core per 50 steps of loss=full).
"""

from __future__ import annotations

import argparse

import torch
from hydra.utils import instantiate

from selfsup_geo.config import compose
from selfsup_geo.data import finish_images

TINY = ["paths.output_dir=/tmp/overfit_one_batch", "data.height=64", "data.width=192", "data.batch_size=2",
        "data.num_train=8", "data.num_val=2", "data.num_test=2", "data.num_workers=0", "data.cache_dir=null"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=150)
    parser.add_argument("--every", type=int, default=50)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides (after --), e.g. loss=baseline")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = compose(["debug=overfit", "model/scheduler=none", "loss=full", "seed=0", *TINY, *args.overrides])
    torch.manual_seed(0)
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    batch = finish_images(next(iter(datamodule.train_dataloader())))
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))

    def evaluate() -> tuple[float, float]:
        model.eval()
        with torch.no_grad():
            out = model.compute_loss(batch, model.predict_geometry(batch))
            metrics = model.geometry_metrics(batch)
        model.train()
        return out.raw["photometric"].item(), metrics["abs_rel"]

    print(f"overrides: {args.overrides or 'none'}")
    print("step  photometric  abs_rel")
    photometric, abs_rel = evaluate()
    print(f"{0:4d}  {photometric:11.4f}  {abs_rel:7.4f}")
    optimizer = model.configure_optimizers()
    for step in range(1, args.steps + 1):
        optimizer.zero_grad()
        model.compute_loss(batch, model.predict_geometry(batch)).total.backward()
        optimizer.step()
        if step % args.every == 0 or step == args.steps:
            photometric, abs_rel = evaluate()
            print(f"{step:4d}  {photometric:11.4f}  {abs_rel:7.4f}", flush=True)


if __name__ == "__main__":
    main()
