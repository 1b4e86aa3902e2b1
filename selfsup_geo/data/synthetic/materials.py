"""Albedo shaders, one per material: functions of the world point, surface frame and pixel footprint only.

A shader takes the ``Hits`` of one material (one facade style for facades): ``pts`` (N,3) world points, ``face``
(N,) (box faces: 2 * axis + (normal > 0), so 2 is a top face), ``uv`` (N,2) surface coordinates in metres (vertical
faces: along the face, height above the road), ``fp`` (N,) pixel footprint (metres) and ``p`` the primitives'
parameters (``Params``, see ``scene``; scalars when all hits share a primitive).

Shaders are generators: they yield the fractal-noise requests (``Fbm``) they need, receive the values and return
the albedo channel-major, (3,N), about [0, 1] (numpy broadcasts (3,N) by (N,) in long inner loops; (N,3) by (N,1)
runs in loops of 3, some 20x slower). ``shading.shade_groups`` runs the shaders of a whole view together, so that
all their noise is evaluated in one ``NoiseBatch``; ``shading.SHADERS`` wraps them as plain functions for
``render.render``.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Sequence

import numpy as np

from ... import kernels
from . import scene as S
from .hits import Hits
from .textures import Fbm, filtered_box, filtered_pulse, hash2, value_noise

# Colours as (3, 1) columns: shaders work channel-major, (3, N), which keeps numpy's inner loops long.
_WHITE_PAINT = np.array([0.82, 0.82, 0.8], np.float32)[:, None]
_MORTAR = np.array([0.7, 0.68, 0.64], np.float32)[:, None]
_TYRE = np.array([0.05, 0.05, 0.05], np.float32)[:, None]
_ROOF = np.array([0.3, 0.29, 0.28], np.float32)[:, None]

Shader = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


ShaderGen = Generator[Sequence[Fbm], Sequence[np.ndarray], np.ndarray]


def _kernel(name: str, *args) -> np.ndarray:
    """Run ``selfsup_geo.kernels.shaders.<name>`` (numba, imported on first use) on the calling thread."""
    from ...kernels import shaders

    with kernels.launch():  # one thread: the renderer runs in one process per core
        return getattr(shaders, name)(*args)


def mix(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear blend of channel-major colours ``a, b`` ((3,N) or (3,1)) by ``t`` (N,): a + (b - a) t, (3,N)."""
    out = b - a
    out = out * t if out.shape[1] != len(t) else np.multiply(out, t, out=out)
    out += a
    return out


def _top(face: np.ndarray) -> np.ndarray:
    return (face == 2) | (face == 3)


def road(h: Hits) -> ShaderGen:
    """Asphalt with multi-octave grain, large uniform patches (fresh asphalt) and lane markings."""
    x, z, fp, p = h.uv[:, 0], h.uv[:, 1], h.fp, h.p
    seed = p.seed()
    (grain,) = yield (Fbm(x, z, fp, seed, wavelength=1.5, octaves=5),)
    if kernels.numba_enabled():  # what follows, as one pass (bit for bit)
        return _kernel("road_albedo", x, z, fp, grain, p.table_t, p.indices(len(fp)))
    # Patch mask: very low-frequency noise thresholded with a soft (metres wide) edge.
    patch = value_noise(x / 16.0, z / 16.0, seed + 1)
    patch -= 1.0 - p.col(9)
    patch /= 0.08
    np.clip(patch, 0.0, 1.0, out=patch)
    amp = p.col(10) * (1.0 - 0.95 * patch)
    colour = mix(p.rgb(0), p.rgb(3), patch)
    amp *= grain
    amp += 1.0
    colour *= amp
    centre = filtered_box(x, -0.06, 0.06, fp)
    if not p.single:
        centre = np.where(p.col(7) > 0, centre * filtered_pulse(z, 9.0, 3.0, fp), centre)
    elif p.col(7) > 0:  # dashed centre line
        centre *= filtered_pulse(z, 9.0, 3.0, fp)
    edge = filtered_box(np.abs(x) - p.col(8), -0.075, 0.075, fp)
    np.maximum(centre, edge, out=centre)
    centre *= 0.9
    return mix(colour, _WHITE_PAINT, centre)


