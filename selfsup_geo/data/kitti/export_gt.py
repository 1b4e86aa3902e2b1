"""Export the Eigen-protocol velodyne ground truth of a split, monodepth2-compatible:

    python -m selfsup_geo.data.kitti.export_gt --root /path/to/kitti_raw \
        --split /path/to/kitti_raw/splits/eigen/test_files.txt --out gt_depths.npz

writes ``data``, an object array with one (H, W) float32 depth map per split line (``generate_depth_map`` of the
line's reference camera, vel_depth=True; 0 = no LiDAR point), read back with
``np.load("gt_depths.npz", allow_pickle=True)["data"]``. (monodepth2 always projects into camera 2; for the
Eigen test split, whose lines are all 'l', that is the same.)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from rich.progress import track

from .calib import load_raw_calibration
from .depth import generate_depth_map
from .errors import KittiFormatError, location
from .io import read_split_lines, velodyne_path


def export_gt_depths(root: str | Path, split: str | Path, out: str | Path, progress: bool = True) -> np.ndarray:
    """Write ``out`` (npz, key ``data``) and return the object array of (H, W) float32 maps, one per split line.

    Raises:
        KittiFormatError: missing root, split file, calibration or velodyne scan (naming the split line).
    """
    root, out = Path(root), Path(out)
    if not root.is_dir():
        raise KittiFormatError(f"{root}: KITTI raw-data root not found")
    lines = read_split_lines(split)
    calibrations = {}
    maps = np.empty(len(lines), dtype=object)
    steps = track(lines, description="velodyne -> depth") if progress else lines
    for i, (number, entry) in enumerate(steps):
        try:
            if entry.date not in calibrations:
                calibrations[entry.date] = load_raw_calibration(root / entry.date)
            scan = velodyne_path(root, entry.folder, entry.frame)
            maps[i] = generate_depth_map(calibrations[entry.date], scan, cam=entry.cam, vel_depth=True)
        except KittiFormatError as err:
            raise KittiFormatError(f"{err} (line {location(split, number)})") from None
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, data=maps)
    return maps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m selfsup_geo.data.kitti.export_gt", description=__doc__.split("\n")[0])
    parser.add_argument("--root", required=True, help="KITTI raw-data root (the date folders)")
    parser.add_argument("--split", required=True, help="split file, e.g. splits/eigen/test_files.txt")
    parser.add_argument("--out", required=True, help="output .npz (e.g. gt_depths.npz)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        maps = export_gt_depths(args.root, args.split, args.out, progress=not args.no_progress)
    except KittiFormatError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    valid = sum(int((m > 0).sum()) for m in maps)
    print(f"wrote {args.out}: {len(maps)} depth maps, {valid} LiDAR pixels")
    return 0


if __name__ == "__main__":
    sys.exit(main())
