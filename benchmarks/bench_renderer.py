"""Synthetic renderer throughput: samples/s of ``SyntheticStreetDataset`` on one CPU core.

A sample is 4 rendered images (stereo pairs at t and t-1) plus depth / normals ground truth, as the trainer gets
it. Run (one core, numpy and torch single-threaded):

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 taskset -c 0 python benchmarks/bench_renderer.py
"""

from __future__ import annotations

import argparse
import os
import platform
import time

# Single-threaded numpy BLAS before numpy loads (the renderer is elementwise, but be explicit).
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import torch

from selfsup_geo.data import SyntheticStreetDataset


def samples_per_second(height: int, width: int, n: int, **kwargs) -> float:
    ds = SyntheticStreetDataset("train", n + 1, height, width, **kwargs)
    ds[n]  # warm-up (imports, caches)
    start = time.perf_counter()
    for i in range(n):
        ds[i]
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=40, help="samples per resolution")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}"
    )
    for h, w in ((128, 416), (160, 608)):
        for augment, sensor in ((False, False), (True, True)):
            rate = samples_per_second(h, w, args.n, augment=augment, sensor_effects=sensor)
            print(f"{h}x{w} augment={augment!s:5} sensor_effects={sensor!s:5}: {rate:6.2f} samples/s")


if __name__ == "__main__":
    main()
