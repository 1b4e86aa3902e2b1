"""The images on which one ablation row loses most against another, and what is in them.

    python benchmarks/worst_images.py RESCORE_OUT --reference baseline --row fronto_alt [--count 4] [--seed 1]
        [--plot worst.png]

``python -m selfsup_geo.benchmark rescore`` writes every run's per-image metrics (``<out>/<row>/seed_<k>/
per_image.csv``). A mean can be carried by a few images; this lists the ``--count`` images whose abs_rel grows
most from the reference to the row (averaged over the seeds both have), with what they hold from the world's
ground truth: the share of low-texture, fronto-parallel and near pixels, the true median depth, and for each run
of ``--seed`` the share of pixels predicted more than twice too far. ``--plot`` draws each image, its true depth
and both runs' depths. The runs' checkpoints are read from the ``checkpoint`` their ``test_metrics.json`` names.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from selfsup_geo.benchmark.rescore import load_for_scoring, read_per_image
from selfsup_geo.eval.regions import region_masks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="the --out of a rescore")
    parser.add_argument("--reference", required=True)
    parser.add_argument("--row", required=True)
    parser.add_argument("--count", type=int, default=4)
    parser.add_argument("--seed", type=int, help="the seed whose runs are shown (default: the first both have)")
    parser.add_argument("--plot", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = sorted({int(d.name[5:]) for d in (args.out / args.row).glob("seed_*")}
                   & {int(d.name[5:]) for d in (args.out / args.reference).glob("seed_*")})
    if not seeds:
        parser.error(f"{args.out}: no seed that both {args.row!r} and {args.reference!r} have")
    diffs = None
    for seed in seeds:
        ref = read_per_image(args.out / args.reference / f"seed_{seed}" / "per_image.csv")
        row = read_per_image(args.out / args.row / f"seed_{seed}" / "per_image.csv")
        d = [(a - b) / len(seeds) for a, b in zip(row, ref)]
        diffs = d if diffs is None else [x + y for x, y in zip(diffs, d)]
    worst = sorted(range(len(diffs)), key=lambda i: diffs[i], reverse=True)[:args.count]
    seed = args.seed if args.seed is not None else seeds[0]
    runs = {}
    for name in (args.reference, args.row):
        metrics = json.loads((args.out / name / f"seed_{seed}" / "test_metrics.json").read_text())
        runs[name], cfg = load_for_scoring(Path(metrics["checkpoint"]))
    from hydra.utils import instantiate

    data = cfg.data.copy()
    data.num_test, data.num_workers = len(diffs), 0
    dataset = instantiate(data).test_set
    print(f"the {args.count} test images on which {args.row} loses most against {args.reference} (mean over seeds "
          f"{seeds}); runs of seed {seed}")
    shown = []
    for i in worst:
        sample = dataset[i]
        batch = {k: v.unsqueeze(0) for k, v in sample.items() if torch.is_tensor(v)}
        gt = batch["depth_gt"].float()
        valid = (gt > 0.1) & (gt < 80.0)
        masks = region_masks(batch["image"], batch["normals_gt"], valid, depth_gt=gt)
        n = valid.sum()
        line = (f"image {i}: Δ abs_rel {diffs[i]:+.3f}; low texture {float(masks['low_texture'].sum() / n):.2f}, "
                f"fronto-parallel {float(masks['fronto'].sum() / n):.2f}, near {float(masks['near'].sum() / n):.2f}, "
                f"true median depth {float(gt[valid].median()):.1f} m")
        depths = {}
        with torch.no_grad():
            for name, module in runs.items():
                depth = module._full_resolution(batch["image"], None)["depth"].float()  # self(image): frame t only
                depths[name] = depth.clamp(module.min_depth, module.max_depth)
                too_far = (depths[name] > 2 * gt)[valid].float().mean()
                line += f"; {name}: {float(too_far):.2f} of pixels > 2x too far"
        print(line)
        shown.append((i, batch["image"][0], gt[0, 0], {k: v[0, 0] for k, v in depths.items()}))
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(len(shown), 4, figsize=(13, 1.9 * len(shown)), squeeze=False)
        for row_axes, (i, image, gt, depths) in zip(axes, shown):
            row_axes[0].imshow(image.permute(1, 2, 0).clamp(0, 1))
            row_axes[0].set_title(f"test image {i}", fontsize=9)
            panels = [("true depth (black: sky)", torch.where(gt > 0, gt, torch.full_like(gt, 1e3))), *depths.items()]
            for ax, (title, depth) in zip(row_axes[1:], panels):
                ax.imshow(depth, cmap="magma_r", vmin=0, vmax=40)
                ax.set_title(title if title.startswith("true") else f"{title}, seed {seed}", fontsize=9)
        for ax in axes.flat:
            ax.axis("off")
        fig.suptitle("depth 0-40 m (light: near, black: 40 m and beyond)", fontsize=9)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=70)
        plt.close(fig)


if __name__ == "__main__":
    main()
