"""The renderer's three largest shaders (``materials``: the facades, the road, the pavement; some 60% of the
shading) as numba passes, bit for bit the numpy path.

Each numpy shader is some 40-80 passes over its hits (the box-filtered patterns alone are a dozen each) plus the
gathers of its primitives' parameters; here the arithmetic after the noise is one loop over the hits that reads the
parameters straight from the transposed table (``Params.table_t``, ``Params.prim``). The noise requests are
unchanged (numpy builds them, ``kernels.noise`` evaluates them). Every float32 operation is numpy's, in numpy's
order: a Python float meets float32 arrays as float32, ``np.maximum`` / ``np.minimum`` carry a NaN, ``np.clip``
maps -0 to its lower bound as numpy's loop does.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..data.synthetic import materials as _m
from ..data.synthetic import textures as _t
from .hits import _maximum
from .noise import lattice

_jit = {"cache": True, "error_model": "numpy"}
f32 = np.float32
_M1, _M2, _M3, _MIX = np.uint32(_t._M1), np.uint32(_t._M2), np.uint32(_t._M3), np.uint32(_t._MIX)
_TO_UNIT = np.float32(_t._TO_UNIT)
_WHITE_PAINT = _m._WHITE_PAINT[:, 0].copy()
_MORTAR = _m._MORTAR[:, 0].copy()
_ROOF = _m._ROOF[:, 0].copy()


@nb.njit(inline="always", **_jit)
def _minimum(a, b):
    """``np.minimum``: NaN if either is."""
    if np.isnan(a) or np.isnan(b):
        return a + b  # a NaN
    return a if a <= b else b  # noqa: FURB136 - min() would not be numpy's on signed zeros


@nb.njit(inline="always", **_jit)
def _clip(x, lo, hi):
    """``np.clip``'s loop: min(max(x, lo), hi) with ``>`` / ``<`` (so -0 becomes a lower bound of +0), NaN kept."""
    if np.isnan(x):
        return x
    x = x if x > lo else lo  # noqa: FURB136 - numpy's loop, as written
    return x if x < hi else hi  # noqa: FURB136


@nb.njit(inline="always", **_jit)
def _pulse_integral(x, period, width):
    """``patterns._pulse_integral`` of one value."""
    cell = np.floor(x / period)
    return cell * width + _minimum(x - cell * period, width)


@nb.njit(inline="always", **_jit)
def _filtered_pulse(x, period, width, footprint):
    """``patterns.filtered_pulse`` of one value."""
    f = _maximum(footprint, f32(1e-4))
    h = f32(0.5) * f
    return (_pulse_integral(x + h, period, width) - _pulse_integral(x - h, period, width)) / f


@nb.njit(inline="always", **_jit)
def _filtered_box(x, lo, hi, footprint):
    """``patterns.filtered_box`` of one value."""
    f = _maximum(footprint, f32(1e-4))
    h = f32(0.5) * f
    a = _minimum(_maximum(x - h, lo), hi)
    b = _minimum(_maximum(x + h, lo), hi)
    return (b - a) / f


@nb.njit(inline="always", **_jit)
def _hash2(ix, iy, seed):
    """``textures.hash2`` of one lattice point: int64 coordinates and seed, wrapping as numpy's uint32 does."""
    h = np.uint32(np.uint32(np.int32(ix)) * _M1)
    h = np.uint32(h ^ np.uint32(np.uint32(np.int32(iy)) * _M2))
    h = np.uint32(h ^ np.uint32(np.uint32(np.int32(seed)) * _M3))
    h = np.uint32(h ^ (h >> np.uint32(16)))
    h = np.uint32(h * _MIX)
    h = np.uint32(h ^ (h >> np.uint32(15)))
    return f32(h >> np.uint32(8)) * _TO_UNIT


@nb.njit(parallel=True, **_jit)
def facade_windows(u, hh, fp, table, prim):
    """The window mask of ``materials._facade`` (N,) float32: u along the face, hh height, fp footprint (N,);
    table (NUM_PARAMS, M) float32 transposed parameters, prim (N,) the hits' primitives."""
    n = u.shape[0]
    win = np.empty(n, np.float32)
    for i in nb.prange(n):
        m = prim[i]
        pu, pv, fu, fv, height = table[8, m], table[9, m], table[10, m], table[11, m], table[12, m]
        a = _filtered_pulse(u[i], pu, fu * pu, fp[i])
        b = _filtered_pulse(hh[i] - f32(0.8), pv, fv * pv, fp[i])
        win[i] = a * b * _filtered_box(hh[i], f32(1.0), height - f32(0.6), fp[i])
    return win


