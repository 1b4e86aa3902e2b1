"""Procedural, band-limited, world-anchored textures (numpy, vectorised).

Every function maps surface coordinates in metres (fixed in the world, so every view of a surface agrees) and a
per-pixel ``footprint`` (the world size of one pixel on the surface, metres) to values. Detail finer than about two
footprints is faded to its mean: the textures are pre-filtered, which keeps bilinear warps between views accurate
and avoids aliasing without supersampling.

Only integer hashing, ``+ - * /`` and ``floor`` are used (no ``sin``/``exp`` on arrays), so results are
bit-identical wherever numpy's IEEE arithmetic is.

Speed: the fractal noise of a whole view is evaluated in one ``NoiseBatch`` (all shaders' requests concatenated,
one pass per octave), in place and in float32, and each octave only on the hits whose footprint it reaches (the
active sets of successive octaves are nested, so they shrink by compaction). The arithmetic is the same, operation
for operation, as the straightforward formulation (``fbm`` below documents it), so the values are bit-identical.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ... import kernels
from .patterns import filtered_box, filtered_pulse, mix  # noqa: F401 - importable from here too

_M1, _M2, _M3 = np.uint32(0x27D4EB2D), np.uint32(0x165667B1), np.uint32(0x9E3779B1)
_MIX = np.uint32(0x2C1B3C6D)
_S8, _S15, _S16 = np.uint32(8), np.uint32(15), np.uint32(16)
_TO_UNIT = np.float32(1.0 / (1 << 24))  # (hash >> 8) -> [0, 1)
_TO_SIGNED = np.float32(2.0 / (1 << 24))  # (hash >> 8) -> 2 * [0, 1), for 2 n - 1


def _mix32(h: np.ndarray) -> np.ndarray:
    """Finalise a uint32 hash (one xorshift-multiply-xorshift round) into float32 in [0, 1).

    One round is enough for noise lattices (no visible correlation) and half the cost of a full finaliser.
    """
    h = h ^ (h >> _S16)
    h *= _MIX
    h ^= h >> _S15
    return (h >> _S8).astype(np.float32) * _TO_UNIT


def _mix32_unscaled(h: np.ndarray) -> np.ndarray:
    """``_mix32(h) * 2**24`` (exact integers in float32), computed in place on ``h`` (clobbered)."""
    t = h >> _S16
    h ^= t
    h *= _MIX
    np.right_shift(h, _S15, out=t)
    h ^= t
    h >>= _S8
    return h.view(np.int32).astype(np.float32)  # < 2**24: int32 is the same value and converts faster


def _u32(x: np.ndarray) -> np.ndarray:
    return np.asarray(x).astype(np.int32).astype(np.uint32)  # wraps: negative lattice indices are fine


def seed_hash(seed: np.ndarray | int) -> np.ndarray:
    """The seed's share of a lattice hash, ``uint32(seed) * M3`` (wrapping), same shape as ``seed``."""
    return _u32(seed) * _M3


def hash2(ix: np.ndarray, iy: np.ndarray, seed: np.ndarray | int) -> np.ndarray:
    """Hash integer lattice points to float32 in [0, 1). ``ix, iy`` (N,) int; ``seed`` int or (N,) int."""
    return _mix32((_u32(ix) * _M1) ^ (_u32(iy) * _M2) ^ seed_hash(seed))


