"""The renderer's fractal noise as numba kernels against the numpy passes (``textures._fbm_sum``).

    python benchmarks/bench_noise_kernel.py [--n 200000] [--repeats 9] [--views STREETS]

Two numba forms of the fractal noise of a view (some 30 numpy passes per octave over the hits it reaches): one
loop per element over its octaves (the form of the first try, 2026-12-18, which gained 1.08-1.17x and was not
kept; defined here), and the package's ``selfsup_geo.kernels.noise.fbm_sum``, one pass per octave over all
elements inside a ``prange`` body (numba compiles it with non-aliasing arrays, which LLVM vectorises). Every float32 operation is numpy's, in
numpy's order (numba does not contract ``a * b + c`` into a fused multiply-add without ``fastmath``), so the
result must be bit for bit numpy's: the script checks that first (max difference 0), on random coordinates,
footprints from sub-pixel to metres, per-element seeds and per-element octave counts, then times all three at one
thread, interleaved (CPU time, medians), and prints the ratios; ``--views`` also renders whole views both ways.
Needs numba (the ``[kernels]`` extra).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # the renderer runs in one data worker per core

import numba as nb
import numpy as np

from selfsup_geo import kernels
from selfsup_geo.data.synthetic import textures as T
from selfsup_geo.kernels.noise import (
    fbm_sum as fbm_sum_by_octave,  # the package's kernel: one pass per octave
)
from selfsup_geo.kernels.noise import lattice  # the value noise of one point, as the package's kernel has it

_TO_SIGNED = np.float32(T._TO_SIGNED)


@nb.njit(parallel=True, cache=True, error_model="numpy")
def fbm_sum_per_element(qu, qv, ratio, seeds, octaves, gain, counts, out):
    """``textures._fbm_sum`` into ``out``; seeds and counts per element (broadcast scalars before)."""
    f32 = np.float32
    for i in nb.prange(qu.shape[0]):
        reach = 0
        for k in range(octaves):
            if ratio[i] > f32(2.0**k):
                reach += 1
        reach = min(reach, counts[i])
        acc = f32(0.0)
        amp = 1.0
        r = ratio[i]
        s = np.uint32(seeds[i])
        for k in range(reach):
            if k:
                r = r * f32(0.5)
            w = min(max(r - f32(1.0), f32(0.0)), f32(1.0)) * f32(amp)
            v = lattice(qu[i] * f32(2.0**k) + f32(17.3 * k), qv[i] * f32(2.0**k) - f32(5.1 * k), s)
            acc += (v * _TO_SIGNED - f32(1.0)) * w
            amp *= gain
        out[i] = acc


def inputs(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    qu = (rng.random(n, dtype=np.float32) * 400 - 200).astype(np.float32)
    qv = (rng.random(n, dtype=np.float32) * 400 - 200).astype(np.float32)
    ratio = np.exp(rng.random(n) * 6 - 1).astype(np.float32)  # 0.37 .. 150: from no octave to all of them
    seeds = T.seed_hash(rng.integers(0, 1000, n))
    counts = rng.integers(1, 6, n).astype(np.int8)
    return qu, qv, ratio, seeds, counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--views", type=int, default=0, metavar="STREETS",
                        help="also render 3 views of this many streets at 128x416 and 160x608 with the package's "
                             "noise (selfsup_geo.kernels.noise) and with numpy's, and count the views that differ")
    args = parser.parse_args()
    nb.set_num_threads(1)
    qu, qv, ratio, seeds, counts = inputs(args.n)
    out = np.empty(args.n, np.float32)
    for octaves, gain, per_element in ((5, 0.6, True), (4, 0.5, False), (3, 0.6, False)):
        c = counts if per_element else np.full(args.n, octaves, np.int8)
        with kernels.use_backend("torch"):  # _fbm_sum takes the package's numba kernel unless told otherwise
            reference = T._fbm_sum(qu.copy(), qv.copy(), ratio.copy(), seeds, octaves, gain,
                                   c if per_element else None)
        fbm_sum_per_element(qu, qv, ratio, seeds, octaves, gain, c, out)
        diff = float(np.abs(out - reference).max())
        identical = bool(np.array_equal(out.view(np.uint32), reference.view(np.uint32)))
        out2 = np.empty_like(out)
        fbm_sum_by_octave(qu, qv, ratio, seeds, octaves, gain, c, out2)
        identical2 = bool(np.array_equal(out2.view(np.uint32), reference.view(np.uint32)))
        times = {"numpy": [], "numba": [], "by_octave": []}
        for _ in range(args.repeats):
            with kernels.use_backend("torch"):
                t = time.process_time()
                T._fbm_sum(qu.copy(), qv.copy(), ratio.copy(), seeds, octaves, gain, c if per_element else None)
                times["numpy"].append(time.process_time() - t)
            t = time.process_time()
            fbm_sum_per_element(qu, qv, ratio, seeds, octaves, gain, c, out)
            times["numba"].append(time.process_time() - t)
            t = time.process_time()
            fbm_sum_by_octave(qu, qv, ratio, seeds, octaves, gain, c, out2)
            times["by_octave"].append(time.process_time() - t)
        med = {k: statistics.median(v) * 1e3 for k, v in times.items()}
        print(f"{args.n} elements, {octaves} octaves, gain {gain}, counts {'per element' if per_element else 'all'}: "
              f"numpy {med['numpy']:.2f} ms, numba per element {med['numba']:.2f} ms "
              f"({med['numba'] / med['numpy']:.2f}x), by octave {med['by_octave']:.2f} ms "
              f"({med['by_octave'] / med['numpy']:.2f}x); bit for bit: {identical}, {identical2} (max difference {diff:.1e})")
    if args.views:
        compare_views(args.views)


def compare_views(streets: int) -> None:
    from selfsup_geo.data import SyntheticWorld, kitti_intrinsics

    views = differ = 0
    for key in range(streets):
        world = SyntheticWorld(key=(key % 3, key, 7))
        for H, W in ((128, 416), (160, 608)):
            K = kitti_intrinsics(H, W)
            for frame in (0, -1, 3):
                T = world.camera_pose(frame)
                with kernels.use_backend("torch"):
                    reference = world.render(T, K, H, W)
                with kernels.use_backend("numba"):
                    fast = world.render(T, K, H, W)
                views += 1
                differ += not all(np.array_equal(a, b) for a, b in zip(fast, reference, strict=True))
    print(f"{views} views of {streets} streets (image, depth, normals, surface ids): {differ} differ")


if __name__ == "__main__":
    main()