@nb.njit(parallel=True, **_jit)
def facade_albedo(style, u, hh, fp, noise, table, prim, windows, sweep, win, face):
    """The facade's albedo (3,N) float32 after its noise: the wall of ``style`` (plaster, bricks, panels) from
    ``noise`` (N,), the glass of the window hits ``windows`` (W,) (their sweep noise (W,), mask ``win`` (N,)), the
    roofs (top faces) grey."""
    n = u.shape[0]
    wall = np.empty((3, n), np.float32)
    for i in nb.prange(n):
        m = prim[i]
        x, h, f, v = u[i], hh[i], fp[i], noise[i]
        if style == 0:  # plaster
            tone = v * f32(0.3) + f32(1.0)
            for c in range(3):
                wall[c, i] = table[c, m] * tone
        elif style == 1:  # bricks
            row_shift = f32(0.12) * (np.floor(h / f32(0.075)) % f32(2.0))
            mortar = f32(1.0) - (f32(1.0) - _filtered_pulse(h, f32(0.075), f32(0.012), f)) * (
                f32(1.0) - _filtered_pulse(x + row_shift, f32(0.24), f32(0.012), f))  # fmt: skip
            tone = v * f32(0.6) + f32(1.0)
            mortar = mortar * f32(0.8)
            for c in range(3):
                brick = table[c, m] * tone
                wall[c, i] = (_MORTAR[c] - brick) * mortar + brick
        else:  # concrete panels
            grooves = _maximum(_filtered_pulse(x, f32(1.5), f32(0.03), f), _filtered_pulse(h, f32(1.5), f32(0.03), f))
            tone = (v * f32(0.5) + f32(1.0)) * (f32(1.0) - f32(0.35) * grooves)
            for c in range(3):
                wall[c, i] = table[c, m] * tone
    for k in nb.prange(windows.shape[0]):  # a glass tone per window, mixed in by the mask
        i = windows[k]
        m = prim[i]
        seed = np.int64(table[6, m])
        cell = _hash2(np.int64(np.floor(u[i] / table[8, m])), np.int64(np.floor(hh[i] / table[9, m])), seed)
        cell = cell * f32(0.5) + f32(0.75) + f32(0.4) * sweep[k]
        weight = win[i]
        for c in range(3):
            under = wall[c, i]
            wall[c, i] = (table[3 + c, m] * cell - under) * weight + under
    for i in nb.prange(n):
        if face[i] == 2 or face[i] == 3:  # roofs
            for c in range(3):
                wall[c, i] = _ROOF[c]
    return wall


@nb.njit(parallel=True, **_jit)
def road_albedo(x, z, fp, grain, table, prim):
    """The road's albedo (3,N) float32 (``materials.road``) from its grain noise (N,)."""
    n = x.shape[0]
    out = np.empty((3, n), np.float32)
    for i in nb.prange(n):
        m = prim[i]
        f = fp[i]
        seed = np.uint32(np.uint32(np.int32(np.int64(table[6, m]) + 1)) * _M3)  # seed_hash(seed + 1)
        patch_noise = lattice(x[i] / f32(16.0), z[i] / f32(16.0), seed) * _TO_UNIT  # the patches' value noise
        patch = _clip((patch_noise - (f32(1.0) - table[9, m])) / f32(0.08), f32(0.0), f32(1.0))
        amp = table[10, m] * (f32(1.0) - f32(0.95) * patch) * grain[i] + f32(1.0)
        centre = _filtered_box(x[i], f32(-0.06), f32(0.06), f)
        if table[7, m] > 0:  # dashed centre line
            centre = centre * _filtered_pulse(z[i], f32(9.0), f32(3.0), f)
        edge = _filtered_box(np.abs(x[i]) - table[8, m], f32(-0.075), f32(0.075), f)
        centre = _maximum(centre, edge) * f32(0.9)
        for c in range(3):
            a = table[c, m]
            colour = ((table[3 + c, m] - a) * patch + a) * amp
            out[c, i] = (_WHITE_PAINT[c] - colour) * centre + colour
    return out


@nb.njit(parallel=True, **_jit)
def pavement_albedo(x, z, fp, top, kerb_strip, tone_noise, kerb_px, kerb_noise, table, prim):
    """The pavement's albedo (3,N) float32 (``materials.pavement``): slabs with grout lines from ``tone_noise`` (N,),
    kerb stone from ``kerb_noise`` at ``kerb_px``, mixed by the kerb strip (N,); slabs on top faces only."""
    n = x.shape[0]
    k = np.ones(n, np.float32)
    for j in nb.prange(kerb_px.shape[0]):
        k[kerb_px[j]] = f32(0.4) * kerb_noise[j] + f32(1.0)
    out = np.empty((3, n), np.float32)
    for i in nb.prange(n):
        m = prim[i]
        f, size = fp[i], table[8, m]
        tone_n = tone_noise[i] * f32(0.5) + f32(1.0)
        grout = f32(1.0) - (f32(1.0) - _filtered_pulse(x[i], size, f32(0.02), f)) * (
            f32(1.0) - _filtered_pulse(z[i], size, f32(0.02), f))  # fmt: skip
        for c in range(3):
            kerb = table[3 + c, m] * k[i]
            if top[i]:
                tone = table[c, m] * tone_n
                slab = (f32(0.7) * tone - tone) * grout + tone
                out[c, i] = (kerb - slab) * kerb_strip[i] + slab
            else:
                out[c, i] = kerb
    return out
