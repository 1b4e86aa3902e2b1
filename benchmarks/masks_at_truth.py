"""What the photometric refinements' masks remove when depth and pose are exact.

    python benchmarks/masks_at_truth.py --size 64x208 --samples 40 --moving-cars 0.5

On the synthetic test split, with the true depth and the true poses, the photometric error of a pixel is ~0 where
the rigid warp is right and large where it is not (occluded in the source, or on a car that moved). For each mask
this prints the share of pixels it removes and the mean error of the removed and of the kept pixels (L1 in [0, 1]
per channel, sensor noise off), and for the temporal view how much of the moving and of the static pixels it
removes: a good mask removes the pixels with large error and little else.
"""

from __future__ import annotations

import argparse

import torch

from selfsup_geo.data import SyntheticStreetDataset
from selfsup_geo.data.cache_admin import default_cache_root
from selfsup_geo.losses import PhotometricLoss


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", default="64x208")
    parser.add_argument("--samples", type=int, default=40)
    parser.add_argument("--moving-cars", type=float, default=0.5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    H, W = (int(x) for x in args.size.lower().split("x"))
    cache = default_cache_root()
    data = SyntheticStreetDataset("test", args.samples, H, W, seed=0, sensor_effects=False, cache_dir=cache,
                                  moving_cars=args.moving_cars)
    cases = {  # name: (term without the mask, term with it, view index)
        "occlusion_mask (stereo)": (PhotometricLoss(temporal=False), PhotometricLoss(temporal=False,
                                                                                      occlusion_mask=True), 0),
        "automask (stereo)": (PhotometricLoss(temporal=False), PhotometricLoss(temporal=False, automask=True), 0),
        "automask (temporal)": (PhotometricLoss(stereo=False), PhotometricLoss(stereo=False, automask=True), 0),
    }
    stats = {name: dict.fromkeys(("valid", "removed", "err_removed", "err_kept", "moving", "moving_removed"), 0.0)
             for name in cases}
    for i in range(len(data)):
        s = {k: v[None] for k, v in data[i].items()}
        depth = torch.where(s["depth_gt"] > 0, s["depth_gt"], torch.full_like(s["depth_gt"], 1e4))  # sky: far
        inputs = {"image": s["image"], "inv_depth": 1.0 / depth - 1e-4, "K": s["K"], "image_stereo": s["image_stereo"],
                  "T_stereo": s["T_stereo"], "image_prev": s["image_prev"], "T_t_to_prev": s["pose_gt"]}
        moving = s.get("moving_mask", torch.zeros_like(s["depth_gt"], dtype=torch.bool)).bool()
        for name, (plain, masked, view) in cases.items():
            needs = plain.needs()
            base = plain.select(**{k: v for k, v in inputs.items() if k in needs})
            kept = masked.select(**{k: v for k, v in inputs.items() if k in needs}).masks[view]
            valid, error = base.masks[view], base.errors[view]
            removed = valid & ~kept
            st = stats[name]
            st["valid"] += float(valid.sum())
            st["removed"] += float(removed.sum())
            st["err_removed"] += float(error[removed].sum())
            st["err_kept"] += float(error[kept].sum())
            st["moving"] += float((valid & moving).sum())
            st["moving_removed"] += float((removed & moving).sum())
    print(f"{args.size}, {len(data)} test samples, moving_cars={args.moving_cars}, true depth and poses\n")
    print("| mask | removed share | mean error removed | mean error kept | moving pixels removed | static removed |")
    print("|---|---|---|---|---|---|")
    for name, st in stats.items():
        kept = st["valid"] - st["removed"]
        static = st["valid"] - st["moving"]
        print(f"| {name} | {st['removed'] / st['valid']:.3f} | {st['err_removed'] / max(st['removed'], 1):.4f} | "
              f"{st['err_kept'] / max(kept, 1):.4f} | {st['moving_removed'] / max(st['moving'], 1):.3f} | "
              f"{(st['removed'] - st['moving_removed']) / max(static, 1):.3f} |")


if __name__ == "__main__":
    main()
