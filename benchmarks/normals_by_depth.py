"""Where do the normals of a trained depth go wrong: by distance, and at which spatial scale?

    python benchmarks/normals_by_depth.py RUN/checkpoints/last.ckpt [more.ckpt ...] [--images 48] \
        [--out docs/normals_by_depth.csv] [--plot docs/images/normals_by_depth.png] [--labels A B ...] \
        [-- data.height=128 data.width=416]   # overrides of the run's data

For each checkpoint, on the first ``--images`` images of the synthetic test split of the run's own data config
(its size and world, as stored in the checkpoint; ``data.*`` overrides after ``--``), the angular error of the normals computed from the predicted
depth (``normals_from_depth``, exactly as the ablation scores them: depth clamped to the module's range, scored
where the true depth is in range), pooled over pixels:
  - overall, and by true distance: 0-10 m, 10-20 m, 20-80 m (with each bin's share of the scored pixels);
  - after a Gaussian blur of the predicted inverse depth (sigma 1, 2, 4 pixels) before the normals: if the error
    were pixel-scale roughness, a blur of a few pixels would remove most of it;
  - NormalNet's error, where the checkpoint has a NormalNet that its loss trains;
  - the operator on the true depth (its floor: discretisation at depth edges).
The disparity of the stereo pair at the far bin's distances is a pixel or two at 64x208, so a slope there is a
sub-pixel quantity for the photometric term.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import kornia
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from selfsup_geo.checkpoint import load_module
from selfsup_geo.eval.metrics import angular_error_deg
from selfsup_geo.geometry.normals import normals_from_depth

BINS = ((0.0, 10.0), (10.0, 20.0), (20.0, 80.0))
BLURS = (1.0, 2.0, 4.0)


def angles(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Angular errors in degrees at ``mask`` (the evaluation's own): pred, gt (B, 3, H, W), mask (B, H, W)."""
    return angular_error_deg(gt, pred, dim=1)[mask]


def blurred_depth(depth: torch.Tensor, sigma: float) -> torch.Tensor:
    """The depth of a Gaussian-blurred inverse depth (kornia), replicate borders."""
    k = int(6 * sigma) | 1
    return 1.0 / kornia.filters.gaussian_blur2d(1.0 / depth, (k, k), (sigma, sigma), border_type="replicate")


def bin_name(lo: float, hi: float) -> str:
    return f"from depth, true distance {lo:.0f}-{hi:.0f} m"


def errors_of(module, batches) -> dict[str, torch.Tensor]:
    """Pooled angular errors per row name (see the module docstring) over ``batches``."""
    rows: dict[str, list[torch.Tensor]] = {}
    with torch.no_grad():
        for batch in batches:
            pred = module(batch["image"])  # full resolution: depth, and normals where there is a NormalNet
            depth = pred["depth"].float().clamp(module.min_depth, module.max_depth)
            gt_depth = batch["depth_gt"].float()[:, 0]
            valid = (gt_depth > module.min_depth) & (gt_depth < module.max_depth)
            K, gt = batch["K"].float(), batch["normals_gt"].float()
            from_depth = normals_from_depth(depth, K)
            rows.setdefault("from depth", []).append(angles(from_depth, gt, valid))
            for lo, hi in BINS:
                in_bin = valid & (gt_depth >= lo) & (gt_depth < hi)
                rows.setdefault(bin_name(lo, hi), []).append(angles(from_depth, gt, in_bin))
            for sigma in BLURS:
                blurred = normals_from_depth(blurred_depth(depth, sigma), K)
                rows.setdefault(f"from depth, inverse depth blurred sigma {sigma:g} px", []).append(
                    angles(blurred, gt, valid))
            if module.normal_net is not None and module.uses_normals:
                rows.setdefault("NormalNet", []).append(angles(pred["normals"].float(), gt, valid))
            true = normals_from_depth(gt_depth.clamp_min(module.min_depth)[:, None], K)
            rows.setdefault("from the true depth (floor)", []).append(angles(true, gt, valid))
    return {name: torch.cat(parts) for name, parts in rows.items()}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    overrides = argv[argv.index("--") + 1:] if "--" in argv else []
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", nargs="+", type=Path)
    parser.add_argument("--images", type=int, default=48, help="test images scored (from the first)")
    parser.add_argument("--out", type=Path, help="CSV of every row (checkpoint, row, mean, median, share)")
    parser.add_argument("--plot", type=Path, help="PNG: mean error per distance bin and blur, one bar per checkpoint")
    parser.add_argument("--labels", nargs="+", help="names of the checkpoints in the table and plot (default: paths)")
    args = parser.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    if args.labels and len(args.labels) != len(args.checkpoints):
        parser.error(f"--labels gives {len(args.labels)} names for {len(args.checkpoints)} checkpoints")
    torch.set_num_threads(1)
    table = []
    for i, ckpt in enumerate(args.checkpoints):
        if not ckpt.is_file():
            parser.error(f"checkpoint {ckpt} does not exist")
        module, run_cfg = load_module(ckpt)
        module.eval()
        bad = [o for o in overrides if not o.startswith("data.") or "=" not in o]
        if bad:
            parser.error(f"overrides after -- must be data.KEY=VALUE, got {bad}")
        data = OmegaConf.merge(run_cfg.data, {"num_workers": 0, "num_test": args.images},
                               OmegaConf.from_dotlist([o.removeprefix("data.") for o in overrides]))
        dm = instantiate(data)
        dm.setup("test")
        errors = errors_of(module, dm.test_dataloader())
        total = errors["from depth"].numel()
        name = args.labels[i] if args.labels else str(ckpt)
        print(f"\n{name} ({args.images} test images at {data.height}x{data.width})\n")
        print("| normals | mean | median | share of pixels |\n|---|---|---|---|")
        bins = {bin_name(lo, hi) for lo, hi in BINS}
        for row, e in errors.items():
            share = e.numel() / total if row in bins else 1.0
            print(f"| {row} | {e.mean():.1f}° | {e.median():.1f}° | {share:.2f} |")
            table.append({"checkpoint": name, "normals": row, "mean_deg": f"{e.mean():.3f}",
                          "median_deg": f"{e.median():.3f}", "share": f"{share:.3f}"})
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(table[0]))
            writer.writeheader()
            writer.writerows(table)
    if args.plot:
        plot(table, args.plot)
    return 0


def plot(table: list[dict[str, str]], path: Path) -> None:
    """Grouped bars: for each row of the table (distance bins, blurs, ...), one bar per checkpoint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["checkpoint"] for r in table))
    rows = list(dict.fromkeys(r["normals"] for r in table))
    value = {(r["checkpoint"], r["normals"]): float(r["mean_deg"]) for r in table}
    fig, ax = plt.subplots(figsize=(min(14.0, max(8.0, 0.3 * len(rows) * len(names))), 5.0))
    width = 0.8 / len(names)
    for j, name in enumerate(names):
        xs = [i + (j - (len(names) - 1) / 2) * width for i in range(len(rows))]
        ax.bar(xs, [value.get((name, row), float("nan")) for row in rows], width, label=name)
    ax.set_xticks(range(len(rows)), [row.removeprefix("from depth, ") for row in rows], rotation=25, ha="right",
                  fontsize=8)
    ax.set_ylabel("mean angular error (deg)")
    ax.set_title("normals: from the predicted depth, by true distance and after a blur; NormalNet")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
