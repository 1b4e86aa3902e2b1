"""How good a normal teacher could a trained depth be: normals from depth at growing support, by region.

    python benchmarks/normal_teachers.py RUN_OR_CKPT [RUN_OR_CKPT ...] [--size 64x208] [--images 48]
        [--radii 0 1 2 4 8] [--csv out.csv]

Every depth-derived teacher of NormalNet (L_N's target, L_DN's tangents) differences the depth between neighbours
one pixel apart. Far away that difference is swamped by the depth's pixel-scale error: on a fronto-parallel
surface at 23 m a 0.1 m error between neighbours tilts the normal by 28 degrees at 64x208. If the error is noise
from pixel to pixel, a teacher with larger support (the normals of the depth after a (2r+1)^2 box filter of its
inverse depth) removes it; if the depth is wrong in slope over whole surfaces, no support does. This tells the two
apart: for every checkpoint (or run directory: its ``checkpoints/last.ckpt``), and for the true depth itself
(``gt``, the floor the stencil sets at surface edges), the mean angular error of the normals from depth at each
radius, overall and by region (tilted / fronto-parallel, near / far, far fronto-parallel), and NormalNet's beside
them. A box filter also mixes neighbouring surfaces, so ``plane_fit`` is the other test: on each true planar
surface (from the ground-truth normals) the normal of the least-squares plane through the predicted points, the best
any surface-aware teacher could make of this depth (errors over the pixels of those surfaces only). ``--csv``
writes one row per checkpoint and source.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import cv2
import numpy as np
import torch
from _test_images import add_arguments, checkpoint_of, test_datamodule
from kornia.filters import box_blur

from selfsup_geo.benchmark.rescore import load_for_scoring
from selfsup_geo.eval.metrics import angular_error_deg
from selfsup_geo.eval.regions import region_masks
from selfsup_geo.geometry import backproject, normals_from_depth

REGIONS = ("all", "tilted", "fronto", "near", "far", "far_fronto", "low_texture")


def smoothed_depth(depth: torch.Tensor, radius: int) -> torch.Tensor:
    """(B, 1, H, W) depth after a (2r+1)^2 box filter of its inverse depth (planes stay planes in 1/D)."""
    if radius == 0:
        return depth
    k = 2 * radius + 1
    return 1.0 / box_blur(1.0 / depth, (k, k), border_type="replicate")


def window_plane_normals(points: torch.Tensor, radius: int) -> torch.Tensor:
    """(B, 3, H, W) normals of the least-squares plane through the points of each (2r+1)^2 window (the smallest
    principal axis of their covariance, facing the camera): the point-cloud normal estimate, unaware of edges."""
    P = points.double()
    k = (2 * radius + 1, 2 * radius + 1)
    mean = box_blur(P, k, border_type="replicate")
    pairs = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]  # E[x_i x_j] - E[x_i] E[x_j], in float64
    m = box_blur(torch.cat([P[:, i:i + 1] * P[:, j:j + 1] for i, j in pairs], 1), k, border_type="replicate")
    cov = torch.empty(*P.shape[:1], *P.shape[2:], 3, 3, dtype=P.dtype)
    for n, (i, j) in enumerate(pairs):
        cov[..., i, j] = cov[..., j, i] = m[:, n] - mean[:, i] * mean[:, j]
    normals = torch.linalg.eigh(cov)[1][..., 0].permute(0, 3, 1, 2)
    flip = (normals * P).sum(1, keepdim=True) > 0
    return torch.where(flip, -normals, normals).to(points.dtype)


def _plane_normal(P: np.ndarray) -> np.ndarray:
    """(3,) unit normal of the least-squares plane through the (N, 3) points ``P`` (their smallest principal axis),
    facing the camera."""
    centred = P - P.mean(0)
    n = np.linalg.eigh(centred.T @ centred)[1][:, 0]
    return -n if n @ P.mean(0) > 0 else n


def true_surfaces(normals_gt: np.ndarray, mask: np.ndarray, min_pixels: int = 40) -> list[np.ndarray]:
    """(H, W) bool masks of the planar surfaces of one image: 4-connected pixels within ``mask`` whose true
    normals agree to 0.05 per component, with at least ``min_pixels`` pixels (curved objects fall apart)."""
    key = np.round(normals_gt.transpose(1, 2, 0) * 20).astype(np.int64)
    key = (key[..., 0] * 64 + key[..., 1]) * 64 + key[..., 2]
    surfaces = []
    for k in np.unique(key[mask]):
        count, labels = cv2.connectedComponents(((key == k) & mask).astype(np.uint8), connectivity=4)
        surfaces += [s for s in (labels == c for c in range(1, count)) if s.sum() >= min_pixels]
    return surfaces


def plane_fit_normals(points: torch.Tensor, normals_gt: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """(3, H, W): on every true planar surface (:func:`true_surfaces`) the normal of the least-squares plane
    through the predicted points there (the smallest principal axis, facing the camera); NaN elsewhere. The best a
    teacher that knows the surfaces could make of this depth: pixel noise averages out, a wrong slope does not."""
    out = torch.full_like(points, float("nan"))
    P_all = points.permute(1, 2, 0).double().numpy()
    for s in true_surfaces(normals_gt.numpy(), valid.numpy()):
        out[:, torch.from_numpy(s)] = torch.from_numpy(_plane_normal(P_all[s])).to(out.dtype)[:, None]
    return out


def segment_plane_normals(points: torch.Tensor, image: torch.Tensor, scale: float, min_pixels: int = 20):
    """(3, H, W): on every segment of the image (Felzenszwalb's graph segmentation, scikit-image, ``scale`` its
    coarseness) the normal of the least-squares plane through the predicted points there; NaN on segments under
    ``min_pixels``. The self-supervised counterpart of :func:`plane_fit_normals`: the image's edges, not the truth,
    say where a surface ends."""
    from skimage.segmentation import felzenszwalb

    labels = felzenszwalb(image.permute(1, 2, 0).double().numpy(), scale=scale, sigma=0.5, min_size=min_pixels)
    out = torch.full_like(points, float("nan"))
    P_all = points.permute(1, 2, 0).double().numpy()
    for k in range(labels.max() + 1):
        s = labels == k
        if s.sum() >= min_pixels:
            out[:, torch.from_numpy(s)] = torch.from_numpy(_plane_normal(P_all[s])).to(out.dtype)[:, None]
    return out


def teacher_errors(depth_of, datamodule, images: int, radii, pca_radii=(), segment_scales=(), min_depth=0.1,
                   max_depth=80.0):
    """{source: {region: mean angular error in degrees}}, sources ``r<radius>`` and ``normals_net``.

    ``depth_of(batch)`` returns ``(depth, normals_or_None)`` at the image's size."""
    sums: dict[str, dict[str, list[float]]] = {}

    def add(source, err, masks):
        entry = sums.setdefault(source, {k: [0.0, 0] for k in REGIONS})
        for k in REGIONS:
            m = masks[k][:, 0] & ~err.isnan()
            entry[k][0] += float(err[m].sum())
            entry[k][1] += int(m.sum())

    seen = 0
    with torch.no_grad():
        for batch in datamodule.test_dataloader():
            if seen >= images:
                break
            depth, normals = depth_of(batch)
            depth = depth.float().clamp(min_depth, max_depth)
            gt = batch["depth_gt"].float()
            valid = (gt > min_depth) & (gt < max_depth)
            masks = {"all": valid, **region_masks(batch["image"], batch["normals_gt"], valid, depth_gt=gt)}
            masks["far_fronto"] = masks["far"] & masks["fronto"]
            K = batch["K"].float()
            for r in radii:
                n = normals_from_depth(smoothed_depth(depth, r), K)
                add(f"r{r}", angular_error_deg(batch["normals_gt"].float(), n, dim=1), masks)
            for r in pca_radii:
                n = window_plane_normals(backproject(depth, K), r)
                add(f"pca_r{r}", angular_error_deg(batch["normals_gt"].float(), n, dim=1), masks)
            for scale in segment_scales:
                n = torch.stack([segment_plane_normals(p, im, scale) for p, im in
                                 zip(backproject(depth, K), batch["image"].float())])
                add(f"segments_{scale:g}", angular_error_deg(batch["normals_gt"].float(), n, dim=1), masks)
            planes = torch.stack([plane_fit_normals(p, n, v[0]) for p, n, v in
                                  zip(backproject(depth, K), batch["normals_gt"].float(), valid)])
            add("plane_fit", angular_error_deg(batch["normals_gt"].float(), planes, dim=1), masks)
            if normals is not None:
                add("normals_net", angular_error_deg(batch["normals_gt"].float(), normals.float(), dim=1), masks)
            seen += batch["image"].shape[0]
    return {s: {k: v[0] / max(v[1], 1) for k, v in e.items()} for s, e in sums.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser, images=48)  # a run may also be 'gt', the true depth
    parser.add_argument("--radii", type=int, nargs="+", default=[0, 1, 2, 4, 8])
    parser.add_argument("--pca-radii", type=int, nargs="*", default=[1, 2, 4],
                        help="window radii of the local plane fit (window_plane_normals)")
    parser.add_argument("--segment-scales", type=float, nargs="*", default=[],
                        help="plane fits over Felzenszwalb segments of the image at these scales (needs scikit-image)")
    parser.add_argument("--plot", type=Path, help="PNG: error against support radius, tilted and fronto-parallel")
    args = parser.parse_args()
    datamodule, height, width = test_datamodule(args)
    rows = []
    print(f"mean angular error (degrees) of normals from depth after a (2r+1)^2 box filter of 1/D, first "
          f"{args.images} test images at {height}x{width}")
    print("run".ljust(48) + "source".rjust(12) + "".join(f"{k:>12}" for k in REGIONS))
    for run in args.runs:
        if run == "gt":
            def depth_of(batch):
                gt = batch["depth_gt"].float()  # no ground truth (sky): as far as the evaluation caps
                return torch.where((gt > 0.1) & (gt < 80.0), gt, torch.full_like(gt, 80.0)), None
        else:
            module, _ = load_for_scoring(checkpoint_of(run))
            module.eval()

            def depth_of(batch, module=module):
                pred = module._full_resolution(batch["image"], module.predict_geometry(batch))
                return pred["depth"], pred.get("normals")
        for source, errors in teacher_errors(depth_of, datamodule, args.images, args.radii, args.pca_radii,
                                                 args.segment_scales).items():
            row = {"run": run, "source": source, **errors}
            rows.append(row)
            print(run[-48:].ljust(48) + source.rjust(12) + "".join(f"{errors[k]:12.2f}" for k in REGIONS))
    if args.csv:
        with args.csv.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["run", "source", *REGIONS])
            writer.writeheader()
            writer.writerows(rows)
    if args.plot:
        plot(rows, args.radii, args.plot)