def pavement(h: Hits) -> ShaderGen:
    """Paving slabs with grout lines and a kerb-stone strip on top; kerb stone on the sides."""
    x, z, fp, p = h.pts[:, 0], h.pts[:, 2], h.fp, h.p
    top = _top(h.face)
    kerb_strip = filtered_box(np.abs(x) - p.col(7), 0.0, 0.2, fp)
    # Kerb stone is seen on the sides and along the strip: elsewhere on top it is mixed in with weight 0 (exactly
    # the slab colour whatever it is), so its noise is only evaluated where it shows.
    kerb_px = np.flatnonzero(~top | (kerb_strip > 0))
    seed = p.seed()
    seed_k = seed[kerb_px] if np.ndim(seed) else seed
    tone_n, kerb_n = yield (
        Fbm(x, z, fp, seed, wavelength=1.6, octaves=5),
        Fbm(h.uv[kerb_px, 0], h.uv[kerb_px, 1], fp[kerb_px], seed_k + 7, wavelength=0.5, octaves=3),
    )
    if kernels.numba_enabled():  # what follows, as one pass (bit for bit)
        return _kernel("pavement_albedo", x, z, fp, top, kerb_strip, tone_n, kerb_px, kerb_n, p.table_t,
                       p.indices(len(fp)))
    size = p.col(8)
    tone_n *= 0.5
    tone_n += 1.0
    tone = p.rgb(0) * tone_n
    grout = 1.0 - (1.0 - filtered_pulse(x, size, 0.02, fp)) * (1.0 - filtered_pulse(z, size, 0.02, fp))
    slab = mix(tone, 0.7 * tone, grout)
    k = np.zeros(len(x), np.float32)
    k[kerb_px] = 0.4 * kerb_n
    k += 1.0
    kerb = p.rgb(3) * k
    slab = mix(slab, kerb, kerb_strip)
    return np.where(top, slab, kerb)


def _facade(style: int) -> Callable[[Hits], ShaderGen]:
    """Plaster, brick or concrete-panel walls with a grid of windows (one glass tone per window); grey roofs."""

    def shade(h: Hits) -> ShaderGen:
        u, hh, fp, p = h.uv[:, 0], h.uv[:, 1], h.fp, h.p
        seed = p.seed()
        fast = kernels.numba_enabled()  # the passes below as two kernels (bit for bit), reading the table directly
        if fast:
            win = _kernel("facade_windows", u, hh, fp, p.table_t, p.indices(len(fp)))
        else:
            pu, pv, fu, fv, height = p.col(8), p.col(9), p.col(10), p.col(11), p.col(12)
            win = filtered_pulse(u, pu, fu * pu, fp)
            win *= filtered_pulse(hh - 0.8, pv, fv * pv, fp)
            win *= filtered_box(hh, 1.0, height - 0.6, fp)
        w = np.flatnonzero(win > 0)  # glass: a tone per window plus a smooth sweep of reflections
        at_w = (lambda a: a[w]) if not p.single else (lambda a: a)
        seed_w = at_w(seed)
        wavelength, octaves = _WALL_NOISE[style]
        noise, sweep = yield (
            Fbm(u, hh, fp, seed, wavelength=wavelength, octaves=octaves),
            Fbm(u[w], hh[w], fp[w], seed_w + 3, wavelength=4.0, octaves=2),
        )
        if fast:
            return _kernel("facade_albedo", style, u, hh, fp, noise, p.table_t, p.indices(len(fp)), w, sweep, win,
                           h.face)
        wall = _WALLS[style](u, hh, fp, noise, p.rgb(0))
        cell = hash2(
            np.floor(u[w] / at_w(pu)).astype(np.int64), np.floor(hh[w] / at_w(pv)).astype(np.int64), seed_w
        )
        cell *= 0.5
        cell += 0.75
        cell += 0.4 * sweep
        glass, weight = p.rgb(3, at=w), win[w]
        for i in range(3):  # mix(wall, glass * cell, win) on the window hits, row by row (1-D gathers)
            row = wall[i]
            tone = glass[i] * cell
            under = row[w]
            tone -= under
            tone *= weight
            tone += under
            row[w] = tone
        roof = np.flatnonzero(_top(h.face))  # np.where(top, _ROOF, wall), in place: roofs are rarely seen
        if len(roof):
            wall[:, roof] = _ROOF
        return wall

    return shade


