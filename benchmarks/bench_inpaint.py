"""Colorization inpainting (``fill_depth_colorization``) per KITTI frame: the mixed-precision solve (float32
nested-dissection LU + float64 iterative refinement) with the LU by MKL PARDISO (when ``mkl`` is installed) and
by SciPy's SuperLU, and the float64 nested-dissection LU, against the plain ``scipy.sparse.linalg.spsolve`` of
the same system, on the same frames, in the same run; ``--amg`` adds the best pyamg candidate measured (smoothed
aggregation + GMRES, see the docstring of selfsup_geo/eval/inpaint.py). PARDISO keeps its symbolic analysis for
the frame size, so its first frame costs ~0.4 s more than the rest (printed per frame; medians over frames).

Frames: KITTI stereo 2015-style images at the full 375x1242, rendered by the KITTI fixture writer (synthetic
streets, real 2011_09_26 calibration) with a simulated HDL-64E sweep: disparity where the LiDAR hit, 0 elsewhere,
so the sparsity is KITTI's (LiDAR on the lower ~2/3 of the image). Per frame and solver: wall and CPU seconds,
CPU time relative to spsolve, max |difference| to spsolve's depth over all pixels. ``--repeats N`` runs every
solver N times per frame, interleaved, and keeps each one's least CPU time (on a shared VM one run of a frame
varies by up to 2x). Run (one core):

    python benchmarks/bench_inpaint.py --frames 5 --repeats 3 --csv docs/inpaint.csv --png docs/images/inpaint.png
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
from selfsup_geo.eval.pardiso import pardiso_available, pardiso_unavailable_reason


def timed(fn, *args, **kwargs):
    wall, cpu = time.perf_counter(), time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = fn(*args, **kwargs)
    return out, time.perf_counter() - wall, time.process_time() - cpu, [str(w.message) for w in caught]


def amg_fill(rgb, depth, rtol: float = 1e-10):
    """The same system solved by pyamg: smoothed aggregation for nonsymmetric matrices, evolution strength of
    connection, as GMRES preconditioner (the fastest pyamg set-up measured on these frames)."""
    try:
        import pyamg
    except ImportError as err:
        raise SystemExit(f"--amg needs pyamg ({err}): pip install -e '.[bench]'") from err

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
    parser.add_argument("--repeats", type=int, default=1,
                        help="times each solver runs per frame, interleaved; the least CPU time is kept")
    parser.add_argument("--no-baseline", action="store_true", help="skip the (slow) plain spsolve")
    parser.add_argument("--amg", action="store_true", help="also time the pyamg candidate (slow)")
    parser.add_argument("--csv", help="write one row per frame and solver here")
    parser.add_argument("--png", help="a bar chart of the CPU seconds per frame (default: beside --csv)")
    args = parser.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f}, {time.strftime('%Y-%m-%d %H:%M')}")
    names = (["mixed_precision_pardiso"] if pardiso_available() else []) + ["mixed_precision_superlu",
                                                                            "nested_dissection"]
    if not pardiso_available():
        print(f"(no PARDISO row: {pardiso_unavailable_reason()})")
    solvers = {name: (lambda r, d, name=name: fill_depth_colorization(r, d, solver=name)) for name in names}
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
            best: dict[str, tuple] = {}
            for _ in range(args.repeats):  # the solvers interleaved, so a slow spell of the machine hits all
                for name, fn in solvers.items():
                    out, wall, cpu, caught = timed(fn, rgb, depth)
                    if name not in best or cpu < best[name][1]:
                        best[name] = (out, wall, cpu, caught)
            for name, (out, wall, cpu, caught) in best.items():
                if name == "spsolve":
                    reference, base_cpu = out, cpu
                diff = np.abs(out - reference).max() if reference is not None else float("nan")
                rows[name].append((wall, cpu, diff))
                fallbacks += any("falling back" in m for m in caught)
                line = f"  {name:24s} {wall:6.2f} s wall {cpu:6.2f} s cpu"
                if reference is not None and name != "spsolve":
                    line += f" | {base_cpu / cpu:5.1f}x less cpu than spsolve | max |diff| {diff:.1e} m"
                print(line + "".join(f" | WARNING {m}" for m in caught), flush=True)
    print(f"medians over {args.frames} frames (one thread"
          + (f"; per frame the least CPU of {args.repeats} interleaved runs):" if args.repeats > 1 else "):"))
    for name, times in rows.items():
        line = (f"  {name:24s} {statistics.median(t[0] for t in times):6.2f} s wall "
                f"{statistics.median(t[1] for t in times):6.2f} s cpu")
        if "spsolve" in rows and name != "spsolve":
            ratio = statistics.median(s[1] / t[1] for s, t in zip(rows["spsolve"], times))
            line += f" | {ratio:5.1f}x less cpu than spsolve | worst max |diff| {max(t[2] for t in times):.1e} m"
        print(line)
    print(f"fallbacks to the float64 solve: {fallbacks}")
    if args.csv:
        write_csv_and_plot(args.csv, args.png or os.path.splitext(args.csv)[0] + ".png", rows)


def write_csv_and_plot(path: str, png: str, rows: dict[str, list]) -> None:
    """Per frame and solver: wall s, CPU s, CPU ratio to spsolve, max |difference| to spsolve (m); a bar chart
    of the CPU seconds per frame to ``png``."""
    import csv

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = rows.get("spsolve")
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["frame", "solver", "wall_s", "cpu_s", "cpu_ratio_to_spsolve", "max_diff_to_spsolve_m"])
        for name, times in rows.items():
            for frame, (wall, cpu, diff) in enumerate(times):
                ratio = base[frame][1] / cpu if base else float("nan")
                out.writerow([frame, name, f"{wall:.4f}", f"{cpu:.4f}", f"{ratio:.3f}", f"{diff:.3e}"])
    fig, ax = plt.subplots(figsize=(8, 3.6))
    width = 0.8 / len(rows)
    for k, (name, times) in enumerate(rows.items()):
        ax.bar(np.arange(len(times)) + k * width, [t[1] for t in times], width, label=name)
    ax.set_xticks(np.arange(len(next(iter(rows.values())))) + 0.4 - width / 2)
    ax.set_xticklabels([f"frame {i}" for i in range(len(next(iter(rows.values()))))])
    ax.set_ylabel("CPU s per 375x1242 frame (one thread)")
    ax.set_title("fill_depth_colorization: every solver on the same frames, same run")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)


if __name__ == "__main__":
    main()
