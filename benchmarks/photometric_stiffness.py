"""How much does the photometric error see a wrong depth, by region? L1 against the SSIM mix, at the exact geometry.

    python benchmarks/photometric_stiffness.py [--batches 4] [--size 64x208] [--ssim 0 0.85] [--factors 0.9 1.1]

The predictions are the synthetic world's ground truth (as in ``prior_at_truth.py``); then the inverse depth of one
region of the image (low-texture or textured pixels, the region metrics' definition, ``eval.regions``) is
multiplied by a factor (0.9: the region 11% too far) and L_P's per-pixel map at the finest level is compared with
the truth's. Printed per SSIM weight, region and factor: the mean rise of L_P over the region's pixels, and that
rise relative to the region's own error at the truth. A data term whose rise on low-texture pixels is a small
fraction of its rise on textured ones leaves the low-texture depth to the prior; the question is whether the SSIM
mix does so more than L1 (3x3 SSIM's variance terms sit at the constant C2 where the local variance is below it).
Everything else of the loss config (intensity scale, channel sum) is ``photometric_only``'s, the lineage's units.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import torch
from hydra.utils import instantiate
from prior_at_truth import truth_predictions

from selfsup_geo.config import compose
from selfsup_geo.eval.regions import region_masks

REGIONS = ("low_texture", "textured")


def photometric_map(model, batch, depth_gt) -> torch.Tensor:
    """L_P's (B, 1, H, W) map at the finest level for predictions set to ``depth_gt`` (and the true rest)."""
    predictions = truth_predictions(dict(batch, depth_gt=depth_gt), model.loss_scales)
    with torch.no_grad():
        return model.compute_loss(batch, predictions).maps["photometric"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batches", type=int, default=4)
    parser.add_argument("--size", default="64x208", help="HxW (default: the research preset's)")
    parser.add_argument("--ssim", type=float, nargs="+", default=[0.0, 0.85], help="ssim_weight values")
    parser.add_argument("--factors", type=float, nargs="+", default=[0.8, 0.9, 1.1, 1.25],
                        help="multipliers of the region's inverse depth")
    parser.add_argument("--csv", type=Path, help="also write the table here")
    args = parser.parse_args()
    H, W = (int(x) for x in args.size.split("x"))
    rows = []
    for ssim_weight in args.ssim:
        cfg = compose(["paths.output_dir=/tmp/photometric_stiffness", "loss=photometric_only", f"data.height={H}",
                       f"data.width={W}", "data.num_workers=0", "data.prev_ground_truth=true",  # the truth is the prediction
                       f"loss.terms.photometric.ssim_weight={ssim_weight}"])
        datamodule = instantiate(cfg.data)
        datamodule.setup("fit")
        model = instantiate(cfg.model, loss=instantiate(cfg.loss)).eval()
        sums: dict[tuple[str, float], list[float]] = {}
        for i, batch in enumerate(datamodule.val_dataloader()):
            if i == args.batches:
                break
            depth = batch["depth_gt"]
            valid = depth > 0
            masks = region_masks(batch["image"], batch["normals_gt"], valid)
            at_truth = photometric_map(model, batch, depth)
            for region in REGIONS:
                mask = masks[region]
                for factor in args.factors:
                    # inverse depth x factor inside the region: depth / factor (sky, depth 0, stays sky)
                    perturbed = torch.where(mask, depth / factor, depth)
                    rise = photometric_map(model, batch, perturbed) - at_truth
                    acc = sums.setdefault((region, factor), [0.0, 0.0, 0.0])
                    acc[0] += float((rise * mask).sum())
                    acc[1] += float((at_truth * mask).sum())
                    acc[2] += float(mask.sum())
        for (region, factor), (rise, base, n) in sums.items():
            rows.append({"ssim_weight": ssim_weight, "region": region, "factor": factor, "pixels": int(n),
                         "error_at_truth": base / n, "rise": rise / n, "rise_over_error": rise / base})
    print(f"L_P (photometric_only, the lineage's units) at the truth and with one region's inverse depth scaled; "
          f"{args.batches} val batches at {H}x{W}; per pixel of the region, finest level")
    print(f"{'ssim':>5} {'region':12} {'factor':>6} {'pixels':>8} {'at truth':>9} {'rise':>9} {'rise/truth':>10}")
    for r in rows:
        print(f"{r['ssim_weight']:5.2f} {r['region']:12} {r['factor']:6.2f} {r['pixels']:8d} "
              f"{r['error_at_truth']:9.4f} {r['rise']:9.4f} {r['rise_over_error']:10.2f}")
    for ssim_weight in args.ssim:
        for factor in args.factors:
            by = {r["region"]: r["rise"] for r in rows if r["ssim_weight"] == ssim_weight and r["factor"] == factor}
            print(f"ssim {ssim_weight:.2f}, factor {factor:.2f}: low-texture rise / textured rise "
                  f"{by['low_texture'] / by['textured']:.3f}")
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)


if __name__ == "__main__":
    main()