def _plaster(u, h, fp, noise, colour):
    noise *= 0.3
    noise += 1.0
    return colour * noise


def _bricks(u, h, fp, noise, colour):
    row_shift = 0.12 * (np.floor(h / 0.075) % 2)
    mortar = 1.0 - (1.0 - filtered_pulse(h, 0.075, 0.012, fp)) * (
        1.0 - filtered_pulse(u + row_shift, 0.24, 0.012, fp)
    )
    noise *= 0.6
    noise += 1.0
    mortar *= 0.8
    return mix(colour * noise, _MORTAR, mortar)


def _panels(u, h, fp, noise, colour):
    grooves = np.maximum(filtered_pulse(u, 1.5, 0.03, fp), filtered_pulse(h, 1.5, 0.03, fp))
    noise *= 0.5
    noise += 1.0
    noise *= 1.0 - 0.35 * grooves
    return colour * noise


_WALLS = (_plaster, _bricks, _panels)  # indexed by the FACADE style parameter
_WALL_NOISE = ((3.0, 4), (1.0, 4), (1.5, 4))  # (wavelength, octaves) of each style's wall noise
FACADE_STYLES = len(_WALLS)


def car(h: Hits) -> ShaderGen:
    """Painted body with a dark band at wheel height."""
    p, top = h.p, _top(h.face)
    band = filtered_box(h.uv[:, 1], -1.0, 0.32, h.fp)
    band[top] = 0.0
    return np.where(top, p.rgb(0), mix(p.rgb(0), _TYRE, band))
    yield  # a generator without noise requests


def cabin(h: Hits) -> ShaderGen:
    """Glass all round with three pillars along each side; painted roof."""
    p = h.p
    lc = p.col(7)
    pillars = filtered_pulse(h.uv[:, 0] + 0.5 * lc + 0.05, 0.5 * lc, 0.1, h.fp)
    return np.where(_top(h.face), p.rgb(3), mix(p.rgb(0), p.rgb(3), pillars))
    yield


def _grain(amount: float, wavelength: float, octaves: int) -> Callable[[Hits], ShaderGen]:
    def shade(h: Hits) -> ShaderGen:
        (n,) = yield (Fbm(h.uv[:, 0], h.uv[:, 1], h.fp, h.p.seed(), wavelength=wavelength, octaves=octaves),)
        n *= amount
        n += 1.0
        return h.p.rgb(0) * n

    return shade


def sign(h: Hits) -> ShaderGen:
    """Uniform board colour on its faces, grey rim."""
    return np.where((h.face == 4) | (h.face == 5), h.p.rgb(0), h.p.rgb(3))
    yield


def foliage(h: Hits) -> ShaderGen:
    """High-contrast leafy noise; two projections so it varies over curved canopies in every direction."""
    pts, fp, seed = h.pts, h.fp, h.p.seed()
    a, b = yield (
        Fbm(pts[:, 0], pts[:, 1], fp, seed, 0.8, 4),
        Fbm(pts[:, 2], pts[:, 1] + 31.0, fp, seed + 1, 0.8, 4),
    )
    a += b
    a += 1.0  # 1 + 1.0 * n
    return h.p.rgb(0) * a


def plain(h: Hits) -> ShaderGen:
    """One flat colour (colour A): a textureless surface (``plain.paint_plain``)."""
    return h.p.rgb(0) * np.ones(len(h.fp), np.float32)
    yield


SHADER_GENERATORS: dict[int, Callable[[Hits], ShaderGen]] = {
    S.ROAD: road,
    S.PAVEMENT: pavement,
    S.CAR: car,
    S.CABIN: cabin,
    S.METAL: _grain(0.3, 0.5, 3),
    S.SIGN: sign,
    S.BARK: _grain(0.8, 0.3, 3),
    S.FOLIAGE: foliage,
    S.STONE: _grain(0.6, 0.6, 4),
    S.PLAIN: plain,
}
FACADE_GENERATORS = tuple(_facade(style) for style in range(FACADE_STYLES))
