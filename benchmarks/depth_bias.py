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

import torch
from _test_images import add_arguments, checkpoint_of, scored_batches, test_datamodule

from selfsup_geo.benchmark.rescore import load_for_scoring
from selfsup_geo.eval.depth_protocol import DepthEvaluator

REGIONS = ("all", "low_texture", "textured", "low_texture_tilted", "tilted", "fronto", "near", "far")
ABS_REL = ("abs_rel", "abs_rel_median_scaled")


def log_ratios(module, datamodule, images: int) -> dict[str, torch.Tensor]:
    """Per region, the log(D / D_gt) of every valid pixel of the first ``images`` test images; and per image its
    abs_rel, metric and median-scaled (keys of :data:`ABS_REL`)."""
    module.eval()
    found: dict[str, list[torch.Tensor]] = {k: [] for k in (*REGIONS, *ABS_REL)}
    # the evaluation's own protocol (no crop), metric and with per-image median scaling
    evaluators = {key: DepthEvaluator(module.min_depth, module.max_depth, crop=None, median_scaling=scaled)
                  for key, scaled in zip(ABS_REL, (False, True))}
    for batch, _, depth, _, masks in scored_batches(module, datamodule, images, module.min_depth, module.max_depth):
        gt = batch["depth_gt"].float()
        ratio = torch.log(depth / gt.clamp_min(1e-6))
        for k in REGIONS:
            found[k].append(ratio[masks[k]])
        for b in range(gt.shape[0]):
            for key, evaluator in evaluators.items():
                metrics = evaluator.add(gt[b, 0], depth[b, 0])
                if metrics is not None:
                    found[key].append(torch.tensor([metrics["abs_rel"]]))
    return {k: torch.cat(v) for k, v in found.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser, images=48)
    args = parser.parse_args()
    datamodule, height, width = test_datamodule(args)
    rows = []
    print(f"median log(D / D_gt) over the first {args.images} test images at {height}x{width} (positive: too far)")
    print("run".ljust(60) + "".join(f"{k:>19}" for k in (*REGIONS, *ABS_REL)))
    for run in args.runs:
        module, _ = load_for_scoring(checkpoint_of(run))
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
