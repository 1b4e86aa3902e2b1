"""Contact sheet of synthetic samples: per row the left image, colourised inverse depth and normals."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from .dataset import SPLITS, SyntheticStreetDataset


def colourise_depth(depth: np.ndarray) -> np.ndarray:
    """(H,W) z-depth (0 = sky) -> (H,W,3) uint8 RGB: magma on inverse depth (scaled to its 95th percentile), sky black."""
    valid = depth > 0
    inv = np.where(valid, 1.0 / np.maximum(depth, 1e-3), 0.0)
    top = np.percentile(inv[valid], 95) if valid.any() else 1.0
    grey = (np.clip(inv / top, 0.0, 1.0) * 255).astype(np.uint8)
    rgb = cv2.applyColorMap(grey, cv2.COLORMAP_MAGMA)[..., ::-1]
    rgb[~valid] = 0
    return rgb


def colourise_normals(normals: np.ndarray) -> np.ndarray:
    """(3,H,W) unit normals -> (H,W,3) uint8 RGB as (n + 1) / 2, sky (zero normals) black."""
    rgb = (np.clip((normals.transpose(1, 2, 0) + 1.0) / 2.0, 0.0, 1.0) * 255).astype(np.uint8)
    rgb[~np.any(normals != 0, axis=0)] = 0
    return rgb


def contact_sheet(dataset: SyntheticStreetDataset, indices: Sequence[int]) -> np.ndarray:
    """(rows * H, 3 * W, 3) uint8 RGB: for each index, image | inverse depth | normals."""
    rows = []
    for i in indices:
        s = dataset[i]
        image = (s["image"].numpy().transpose(1, 2, 0) * 255).round().astype(np.uint8)
        rows.append(np.concatenate([image, colourise_depth(s["depth_gt"][0].numpy()),
                                    colourise_normals(s["normals_gt"].numpy())], 1))  # fmt: skip
    return np.concatenate(rows, 0)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m selfsup_geo.data.synthetic", description="Write a contact sheet of synthetic samples."
    )
    parser.add_argument("--preview", required=True, type=Path, help="output PNG path")
    parser.add_argument("--n", type=int, default=4, help="number of samples (rows)")
    parser.add_argument("--height", type=int, default=128)
    parser.add_argument("--width", type=int, default=416)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--split", choices=sorted(SPLITS), default="train")
    parser.add_argument("--start", type=int, default=0, help="first sample index")
    parser.add_argument("--clean", action="store_true", help="no sensor noise / exposure changes")
    parser.add_argument("--plain-share", type=float, default=0.0,
                        help="share of the surfaces in one flat colour (docs/data.md, 'Textureless surfaces')")
    args = parser.parse_args(argv)
    if args.n <= 0:
        parser.error(f"--n must be positive, got {args.n}")
    try:
        ds = SyntheticStreetDataset(args.split, args.start + args.n, args.height, args.width, args.seed,
                                    sensor_effects=not args.clean, plain_share=args.plain_share)  # fmt: skip
    except ValueError as err:
        parser.error(str(err))
    sheet = contact_sheet(ds, range(args.start, args.start + args.n))
    args.preview.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.preview), sheet[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise SystemExit(f"could not write {args.preview} (does the extension name an image format?)")
    print(
        f"wrote {args.preview} ({sheet.shape[1]}x{sheet.shape[0]}, {args.n} samples of split {args.split!r})"
    )
