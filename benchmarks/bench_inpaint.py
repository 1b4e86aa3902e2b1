"""Colorization inpainting (``fill_depth_colorization``) per KITTI frame: the nested-dissection solve against the
plain ``scipy.sparse.linalg.spsolve`` of the same system, on the same frames, in the same run.

Frames: KITTI stereo 2015-style images at the full 375x1242, rendered by the KITTI fixture writer (synthetic
streets, real 2011_09_26 calibration) with a simulated HDL-64E sweep: disparity where the LiDAR hit, 0 elsewhere,
so the sparsity is KITTI's (LiDAR on the lower ~2/3 of the image). Run (one core):

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/bench_inpaint.py --frames 5
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np

from selfsup_geo.data.kitti import read_disparity_png, read_image, stereo2015_paths, write_kitti_fixture
from selfsup_geo.eval import fill_depth_colorization
from selfsup_geo.eval.normal_protocol import disparity_to_depth, stereo2015_calibration


def timed(fn, *args, **kwargs):
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=5, help="frames to time (median reported)")
    parser.add_argument("--azimuth-step", type=float, default=0.12, help="LiDAR azimuth step in degrees")
    parser.add_argument("--no-baseline", action="store_true", help="skip the (slow) plain spsolve")
    args = parser.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as tmp:
        info = write_kitti_fixture(tmp, drives=1, frames_per_drive=2, odometry_frames=0,
                                   stereo2015_images=args.frames, lidar_azimuth_step=args.azimuth_step)
        rows = {"nested_dissection": [], "spsolve": []}
        for image in info.stereo2015:
            paths = stereo2015_paths(info.stereo2015_root, image.index)
            rgb, disp = read_image(paths.image_2), read_disparity_png(paths.disp_noc_0)
            calib = stereo2015_calibration(paths.calib, disp.shape)
            depth = disparity_to_depth(disp, calib.fx, calib.baseline)
            lower = depth[depth.shape[0] // 3:]
            fast, wall, cpu = timed(fill_depth_colorization, rgb, depth)
            rows["nested_dissection"].append((wall, cpu))
            line = (f"frame {image.index}: {depth.shape[0]}x{depth.shape[1]}, known {np.mean(depth > 0):.1%} "
                    f"(lower 2/3: {np.mean(lower > 0):.1%}) | nested dissection {wall:5.2f} s wall {cpu:5.2f} s cpu")
            if not args.no_baseline:
                plain, wall_b, cpu_b = timed(fill_depth_colorization, rgb, depth, solver="spsolve")
                rows["spsolve"].append((wall_b, cpu_b))
                line += (f" | spsolve {wall_b:5.2f} s wall {cpu_b:5.2f} s cpu | max |diff| "
                         f"{np.abs(fast - plain).max():.1e} m")
            print(line, flush=True)
    for name, times in rows.items():
        if times:
            print(f"{name:18s} median per frame: {statistics.median(t[0] for t in times):.2f} s wall, "
                  f"{statistics.median(t[1] for t in times):.2f} s cpu ({len(times)} frames)")
    if rows["spsolve"]:
        ratio = statistics.median(b[1] / a[1] for a, b in zip(rows["nested_dissection"], rows["spsolve"]))
        print(f"speed-up (cpu time, median of per-frame ratios): {ratio:.1f}x")


if __name__ == "__main__":
    main()
