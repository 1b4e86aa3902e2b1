"""Which way a trained depth is wrong, by region: the median of log(D / D_gt) over the test split's pixels.

    python benchmarks/depth_bias.py RUN_OR_CKPT [RUN_OR_CKPT ...] [--size 64x208] [--images 48] [--csv out.csv]

abs_rel says how far a depth is off, not in which direction. A prior that the depth can lower by moving surfaces
away (an inverse-depth smoothness or L_DN, both in inverse-depth units) shows as a positive median log ratio
where the photometric term is weak; docs/losses.md, "A prior that cannot push the surfaces away". For every
checkpoint (or run directory: its ``checkpoints/last.ckpt``) this prints the median of ``log(D / D_gt)`` over the
valid pixels (metric depth, capped as the evaluation caps it) of the first ``--images`` images of the synthetic
test split, overall and within the regions of ``selfsup_geo.eval.regions`` (low-texture / textured, tilted /
fronto-parallel, near / far). Positive: too far. Beside it, abs_rel as evaluated (metric) and after scaling each
image's depth by ``median(D_gt) / median(D)`` (the monocular protocol's median scaling): abs_rel is asymmetric
(``|e^r - 1|`` for a log ratio ``r``: too far costs more than too near by as much), so a change of the overall bias
alone moves it; the median-scaled figure is what is left without the bias. ``--csv`` writes one row per checkpoint.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import torch

from selfsup_geo.checkpoint import load_module
from selfsup_geo.data import SyntheticDataModule
from selfsup_geo.eval.depth_protocol import DepthEvaluator
from selfsup_geo.eval.regions import region_masks

REGIONS = ("all", "low_texture", "textured", "low_texture_tilted", "tilted", "fronto", "near", "far")
ABS_REL = ("abs_rel", "abs_rel_median_scaled")


def checkpoint_of(path: Path) -> Path:
    return path / "checkpoints" / "last.ckpt" if path.is_dir() else path


def log_ratios(module, datamodule: SyntheticDataModule, images: int) -> dict[str, torch.Tensor]:
    """Per region, the log(D / D_gt) of every valid pixel of the first ``images`` test images; and per image its
    abs_rel, metric and median-scaled (keys of :data:`ABS_REL`)."""
    module.eval()
    found: dict[str, list[torch.Tensor]] = {k: [] for k in (*REGIONS, *ABS_REL)}
    # the evaluation's own protocol (no crop), metric and with per-image median scaling
    evaluators = {key: DepthEvaluator(module.min_depth, module.max_depth, crop=None, median_scaling=scaled)
                  for key, scaled in zip(ABS_REL, (False, True))}
    seen = 0
    with torch.no_grad():
        for batch in datamodule.test_dataloader():
            if seen >= images:
                break
            pred = module._full_resolution(batch["image"], module.predict_geometry(batch))
            depth = pred["depth"].float().clamp(module.min_depth, module.max_depth)
            gt = batch["depth_gt"].float()
            valid = (gt > module.min_depth) & (gt < module.max_depth)
            masks = {"all": valid, **region_masks(batch["image"], batch["normals_gt"], valid, depth_gt=gt)}
            ratio = torch.log(depth / gt.clamp_min(1e-6))
            for k in REGIONS:
                found[k].append(ratio[masks[k]])
            for b in range(gt.shape[0]):
                for key, evaluator in evaluators.items():
                    metrics = evaluator.add(gt[b, 0], depth[b, 0])
                    if metrics is not None:
                        found[key].append(torch.tensor([metrics["abs_rel"]]))
            seen += batch["image"].shape[0]
    return {k: torch.cat(v) for k, v in found.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="checkpoints or run directories")
    parser.add_argument("--size", default="64x208", help="HxW of the test images (the runs' training size)")
    parser.add_argument("--images", type=int, default=48)
    parser.add_argument("--num-test", type=int, default=200, help="size of the test split the images come from")
    parser.add_argument("--csv", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    height, width = (int(x) for x in args.size.split("x"))
    datamodule = SyntheticDataModule(height=height, width=width, batch_size=8, num_workers=0,
                                     num_test=args.num_test, cache_dir=None)
    datamodule.setup("test")
    rows = []
    print(f"median log(D / D_gt) over the first {args.images} test images at {height}x{width} (positive: too far)")
    print("run".ljust(60) + "".join(f"{k:>19}" for k in (*REGIONS, *ABS_REL)))
    for run in args.runs:
        module, _ = load_module(checkpoint_of(run))
        ratios = log_ratios(module, datamodule, args.images)
        row = {"run": str(run), **{k: float(ratios[k].median()) if ratios[k].numel() else float("nan") for k in REGIONS},
               **{k: float(ratios[k].mean()) for k in ABS_REL}}
        rows.append(row)
        print(str(run)[-60:].ljust(60) + "".join(f"{row[k]:+19.4f}" for k in REGIONS)
              + "".join(f"{row[k]:19.4f}" for k in ABS_REL))
    if args.csv:
        with args.csv.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["run", *REGIONS, *ABS_REL])
            writer.writeheader()
            writer.writerows(rows)


if __name__ == "__main__":
    main()
