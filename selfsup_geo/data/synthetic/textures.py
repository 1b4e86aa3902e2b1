"""Procedural, band-limited, world-anchored textures (numpy, vectorised).

Every function maps surface coordinates in metres (fixed in the world, so every view of a surface agrees) and a
per-pixel ``footprint`` (the world size of one pixel on the surface, metres) to values. Detail finer than about two
footprints is faded to its mean: the textures are pre-filtered, which keeps bilinear warps between views accurate
and avoids aliasing without supersampling.

Only integer hashing, ``+ - * /`` and ``floor`` are used (no ``sin``/``exp`` on arrays), so results are
bit-identical wherever numpy's IEEE arithmetic is.
"""

from __future__ import annotations

import numpy as np

_M1, _M2, _M3 = np.uint32(0x27D4EB2D), np.uint32(0x165667B1), np.uint32(0x9E3779B1)
_MIX = np.uint32(0x2C1B3C6D)


def _mix32(h: np.ndarray) -> np.ndarray:
    """Finalise a uint32 hash (one xorshift-multiply-xorshift round) into float32 in [0, 1).

    One round is enough for noise lattices (no visible correlation) and half the cost of a full finaliser.
    """
    h = h ^ (h >> np.uint32(16))
    h *= _MIX
    h ^= h >> np.uint32(15)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def _u32(x: np.ndarray) -> np.ndarray:
    return np.asarray(x).astype(np.int32).astype(np.uint32)  # wraps: negative lattice indices are fine


def hash2(ix: np.ndarray, iy: np.ndarray, seed: np.ndarray | int) -> np.ndarray:
    """Hash integer lattice points to float32 in [0, 1). ``ix, iy`` (N,) int; ``seed`` int or (N,) int."""
    return _mix32((_u32(ix) * _M1) ^ (_u32(iy) * _M2) ^ (_u32(seed) * _M3))


def value_noise(u: np.ndarray, v: np.ndarray, seed: np.ndarray | int) -> np.ndarray:
    """C1 value noise with unit lattice spacing. ``u, v`` (N,) -> (N,) float32 in [0, 1]."""
    fu, fv = np.floor(u), np.floor(v)
    su, sv = (u - fu).astype(np.float32), (v - fv).astype(np.float32)
    su = su * su * (3 - 2 * su)
    sv = sv * sv * (3 - 2 * sv)
    # hash2 of the four corners, sharing the products (uint32 arithmetic wraps).
    hu, hv, s = _u32(fu) * _M1, _u32(fv) * _M2, _u32(seed) * _M3
    hu1, hv1 = hu + _M1, (hv + _M2) ^ s
    hv ^= s
    a, b = _mix32(hu ^ hv), _mix32(hu1 ^ hv)
    c, d = _mix32(hu ^ hv1), _mix32(hu1 ^ hv1)
    top = a + (b - a) * su
    return top + (c + (d - c) * su - top) * sv


def octave_fade(wavelength: float, footprint: np.ndarray) -> np.ndarray:
    """Weight of detail of ``wavelength`` metres: 0 below 2 pixels, 1 above 4 pixels, linear between."""
    return np.clip(wavelength / (2.0 * footprint) - 1.0, 0.0, 1.0)


def fbm(
    u: np.ndarray,
    v: np.ndarray,
    footprint: np.ndarray,
    seed: np.ndarray | int,
    wavelength: float,
    octaves: int = 4,
    gain: float = 0.6,
) -> np.ndarray:
    """Zero-mean fractal noise in about [-1, 1]; octave k has wavelength ``wavelength / 2**k`` and weight gain**k.

    Octaves too fine for the footprint are faded out (band limit), so far or grazing surfaces turn smooth.
    ``u, v, footprint`` (N,) metres -> (N,).
    """
    total = np.zeros(u.shape, np.float32)
    seed = np.broadcast_to(np.asarray(seed, np.int64), u.shape)
    amp, lam, norm = 1.0, wavelength, 0.0
    for k in range(octaves):
        w = amp * octave_fade(lam, footprint)
        idx = np.flatnonzero(w > 0)  # fine octaves only reach near pixels: evaluate there only
        if len(idx):
            # Offsetting each octave decorrelates the lattices (no visible grid alignment).
            n = value_noise(u[idx] / lam + 17.3 * k, v[idx] / lam - 5.1 * k, seed[idx])
            total[idx] += w[idx] * (2.0 * n - 1.0)
        norm += amp
        amp, lam = amp * gain, lam / 2.0
    return total / norm


def _pulse_integral(x: np.ndarray, period: np.ndarray | float, width: np.ndarray | float) -> np.ndarray:
    """Integral from 0 to x of a pulse train that is 1 on [0, width) of every period."""
    cell = np.floor(x / period)
    return cell * width + np.minimum(x - cell * period, width)


def filtered_pulse(
    x: np.ndarray, period: np.ndarray | float, width: np.ndarray | float, footprint: np.ndarray
) -> np.ndarray:
    """Box-filtered pulse train (1 on [0, width) of every period), exact for a box filter of ``footprint``.

    Lines, stripes, windows and mortar use it: sharp up close, their mean duty cycle far away (no aliasing).
    """
    f = np.maximum(footprint, 1e-4)
    return (_pulse_integral(x + 0.5 * f, period, width) - _pulse_integral(x - 0.5 * f, period, width)) / f


def filtered_box(
    x: np.ndarray, lo: float | np.ndarray, hi: float | np.ndarray, footprint: np.ndarray
) -> np.ndarray:
    """Box-filtered indicator of lo <= x < hi."""
    f = np.maximum(footprint, 1e-4)
    a = np.clip(x - 0.5 * f, lo, hi)
    b = np.clip(x + 0.5 * f, lo, hi)
    return (b - a) / f


def mix(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear blend of colours ``a, b`` ((N,3) or (3,)) by ``t`` (N,)."""
    return a + (b - a) * t[:, None]
