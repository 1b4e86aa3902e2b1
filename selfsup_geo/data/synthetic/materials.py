"""Albedo shaders, one per material: functions of the world point, surface frame and pixel footprint only.

Each shader takes the hits of one material: ``pts`` (N,3) world points, ``face`` (N,) (box faces: 2 * axis +
(normal > 0), so 2 is a top face), ``uv`` (N,2) surface coordinates in metres (vertical faces: along the face,
height above the road), ``fp`` (N,) pixel footprint (metres) and ``p`` (N or 1, NUM_PARAMS) parameters (see
``scene``; one row broadcasts when all hits share a primitive), and returns the albedo (N,3), about [0, 1].
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import scene as S
from .textures import fbm, filtered_box, filtered_pulse, hash2, mix, value_noise

_WHITE_PAINT = np.array([0.82, 0.82, 0.8], np.float32)
_MORTAR = np.array([0.7, 0.68, 0.64], np.float32)
_TYRE = np.array([0.05, 0.05, 0.05], np.float32)
_ROOF = np.array([0.3, 0.29, 0.28], np.float32)

Shader = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def _seed(p: np.ndarray) -> np.ndarray:
    return p[:, 6].astype(np.int64)


def _top(face: np.ndarray) -> np.ndarray:
    return (face == 2) | (face == 3)


def road(pts, face, uv, fp, p):
    """Asphalt with multi-octave grain, large uniform patches (fresh asphalt) and lane markings."""
    x, z, seed = uv[:, 0], uv[:, 1], _seed(p)
    grain = fbm(x, z, fp, seed, wavelength=1.5, octaves=5)
    # Patch mask: very low-frequency noise thresholded with a soft (metres wide) edge.
    patch = np.clip((value_noise(x / 16.0, z / 16.0, seed + 1) - (1.0 - p[:, 9])) / 0.08, 0.0, 1.0)
    amp = p[:, 10] * (1.0 - 0.95 * patch)
    colour = mix(p[:, 0:3], p[:, 3:6], patch) * (1.0 + amp * grain)[:, None]
    centre = filtered_box(x, -0.06, 0.06, fp)
    centre = np.where(p[:, 7] > 0, centre * filtered_pulse(z, 9.0, 3.0, fp), centre)
    edge = filtered_box(np.abs(x) - p[:, 8], -0.075, 0.075, fp)
    return mix(colour, _WHITE_PAINT, 0.9 * np.maximum(centre, edge))


def pavement(pts, face, uv, fp, p):
    """Paving slabs with grout lines and a kerb-stone strip on top; kerb stone on the sides."""
    x, z, size = pts[:, 0], pts[:, 2], p[:, 8]
    tone = p[:, 0:3] * (1.0 + 0.5 * fbm(x, z, fp, _seed(p), wavelength=1.6, octaves=5))[:, None]
    grout = 1.0 - (1.0 - filtered_pulse(x, size, 0.02, fp)) * (1.0 - filtered_pulse(z, size, 0.02, fp))
    top = mix(tone, 0.7 * tone, grout)
    kerb_strip = filtered_box(np.abs(x) - p[:, 7], 0.0, 0.2, fp)
    kerb = (
        p[:, 3:6]
        * (1.0 + 0.4 * fbm(uv[:, 0], uv[:, 1], fp, _seed(p) + 7, wavelength=0.5, octaves=3))[:, None]
    )
    top = mix(top, kerb, kerb_strip)
    return np.where(_top(face)[:, None], top, kerb)


def facade(pts, face, uv, fp, p):
    """Plaster, brick or concrete-panel walls with a grid of windows (one glass tone per window); grey roofs."""
    u, h = uv[:, 0], uv[:, 1]
    p = np.broadcast_to(p, (len(u), p.shape[1]))
    seed = _seed(p)
    wall = np.empty((len(u), 3), np.float32)
    for style in np.unique(p[:, 7]):
        s = np.nonzero(p[:, 7] == style)[0]
        wall[s] = _WALLS[int(style)](u[s], h[s], fp[s], seed[s], p[s, 0:3])
    pu, pv, fu, fv, height = p[:, 8], p[:, 9], p[:, 10], p[:, 11], p[:, 12]
    win = (
        filtered_pulse(u, pu, fu * pu, fp)
        * filtered_pulse(h - 0.8, pv, fv * pv, fp)
        * filtered_box(h, 1.0, height - 0.6, fp)
    )
    w = np.flatnonzero(win > 0)  # glass: a tone per window plus a smooth sweep of reflections
    pw = p[w]
    cell = hash2(
        np.floor(u[w] / pw[:, 8]).astype(np.int64), np.floor(h[w] / pw[:, 9]).astype(np.int64), seed[w]
    )
    sweep = fbm(u[w], h[w], fp[w], seed[w] + 3, wavelength=4.0, octaves=2)
    wall[w] = mix(wall[w], pw[:, 3:6] * (0.75 + 0.5 * cell + 0.4 * sweep)[:, None], win[w])
    return np.where(_top(face)[:, None], _ROOF, wall)


def _plaster(u, h, fp, seed, colour):
    return colour * (1.0 + 0.3 * fbm(u, h, fp, seed, wavelength=3.0, octaves=4))[:, None]


def _bricks(u, h, fp, seed, colour):
    row_shift = 0.12 * (np.floor(h / 0.075) % 2)
    mortar = 1.0 - (1.0 - filtered_pulse(h, 0.075, 0.012, fp)) * (
        1.0 - filtered_pulse(u + row_shift, 0.24, 0.012, fp)
    )
    tone = colour * (1.0 + 0.6 * fbm(u, h, fp, seed, wavelength=1.0, octaves=4))[:, None]
    return mix(tone, _MORTAR, 0.8 * mortar)


def _panels(u, h, fp, seed, colour):
    grooves = np.maximum(filtered_pulse(u, 1.5, 0.03, fp), filtered_pulse(h, 1.5, 0.03, fp))
    return (
        colour
        * ((1.0 + 0.5 * fbm(u, h, fp, seed, wavelength=1.5, octaves=4)) * (1.0 - 0.35 * grooves))[:, None]
    )


_WALLS = (_plaster, _bricks, _panels)  # indexed by the FACADE style parameter


def car(pts, face, uv, fp, p):
    """Painted body with a dark band at wheel height."""
    band = filtered_box(uv[:, 1], -1.0, 0.32, fp)
    return np.where(_top(face)[:, None], p[:, 0:3], mix(p[:, 0:3], _TYRE, np.where(_top(face), 0.0, band)))


def cabin(pts, face, uv, fp, p):
    """Glass all round with three pillars along each side; painted roof."""
    lc = p[:, 7]
    pillars = filtered_pulse(uv[:, 0] + 0.5 * lc + 0.05, 0.5 * lc, 0.1, fp)
    return np.where(_top(face)[:, None], p[:, 3:6], mix(p[:, 0:3], p[:, 3:6], pillars))


def _grain(amount: float, wavelength: float, octaves: int) -> Shader:
    def shade(pts, face, uv, fp, p):
        n = fbm(uv[:, 0], uv[:, 1], fp, _seed(p), wavelength=wavelength, octaves=octaves)
        return p[:, 0:3] * (1.0 + amount * n)[:, None]

    return shade


def sign(pts, face, uv, fp, p):
    """Uniform board colour on its faces, grey rim."""
    return np.where(((face == 4) | (face == 5))[:, None], p[:, 0:3], p[:, 3:6])


def foliage(pts, face, uv, fp, p):
    """High-contrast leafy noise; two projections so it varies over curved canopies in every direction."""
    seed = _seed(p)
    n = fbm(pts[:, 0], pts[:, 1], fp, seed, 0.8, 4) + fbm(pts[:, 2], pts[:, 1] + 31.0, fp, seed + 1, 0.8, 4)
    return p[:, 0:3] * (1.0 + 1.0 * n)[:, None]


SHADERS: dict[int, Shader] = {
    S.ROAD: road,
    S.PAVEMENT: pavement,
    S.FACADE: facade,
    S.CAR: car,
    S.CABIN: cabin,
    S.METAL: _grain(0.3, 0.5, 3),
    S.SIGN: sign,
    S.BARK: _grain(0.8, 0.3, 3),
    S.FOLIAGE: foliage,
    S.STONE: _grain(0.6, 0.6, 4),
}
