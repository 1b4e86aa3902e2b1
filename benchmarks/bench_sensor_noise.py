"""The sensor effects of one image: normal quantiles drawn by 16-bit indices against numpy's ziggurat, same run.

``SyntheticStreetDataset._sensor`` (exposure gain and Gaussian noise of one (3,H,W) exposure) draws its noise as one
of the 2**16 equally likely quantiles of the standard normal per value (``photometry.normal_quantiles``); before
2026-12-24 it drew ``rng.standard_normal(..., dtype=float32)`` (numpy's ziggurat). Both are timed on the same
rendered images, interleaved, one thread; the statistics of both on a mid-grey image say that the noise is the
same distribution (std, kurtosis, extremes):

    OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/bench_sensor_noise.py --sizes 128x416 160x608
"""

from __future__ import annotations

import argparse
import os
import platform
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np

from selfsup_geo.data import SyntheticStreetDataset
from selfsup_geo.data.synthetic.dataset import _FRAME_OFFSET


def ziggurat_sensor(ds: SyntheticStreetDataset, image: np.ndarray, key, frame: int, cam: int) -> np.ndarray:
    """The sensor effects as drawn before 2026-12-24 (the same gain, the noise from numpy's ziggurat)."""
    rng = np.random.default_rng([*key, 2, frame + _FRAME_OFFSET, cam])
    gain = rng.uniform(1.0 - ds.exposure_jitter, 1.0 + ds.exposure_jitter)
    noise = rng.standard_normal(image.shape, dtype=np.float32) * np.float32(ds.noise_std)
    return np.clip(image * np.float32(gain) + noise, 0.0, 1.0)


def quantile_sensor(ds: SyntheticStreetDataset, image: np.ndarray, key, frame: int, cam: int) -> np.ndarray:
    return ds._sensor(image, key, frame, cam)


def _moments(noise: np.ndarray) -> str:
    n = noise.astype(np.float64).ravel()
    n -= n.mean()
    return (f"std {n.std():.5f}, kurtosis {(n**4).mean() / n.var() ** 2:.3f}, "
            f"extremes {n.min() / n.std():+.2f} / {n.max() / n.std():+.2f} std")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["128x416", "160x608"], help="HxW")
    parser.add_argument("--images", type=int, default=12, help="rendered images per size")
    parser.add_argument("--repeats", type=int, default=7, help="interleaved rounds; medians are printed")
    args = parser.parse_args()
    print(f"{platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, numpy {np.__version__}; "
          f"{time.strftime('%Y-%m-%d %H:%M')}; one thread")
    ways = {"ziggurat (before)": ziggurat_sensor, "normal quantiles (now)": quantile_sensor}
    for size in args.sizes:
        H, W = (int(s) for s in size.split("x"))
        ds = SyntheticStreetDataset("train", args.images, H, W)
        images = []
        for i in range(args.images):
            world = ds.world(i)
            images.append((world.render(world.camera_pose(0), ds.K, H, W).image.transpose(2, 0, 1), ds.scene_key(i)))
        for fn in ways.values():  # warm-up (the quantile table is made on first use)
            fn(ds, *images[0], 0, 0)
        times = {name: [] for name in ways}
        for r in range(args.repeats):
            for name in list(ways) if r % 2 == 0 else list(ways)[::-1]:
                fn, cpu = ways[name], time.process_time()
                for image, key in images:
                    fn(ds, image, key, 0, 0)
                times[name].append((time.process_time() - cpu) / len(images))
        before, now = (float(np.median(times[name])) for name in ways)
        print(f"{size}: per image (3 channels) {1e3 * before:.3f} ms -> {1e3 * now:.3f} ms CPU, "
              f"{now / before:.2f}x; per training sample (3 images) {3e3 * (before - now):.2f} ms less")
        grey = np.full((3, H, W), 0.5, np.float32)
        for name, fn in ways.items():
            print(f"  noise on mid-grey, {name:22}: {_moments(fn(ds, grey, images[0][1], 0, 0))}")


if __name__ == "__main__":
    main()
