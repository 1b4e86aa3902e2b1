"""The renderer's fractal noise (``textures._fbm_sum``) as numba passes, one per octave, bit for bit numpy's.

numpy makes some 30 passes per octave over the hits it reaches (floor, fractions, smoothstep, four corner hashes,
two lerps, the weight), on prefixes of the hits sorted by how many octaves reach them. Here each octave is one
pass over all elements inside a ``prange`` body (numba compiles it with non-aliasing arrays, which LLVM
vectorises); an element the octave does not reach is computed and not added, which costs less than sorting. One
loop per element over its octaves, the first try (2026-12-18), does not vectorise and was no faster than numpy.

Every float32 operation is numpy's, in numpy's order (numba does not contract ``a * b + c`` into a fused
multiply-add without ``fastmath``), and the uint32 hashing wraps as numpy's does (numba widens uint32 arithmetic
to 64 bits, so each result is cut back before a shift), so the values are bit for bit those of the numpy path
(tests/test_synthetic_world.py, benchmarks/bench_noise_kernel.py).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..data.synthetic import textures as _t

_M1, _M2, _MIX = np.uint32(_t._M1), np.uint32(_t._M2), np.uint32(_t._MIX)
_TO_SIGNED = np.float32(_t._TO_SIGNED)
_jit = {"cache": True, "error_model": "numpy"}


@nb.njit(inline="always", **_jit)
def _mix(h):
    """``textures._mix32_unscaled`` of one uint32."""
    h = np.uint32(h ^ (h >> np.uint32(16)))
    h = np.uint32(h * _MIX)
    h = np.uint32(h ^ (h >> np.uint32(15)))
    return np.float32(np.int32(h >> np.uint32(8)))


@nb.njit(inline="always", **_jit)
def lattice(x, y, s):
    """``textures._lattice_noise`` of one float32 point (x, y) with seed hash ``s`` (uint32): the value noise times
    2**24."""
    f32 = np.float32
    fx, fy = np.floor(x), np.floor(y)
    hu, hv = np.uint32(np.int32(fx)), np.uint32(np.int32(fy))
    sx, sy = x - fx, y - fy
    sx = (sx * sx) * (f32(3.0) - sx * f32(2.0))  # smoothstep
    sy = (sy * sy) * (f32(3.0) - sy * f32(2.0))
    hu = np.uint32(hu * _M1)
    hv = np.uint32(hv * _M2)
    hv1 = np.uint32(np.uint32(hv + _M2) ^ s)
    hv = np.uint32(hv ^ s)
    hu1 = np.uint32(hu + _M1)
    a, b = _mix(hu ^ hv), _mix(hu1 ^ hv)  # the four lattice corners
    c, d = _mix(hu ^ hv1), _mix(hu1 ^ hv1)
    top = (b - a) * sx + a
    bottom = (d - c) * sx + c
    return (bottom - top) * sy + top


@nb.njit(parallel=True, **_jit)
def fbm_sum(qu, qv, ratio, seeds, octaves, gain, counts, out):
    """out (N,) float32 <- ``textures._fbm_sum(qu, qv, ratio, seeds, octaves, gain, counts)``; seeds (N,) uint32 and
    counts (N,) int8 per element (the caller broadcasts a scalar seed or ``counts=None``)."""
    f32 = np.float32
    n = qu.shape[0]
    reach = np.empty(n, np.int8)
    for i in nb.prange(n):
        c = 0
        for k in range(octaves):
            if ratio[i] > f32(2.0**k):  # octave k reaches the element: its fade is above 0
                c += 1
        reach[i] = min(c, counts[i])
        out[i] = f32(0.0)
    amp = 1.0
    for k in range(octaves):
        scale, du, dv, half, weight = f32(2.0**k), f32(17.3 * k), f32(5.1 * k), f32(0.5**k), f32(amp)
        for i in nb.prange(n):
            r = ratio[i] * half if k else ratio[i]  # one exact scaling by 2**-k: numpy's k halvings
            w = min(max(r - f32(1.0), f32(0.0)), f32(1.0)) * weight  # octave_fade, times the amplitude
            value = lattice(qu[i] * scale + du, qv[i] * scale - dv, np.uint32(seeds[i]))
            term = (value * _TO_SIGNED - f32(1.0)) * w  # w_k (2 n_k - 1)
            if k < reach[i]:
                out[i] += term
        amp *= gain