def _lattice_noise(x: np.ndarray, y: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``value_noise(x, y, seed) * 2**24`` for float32 ``x, y`` (fresh arrays, clobbered) and ``s = seed_hash(seed)``
    (a uint32 scalar or an array like ``x``).

    The same operations as ``value_noise``, in place; the 2**-24 scale of the hashes is left to the caller (scaling
    by a power of two commutes with rounding, so the result is bit-identical once scaled).
    """
    n = len(x)
    fx, fy = np.floor(x), np.floor(y)
    hu, hv = fx.astype(np.int32).view(np.uint32), fy.astype(np.int32).view(np.uint32)
    x -= fx  # fractions
    y -= fy
    for f, tmp in ((x, fx), (y, fy)):  # smoothstep f * f * (3 - 2 f), in place
        np.multiply(f, 2, out=tmp)
        np.subtract(3, tmp, out=tmp)
        f *= f
        f *= tmp
    # Hashes of the four corners (ix, iy), (ix+1, iy), (ix, iy+1), (ix+1, iy+1), finalised together.
    hu *= _M1
    hv *= _M2
    hv1 = hv + _M2
    hv ^= s
    hv1 ^= s
    h = np.empty((4, n), np.uint32)
    np.bitwise_xor(hu, hv, out=h[0])
    np.bitwise_xor(hu, hv1, out=h[2])
    hu += _M1
    np.bitwise_xor(hu, hv, out=h[1])
    np.bitwise_xor(hu, hv1, out=h[3])
    corner = _mix32_unscaled(h.reshape(-1)).reshape(4, n)
    a, b, c, d = corner
    b -= a  # top = a + (b - a) sx
    b *= x
    b += a
    d -= c  # bottom = c + (d - c) sx
    d *= x
    d += c
    d -= b  # top + (bottom - top) sy
    d *= y
    d += b
    return d


def value_noise(u: np.ndarray, v: np.ndarray, seed: np.ndarray | int) -> np.ndarray:
    """C1 value noise with unit lattice spacing. ``u, v`` (N,) -> (N,) float32 in [0, 1]."""
    u, v = np.asarray(u), np.asarray(v)
    if u.dtype != np.float32 or v.dtype != np.float32:  # fractions in the input's precision, then float32
        fu, fv = np.floor(u), np.floor(v)
        return _value_noise_split(fu, fv, (u - fu).astype(np.float32), (v - fv).astype(np.float32), seed)
    out = _lattice_noise(u.copy(), v.copy(), seed_hash(seed))
    out *= _TO_UNIT
    return out


def _value_noise_split(fu, fv, su, sv, seed) -> np.ndarray:
    """value_noise from lattice cells ``fu, fv`` and float32 fractions ``su, sv`` (inputs that are not float32)."""
    su = su * su * (3 - 2 * su)
    sv = sv * sv * (3 - 2 * sv)
    hu, hv, s = _u32(fu) * _M1, _u32(fv) * _M2, seed_hash(seed)
    hu1, hv1 = hu + _M1, (hv + _M2) ^ s
    hv ^= s
    a, b = _mix32(hu ^ hv), _mix32(hu1 ^ hv)
    c, d = _mix32(hu ^ hv1), _mix32(hu1 ^ hv1)
    top = a + (b - a) * su
    return top + (c + (d - c) * su - top) * sv


def octave_fade(wavelength: float, footprint: np.ndarray) -> np.ndarray:
    """Weight of detail of ``wavelength`` metres: 0 below 2 pixels, 1 above 4 pixels, linear between."""
    return np.clip(wavelength / (2.0 * footprint) - 1.0, 0.0, 1.0)


class Fbm(NamedTuple):
    """A request for ``fbm(u, v, footprint, seed, wavelength, octaves, gain)`` in a ``NoiseBatch``."""

    u: np.ndarray
    v: np.ndarray
    footprint: np.ndarray
    seed: np.ndarray | int
    wavelength: float
    octaves: int = 4
    gain: float = 0.6


class NoiseBatch:
    """Evaluates many ``Fbm`` requests together: per octave one pass over all hits that it reaches.

    ``add(request)`` returns a handle; ``run()`` evaluates everything and returns the results by handle, each
    bit-identical to ``fbm(*request)``.
    """

    def __init__(self) -> None:
        self.requests: list[Fbm] = []

    def add(self, request: Fbm) -> int:
        self.requests.append(request)
        return len(self.requests) - 1

    def run(self) -> list[np.ndarray]:
        results: list[np.ndarray | None] = [None] * len(self.requests)
        by_gain: dict[float, list[int]] = {}
        for i, r in enumerate(self.requests):
            by_gain.setdefault(float(r.gain), []).append(i)
        for gain, ids in by_gain.items():
            for i, out in zip(ids, _fbm_batch([self.requests[i] for i in ids], gain)):
                results[i] = out
        return results


def _fbm_batch(requests: list[Fbm], gain: float) -> list[np.ndarray]:
    sizes = [len(r.u) for r in requests]
    ends = np.cumsum(sizes)
    n, octaves = int(ends[-1]) if sizes else 0, max((r.octaves for r in requests), default=0)
    qu, qv, ratio = np.empty(n, np.float32), np.empty(n, np.float32), np.empty(n, np.float32)
    seeds = np.empty(n, np.uint32)
    counts = np.empty(n, np.int8) if any(r.octaves != octaves for r in requests) else None
    for r, b in zip(requests, ends):
        a = b - len(r.u)
        if a == b:
            continue
        # Octave k samples the lattice at u / (wavelength / 2**k) = 2**k (u / wavelength): exact scalings of one
        # division, and its fade wavelength / 2**k / (2 footprint) is ratio / 2**k, again exact.
        np.divide(r.u, r.wavelength, out=qu[a:b])
        np.divide(r.v, r.wavelength, out=qv[a:b])
        np.multiply(r.footprint, 2.0, out=ratio[a:b])
        np.divide(r.wavelength, ratio[a:b], out=ratio[a:b])
        seeds[a:b] = seed_hash(r.seed)
        if counts is not None:
            counts[a:b] = r.octaves
    total = _fbm_sum(qu, qv, ratio, seeds, octaves, gain, counts)
    out = []
    for r, b in zip(requests, ends):
        norm, amp = 0.0, 1.0
        for _ in range(r.octaves):
            norm, amp = norm + amp, amp * gain
        piece = total[b - len(r.u) : b]
        piece /= norm
        out.append(piece)
    return out


def _fbm_sum(qu, qv, ratio, seeds, octaves: int, gain: float, counts) -> np.ndarray:
    """sum_k w_k (2 n_k - 1) over the octaves, unnormalised (see ``fbm``).

    With numba (``selfsup_geo.kernels``) one pass per octave, bit for bit the numpy passes below (2-3x faster).

    qu, qv: coordinates in units of the first octave's wavelength; ratio: wavelength / (2 footprint); seeds:
    ``seed_hash`` per element; counts: octaves per element (None: ``octaves`` for all).

    Octave k has weight amp_k clip(ratio / 2**k - 1, 0, 1): it reaches an element iff ratio > 2**k (ratio / 2**k is
    exact), so the number of octaves that reach each element is known up front. Sorted by it (most first), the
    elements an octave reaches are a prefix: every octave works on contiguous slices, without gathers.
    """
    n = len(qu)
    if n and kernels.numba_enabled():
        from ...kernels.noise import fbm_sum

        out = np.empty(n, np.float32)
        seeds = np.broadcast_to(seeds, (n,)).astype(np.uint32, copy=False)
        counts = np.full(n, octaves, np.int8) if counts is None else counts.astype(np.int8, copy=False)
        with kernels.launch():  # one thread: the renderer runs in one process per core
            fbm_sum(qu, qv, ratio, seeds, int(octaves), float(gain), counts, out)
        return out
    reach = np.zeros(n, np.int8)
    for k in range(octaves):
        reach += ratio > float(2**k)
    if counts is not None:
        np.minimum(reach, counts, out=reach)
    order = np.argsort(-reach, kind="stable")
    # ends[octaves - k - 1]: the number of elements reached by more than k octaves.
    ends = np.cumsum(np.bincount(reach, minlength=octaves + 1)[::-1])
    qu, qv, ratio = qu[order], qv[order], ratio[order]
    if seeds.ndim:
        seeds = seeds[order]
    acc = np.zeros(n, np.float32)
    amp = 1.0
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(octaves):
            m = int(ends[octaves - k - 1])  # reached by more than k octaves
            if m == 0:
                break
            r = ratio[:m]
            if k:
                r *= 0.5
            w = r - 1.0  # octave_fade: clip(wavelength / (2 footprint) - 1, 0, 1), times the amplitude
            np.clip(w, 0.0, 1.0, out=w)
            w *= amp
            scale = float(2**k)
            x = qu[:m] * scale
            x += 17.3 * k  # offsetting each octave decorrelates the lattices (no visible grid alignment)
            y = qv[:m] * scale
            y -= 5.1 * k
            v = _lattice_noise(x, y, seeds[:m] if seeds.ndim else seeds)
            v *= _TO_SIGNED  # 2 n - 1
            v -= 1.0
            v *= w
            acc[:m] += v
            amp *= gain
    total = np.empty(n, np.float32)
    total[order] = acc
    return total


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
    ``u, v, footprint`` (N,) metres -> (N,) float32. In float32 throughout: octave k adds
    ``amp_k * octave_fade(lam_k, footprint) * (2 value_noise(u / lam_k + 17.3 k, v / lam_k - 5.1 k, seed) - 1)``
    where it is non-zero, and the sum is divided by sum_k amp_k.
    """
    batch = NoiseBatch()
    batch.add(Fbm(u, v, footprint, seed, wavelength, octaves, gain))
    return batch.run()[0]
