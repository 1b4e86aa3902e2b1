"""How hard does each loss pull away from the truth? Every term evaluated at the synthetic world's exact geometry.

    python benchmarks/prior_at_truth.py [--batches 4] [--size 128x416] [--losses baseline stereo_normal full]
    python benchmarks/prior_at_truth.py --ckpt RUN/checkpoints/last.ckpt ...   # at trained predictions instead
    python benchmarks/prior_at_truth.py --losses full -- loss.terms.photometric.intensity_scale=255 \
        loss.terms.photometric.channel_reduction=mean                          # other units (Hydra overrides)

The predictions are set to the ground truth of validation batches (inverse depth 1/D, normals, pose; sky, which
has no ground truth, at inverse depth 0 and normal (0, 0, -1)), and each loss config's terms are evaluated on the
module's 4-level pyramid exactly as in training. Printed per term: its weighted value and the norm of the gradient
it puts on the inverse depth at the truth. A term that is not minimal at the truth has a gradient there, which
training trades against the photometric term; the ratio to the photometric gradient says how much. Inverse-depth
smoothness penalises every slanted plane (1/D is affine in the pixel on a plane, so its gradient is a non-zero
constant on the road and on facades), while L_DN with the true normals is zero on planes by construction. The
last column splits each term's squared gradient between the sky, the pixels near depth edges, and the rest.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import torch
from hydra.utils import instantiate

from selfsup_geo.checkpoint import load_module
from selfsup_geo.config import compose


def truth_predictions(batch: dict[str, torch.Tensor], levels: int) -> dict[str, list[torch.Tensor] | torch.Tensor]:
    from selfsup_geo.lightning.module import _pyramid

    size = batch["image"].shape[-2:]

    def inverse(depth):
        return torch.where(depth > 0, 1.0 / depth.clamp_min(1e-3) - 1e-4, torch.zeros_like(depth)).clamp_min(0)

    def normals(n):
        return torch.where(n.abs().sum(1, keepdim=True) > 0, n, torch.tensor([0.0, 0.0, -1.0]).view(1, 3, 1, 1))

    inv_depth = inverse(batch["depth_gt"]).requires_grad_(True)  # the leaf; coarser levels are pooled from it
    out = {
        "inv_depth": _pyramid(inv_depth, size, levels),
        "inv_depth_prev": _pyramid(inverse(batch["depth_gt_prev"]), size, levels),
        "normals": _pyramid(normals(batch["normals_gt"]), size, levels, renormalise=True),
        "normals_prev": _pyramid(normals(batch["normals_gt_prev"]), size, levels, renormalise=True),
        "T_t_to_prev": batch["pose_gt"],
    }
    return out


def checkpoint_predictions(module, batch: dict[str, torch.Tensor]) -> dict[str, list[torch.Tensor] | torch.Tensor]:
    """A trained module's predictions, detached, with the finest inverse depth as the leaf of its pyramid."""
    from selfsup_geo.lightning.module import _pyramid

    with torch.no_grad():
        predictions = module.predict_geometry(batch)
    out = {k: [x.detach() for x in v] if isinstance(v, list) else v.detach() for k, v in predictions.items()}
    inv_depth = out["inv_depth"][0].clone().requires_grad_(True)
    out["inv_depth"] = _pyramid(inv_depth, batch["image"].shape[-2:], module.loss_scales)
    return out


def regions(depth_gt: torch.Tensor) -> dict[str, torch.Tensor]:
    """(B, 1, H, W) masks: sky (no ground truth), within 2 px of a depth edge (a jump of more than 5% to a
    4-neighbour), and the rest."""
    padded = torch.nn.functional.pad(depth_gt, (1, 1, 1, 1), mode="replicate")
    neighbours = (padded[..., 1:-1, 2:], padded[..., 1:-1, :-2], padded[..., 2:, 1:-1], padded[..., :-2, 1:-1])
    jump = torch.stack([(n - depth_gt).abs() for n in neighbours]).amax(0) / depth_gt.clamp_min(1e-3)
    near_edge = torch.nn.functional.max_pool2d((jump > 0.05).float(), 5, 1, 2) > 0
    sky = depth_gt <= 0
    return {"sky": sky, "edges": near_edge & ~sky, "rest": ~near_edge & ~sky}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batches", type=int, default=4)
    parser.add_argument("--size", default="128x416")
    parser.add_argument("--losses", nargs="+", default=["baseline", "stereo_normal", "full"])
    parser.add_argument("--ckpt", nargs="+", type=Path,
                        help="instead of the truth: these checkpoints' predictions, with each one's own loss")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of the loss config (after --)")
    args = parser.parse_args()
    H, W = (int(x) for x in args.size.split("x"))
    for run in args.ckpt or args.losses:
        model = None
        if args.ckpt:
            model, _ = load_module(run)
            model.eval()  # BatchNorm statistics stay as trained; the loss is what is measured
        loss_name = run if model is None else f"{model.loss.extra_repr()} from {run}"
        cfg = compose(["paths.output_dir=/tmp/prior_at_truth", f"loss={'full' if model else run}",
                       f"data.height={H}", f"data.width={W}", "data.num_workers=0",
                       "data.prev_ground_truth=true", *args.overrides])  # the truth at t-1 is what it feeds the loss
        datamodule = instantiate(cfg.data)
        datamodule.setup("fit")
        if model is not None and args.overrides:
            model.loss = instantiate(cfg.loss)  # the checkpoint's predictions, this loss
        model = model or instantiate(cfg.model, loss=instantiate(cfg.loss))
        values, grads, shares = defaultdict(float), defaultdict(float), defaultdict(lambda: defaultdict(float))
        for i, batch in enumerate(datamodule.val_dataloader()):
            if i == args.batches:
                break
            predictions = (checkpoint_predictions(model, batch) if args.ckpt
                           else truth_predictions(batch, model.loss_scales))
            out = model.compute_loss(batch, predictions)
            for name, value in out.weighted.items():
                grad = None
                if value.requires_grad:
                    (grad,) = torch.autograd.grad(value, predictions["inv_depth"][0], retain_graph=True,
                                                  allow_unused=True)
                values[name] += float(value.detach()) / args.batches
                grads[name] += (0.0 if grad is None else float(grad.norm())) / args.batches
                if grad is not None and grad.abs().sum() > 0:
                    for region, mask in regions(batch["depth_gt"]).items():
                        shares[name][region] += float((grad.pow(2) * mask).sum() / grad.pow(2).sum()) / args.batches
        photometric = grads.get("photometric", float("nan"))
        print(f"loss={loss_name}, {args.batches} val batches of {cfg.data.batch_size} at {H}x{W}: weighted value at "
              f"{'the predictions' if args.ckpt else 'the truth'}, |d/d inv_depth| there (finest level), its ratio to the photometric one, and where the "
              "squared gradient lies (sky / near depth edges / rest)")
        for name in values:
            where = " / ".join(f"{shares[name][r]:.3f}" for r in ("sky", "edges", "rest")) if name in shares else "-"
            print(f"  {name:22s} {values[name]:10.4f}   {grads[name]:10.4f}   {grads[name] / photometric:6.2f}   {where}")


if __name__ == "__main__":
    main()
