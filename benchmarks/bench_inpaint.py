"""Colorization inpainting (``fill_depth_colorization``) per KITTI frame: the default mixed-precision solve (float32
nested-dissection LU + float64 iterative refinement) and the float64 nested-dissection LU against the plain
``scipy.sparse.linalg.spsolve`` of the same system, on the same frames, in the same run; ``--amg`` adds the best
pyamg candidate measured (smoothed aggregation + GMRES, see the docstring of selfsup_geo/eval/inpaint.py).

Frames: KITTI stereo 2015-style images at the full 375x1242, rendered by the KITTI fixture writer (synthetic
streets, real 2011_09_26 calibration) with a simulated HDL-64E sweep: disparity where the LiDAR hit, 0 elsewhere,
so the sparsity is KITTI's (LiDAR on the lower ~2/3 of the image). Per frame and solver: wall and CPU seconds,
CPU time relative to spsolve, max |difference| to spsolve's depth over all pixels. Run (one core):

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/bench_inpaint.py --frames 5
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
import warnings

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np

from selfsup_geo.data.kitti import read_disparity_png, read_image, stereo2015_paths, write_kitti_fixture
from selfsup_geo.eval import fill_depth_colorization
from selfsup_geo.eval.inpaint import colorization_system
from selfsup_geo.eval.normal_protocol import disparity_to_depth, stereo2015_calibration


def timed(fn, *args, **kwargs):
    wall, cpu = time.perf_counter(), time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = fn(*args, **kwargs)
    return out, time.perf_counter() - wall, time.process_time() - cpu, [str(w.message) for w in caught]


def amg_fill(rgb, depth, rtol: float = 1e-10):
    """The same system solved by pyamg: smoothed aggregation for nonsymmetric matrices, evolution strength of
    connection, as GMRES preconditioner (the fastest pyamg set-up measured on these frames)."""
    import pyamg

    rgb, depth = np.asarray(rgb, np.float64), np.asarray(depth, np.float64)
    known, scale = depth > 0, float(depth.max())
    A = colorization_system(rgb, known, 1.0)
    b = (known * (depth / scale)).ravel()
    ml = pyamg.smoothed_aggregation_solver(A, symmetry="nonsymmetric", max_coarse=500,
                                           strength=("evolution", {"k": 2, "proj_type": "D_A", "epsilon": 4.0}))
    x = ml.solve(b, tol=rtol, accel="gmres", maxiter=300)
    return x.reshape(depth.shape) * scale


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=5, help="frames to time (medians reported)")
    parser.add_argument("--azimuth-step", type=float, default=0.12, help="LiDAR azimuth step in degrees")
    parser.add_argument("--no-baseline", action="store_true", help="skip the (slow) plain spsolve")
    parser.add_argument("--amg", action="store_true", help="also time the pyamg candidate (slow)")
    args = parser.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f}, {time.strftime('%Y-%m-%d %H:%M')}")
    solvers = {"mixed_precision": lambda r, d: fill_depth_colorization(r, d, solver="mixed_precision"),
               "nested_dissection": lambda r, d: fill_depth_colorization(r, d, solver="nested_dissection")}
    if args.amg:
        solvers["amg_gmres"] = amg_fill
    if not args.no_baseline:
        solvers = {"spsolve": lambda r, d: fill_depth_colorization(r, d, solver="spsolve"), **solvers}
    rows: dict[str, list] = {name: [] for name in solvers}  # (wall, cpu, max diff to spsolve or nan)
    fallbacks = 0
    with tempfile.TemporaryDirectory() as tmp:
        info = write_kitti_fixture(tmp, drives=1, frames_per_drive=2, odometry_frames=0,
                                   stereo2015_images=args.frames, lidar_azimuth_step=args.azimuth_step)
        for image in info.stereo2015:
            paths = stereo2015_paths(info.stereo2015_root, image.index)
            rgb, disp = read_image(paths.image_2), read_disparity_png(paths.disp_noc_0)
            calib = stereo2015_calibration(paths.calib, disp.shape)
            depth = disparity_to_depth(disp, calib.fx, calib.baseline)
            lower = depth[depth.shape[0] // 3:]
            print(f"frame {image.index}: {depth.shape[0]}x{depth.shape[1]}, known {np.mean(depth > 0):.1%} "
                  f"(lower 2/3: {np.mean(lower > 0):.1%}), max depth {depth.max():.1f} m", flush=True)
            reference = None
            for name, fn in solvers.items():
                out, wall, cpu, caught = timed(fn, rgb, depth)
                if name == "spsolve":
                    reference, base_cpu = out, cpu
                diff = np.abs(out - reference).max() if reference is not None else float("nan")
                rows[name].append((wall, cpu, diff))
                fallbacks += any("falling back" in m for m in caught)
                line = f"  {name:18s} {wall:6.2f} s wall {cpu:6.2f} s cpu"
                if reference is not None and name != "spsolve":
                    line += f" | {base_cpu / cpu:5.1f}x less cpu than spsolve | max |diff| {diff:.1e} m"
                print(line + "".join(f" | WARNING {m}" for m in caught), flush=True)
    print(f"medians over {args.frames} frames (one thread):")
    for name, times in rows.items():
        line = (f"  {name:18s} {statistics.median(t[0] for t in times):6.2f} s wall "
                f"{statistics.median(t[1] for t in times):6.2f} s cpu")
        if "spsolve" in rows and name != "spsolve":
            ratio = statistics.median(s[1] / t[1] for s, t in zip(rows["spsolve"], times))
            line += f" | {ratio:5.1f}x less cpu than spsolve | worst max |diff| {max(t[2] for t in times):.1e} m"
        print(line)
    print(f"fallbacks to the float64 solve: {fallbacks}")


if __name__ == "__main__":
    main()