def plot(rows: list[dict], radii: list[int], path: Path) -> None:
    """Per region (tilted, fronto-parallel), each run's error against the box filter's radius (dashed: the window
    plane fit at its radius); the plane fits over image segments and over the true surfaces, and NormalNet, as
    markers at the right."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = list(dict.fromkeys(r["run"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    x_segments, x_plane, x_net = max(radii) + 2, max(radii) + 4, max(radii) + 6
    for ax, region in zip(axes, ("tilted", "fronto")):
        for k, run in enumerate(runs):
            mine = {r["source"]: r[region] for r in rows if r["run"] == run}
            colour = f"C{k}"
            label = run if run == "gt" else Path(run).parts[-2] if Path(run).name.startswith("seed_") else run
            ax.plot(radii, [mine[f"r{r}"] for r in radii], "o-", color=colour, label=label)
            pca = sorted(int(k[5:]) for k in mine if k.startswith("pca_r"))
            if pca:
                ax.plot(pca, [mine[f"pca_r{r}"] for r in pca], "x--", color=colour, alpha=0.6)
            ax.plot([x_plane], [mine["plane_fit"]], "s", color=colour)
            for source in (k for k in mine if k.startswith("segments_")):
                ax.plot([x_segments], [mine[source]], "D", color=colour)
            if "normals_net" in mine:
                ax.plot([x_net], [mine["normals_net"]], "*", color=colour, markersize=11)
        ax.set_xticks([*radii, x_segments, x_plane, x_net],
                      [*map(str, radii), "image\nsegments", "true\nsurfaces", "Normal\nNet"])
        ax.set_xlabel("radius (pixels): box filter of 1/D (solid), window plane fit (dashed)")
        ax.set_title(f"{region} surfaces")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("mean angular error (degrees)")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
