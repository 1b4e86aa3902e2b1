"""What the synthetic test split gives away without looking at the image: the layout priors.

    python benchmarks/layout_priors.py --size 64x208 --train 600 --test 200 --out docs/layout_priors_64x208.csv

A street seen from a car has a strong layout: road below, facades at the sides, sky above. A net that outputs the
same map for every image can exploit it, so a learned depth or normal net is only informative where it beats
these image-blind predictors, scored exactly as the ablation scores the nets (per image, then averaged; metric
depth capped at 80 m, no median scaling):

- ``location prior``: per pixel, the mean true normal (renormalised) and the median true depth of the first
  ``--train`` training samples (the training split: what a net could learn from it without the image);
- constant normals: fronto-parallel (0, 0, -1) and the road's (0, -1, 0);
- ``normals from the true depth``: the floor of the normals-from-depth operator itself (finite differences at
  this resolution, depth discontinuities).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import torch

from selfsup_geo.data import SyntheticStreetDataset
from selfsup_geo.data.cache_admin import default_cache_root
from selfsup_geo.eval.metrics import compute_depth_metrics, compute_normal_metrics
from selfsup_geo.geometry import normals_from_depth

MIN_DEPTH, MAX_DEPTH = 1e-3, 80.0


def location_priors(train: SyntheticStreetDataset, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(3, H, W) mean true normal per pixel (unit) and (1, H, W) median true depth per pixel over ``n`` samples."""
    normal_sum, depths = None, []
    for i in range(n):
        s = train[i]
        valid = ((s["depth_gt"] > MIN_DEPTH) & (s["depth_gt"] < MAX_DEPTH)).float()
        normal_sum = s["normals_gt"] * valid if normal_sum is None else normal_sum + s["normals_gt"] * valid
        depths.append(torch.where(valid.bool(), s["depth_gt"], torch.nan))
    normals = normal_sum / normal_sum.norm(dim=0, keepdim=True).clamp_min(1e-6)
    depth = torch.stack(depths).nanmedian(0).values
    return normals, torch.nan_to_num(depth, nan=MAX_DEPTH).clamp(MIN_DEPTH, MAX_DEPTH)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", default="64x208", help="HxW, as the run being compared")
    parser.add_argument("--train", type=int, default=600, help="training samples the location prior is made of")
    parser.add_argument("--test", type=int, default=200, help="test samples scored (the ablation's num_test)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, help="CSV of the table")
    args = parser.parse_args()
    torch.set_num_threads(1)
    H, W = (int(x) for x in args.size.lower().split("x"))
    cache = default_cache_root()
    train = SyntheticStreetDataset("train", max(args.train, 1), H, W, seed=args.seed, cache_dir=cache)
    test = SyntheticStreetDataset("test", args.test, H, W, seed=args.seed, cache_dir=cache)
    prior_normals, prior_depth = location_priors(train, args.train)
    sums: dict[str, dict[str, float]] = {}
    scored = 0
    for i in range(args.test):
        s = test[i]
        gt, normals_gt = s["depth_gt"], s["normals_gt"]
        valid = (gt > MIN_DEPTH) & (gt < MAX_DEPTH)
        if not valid.any():
            continue
        rows = {
            "location prior (no image)": (prior_depth, prior_normals),
            "fronto-parallel normals (0, 0, -1)": (None, torch.tensor([0.0, 0.0, -1.0]).view(3, 1, 1).expand_as(normals_gt)),
            "road normals (0, -1, 0)": (None, torch.tensor([0.0, -1.0, 0.0]).view(3, 1, 1).expand_as(normals_gt)),
            "normals from the true depth": (None, normals_from_depth(gt[None].clamp_min(MIN_DEPTH), s["K"][None])[0]),
        }
        for name, (depth, normals) in rows.items():
            row = sums.setdefault(name, {})
            metrics = {f"normals_{k}": v for k, v in compute_normal_metrics(normals_gt, normals, valid[0]).items()}
            if depth is not None:
                metrics.update(compute_depth_metrics(gt[valid], depth[valid]))
            for k, v in metrics.items():
                row[k] = row.get(k, 0.0) + float(v)
        scored += 1
    sums = {name: {k: v / max(scored, 1) for k, v in row.items()} for name, row in sums.items()}
    keys = ["abs_rel", "rmse", "a1", "normals_mean", "normals_median", "normals_a30"]
    print(f"{args.size}, location prior from {args.train} training samples, {args.test} test samples\n")
    print("| predictor | " + " | ".join(keys) + " |\n" + "|---" * (len(keys) + 1) + "|")
    for name, row in sums.items():
        print(f"| {name} | " + " | ".join(f"{row[k]:.3f}" if k in row else "—" for k in keys) + " |")
    if args.out:
        with open(args.out, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["predictor", *keys])
            for name, row in sums.items():
                writer.writerow([name, *(row.get(k, "") for k in keys)])


if __name__ == "__main__":
    main()
