"""Synthetic renderer throughput: samples/s of ``SyntheticStreetDataset`` on one CPU core.

A sample is 4 rendered images (stereo pairs at t and t-1) plus depth / normals ground truth, as the trainer gets
it. The baseline, measured in the same run: what a real-data loader does per sample of the same size, decoding
four 8-bit RGB PNGs and one 16-bit depth PNG from disk with OpenCV (``disk/render`` = how many times more
samples/s decoding files gives than rendering them). Run (one core, numpy and torch single-threaded):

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

import tempfile
from pathlib import Path

import cv2
import numpy as np
import torch

from selfsup_geo.data import SyntheticStreetDataset


def samples_per_second(height: int, width: int, n: int, **kwargs) -> float:
    ds = SyntheticStreetDataset("train", n + 1, height, width, **kwargs)
    ds[n]  # warm-up (imports, caches)
    start = time.perf_counter()
    for i in range(n):
        ds[i]
    return n / (time.perf_counter() - start)


def disk_samples_per_second(height: int, width: int, n: int) -> float:
    """Decode 4 RGB PNGs + 1 uint16 PNG per sample (files rendered by the world, so PNG compression is realistic)."""
    sample = SyntheticStreetDataset("train", 1, height, width)[0]
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for i, key in enumerate(("image", "image_stereo", "image_prev", "image_prev_stereo")):
            rgb = (sample[key].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
            paths.append(Path(tmp) / f"{i}.png")
            cv2.imwrite(str(paths[-1]), rgb[..., ::-1])
        depth = Path(tmp) / "depth.png"
        cv2.imwrite(str(depth), (sample["depth_gt"][0].numpy() * 256).clip(0, 65535).astype(np.uint16))
        start = time.perf_counter()
        for _ in range(n):
            for p in paths:
                cv2.cvtColor(cv2.imread(str(p), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB).astype(np.float32) / 255
            cv2.imread(str(depth), cv2.IMREAD_UNCHANGED).astype(np.float32) / 256
        return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=40, help="samples per resolution")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}"
    )
    for h, w in ((128, 416), (160, 608)):
        for augment, sensor in ((False, False), (True, True)):
            rate = samples_per_second(h, w, args.n, augment=augment, sensor_effects=sensor)
            disk = disk_samples_per_second(h, w, args.n)
            print(f"{h}x{w} augment={augment!s:5} sensor_effects={sensor!s:5}: {rate:6.2f} samples/s; "
                  f"decoding the same from PNG files: {disk:6.1f} samples/s (disk/render = {disk / rate:.1f})")


if __name__ == "__main__":
    main()
