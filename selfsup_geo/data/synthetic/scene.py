"""Procedural street scenes: a scene-wide layout plus independent 12 m blocks of street furniture.

A block's content is a pure function of (scene key, block number), so any stretch of a street can be generated on
its own and overlapping stretches agree: a drive is an endless street. World frame as in ``raycast``: x across the
street (street centre line at x = 0), y down (road at y = 0), z along the street.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .camera import Trajectory
from .raycast import BOX, CYLINDER, PLANE, SPHERE, Primitives

BLOCK_LENGTH = 12.0  # m of street per block
_BLOCK_OFFSET = 1 << 20  # keeps block numbers non-negative for SeedSequence
_ENDLESS = 1e5  # m, half length of the pavements
_DEG = math.pi / 180.0

# Materials (shaders in ``materials``) and the layout of their parameter vector.
# PLAIN is no material a block draws: ``plain.paint_plain`` gives it to a share of the surfaces (one flat colour).
ROAD, PAVEMENT, FACADE, CAR, CABIN, METAL, SIGN, BARK, FOLIAGE, STONE, PLAIN = range(11)
NUM_MATERIALS = 11
NUM_PARAMS = 13  # [0:3] colour A, [3:6] colour B, [6] texture seed, [7:13] material-specific scalars

_WALLS = np.array(
    [
        [0.86, 0.80, 0.68],  # cream
        [0.88, 0.87, 0.84],  # white
        [0.80, 0.64, 0.42],  # ochre
        [0.62, 0.62, 0.60],  # grey
        [0.84, 0.70, 0.64],  # pale pink
        [0.70, 0.76, 0.70],  # pale green
    ]
)
_BRICKS = np.array([[0.55, 0.30, 0.22], [0.45, 0.26, 0.20], [0.66, 0.44, 0.32]])
_PAINT = np.array(
    [
        [0.90, 0.90, 0.90],
        [0.70, 0.71, 0.73],
        [0.08, 0.08, 0.09],
        [0.60, 0.08, 0.07],
        [0.10, 0.20, 0.50],
        [0.30, 0.32, 0.34],
        [0.20, 0.35, 0.25],
        [0.75, 0.65, 0.20],
    ]
)
_SIGNS = np.array([[0.10, 0.25, 0.70], [0.85, 0.85, 0.85], [0.75, 0.10, 0.10], [0.90, 0.75, 0.10]])


@dataclass(frozen=True)
class StreetLayout:
    """Scene-wide parameters: street cross-section, lighting and the ego drive.

    road_half_width: kerbs at x = +-road_half_width. pavement: widths (left, right). parking: kerb-side parking
    lane (left, right). sun: unit vector towards the sun (world; y < 0 is up).
    """

    road_half_width: float
    kerb_height: float
    pavement: tuple[float, float]
    parking: tuple[bool, bool]
    lane_x: float
    sun: np.ndarray
    ambient: float
    road: np.ndarray  # ROAD parameter vector (NUM_PARAMS,)
    paving: np.ndarray  # PAVEMENT parameter vector
    trajectory: Trajectory

    @staticmethod
    def sample(key: Sequence[int]) -> StreetLayout:
        rng = np.random.default_rng([*key, 0])
        w = rng.uniform(5.0, 8.5)
        parking = (bool(rng.random() < 0.5 and w > 6.0), bool(rng.random() < 0.7 and w > 6.0))
        right_edge = w - (2.2 if parking[1] else 0.0)
        lane_x = right_edge - rng.uniform(1.6, 1.9)  # right-hand traffic, ego in the kerb-side lane
        el, az = rng.uniform(30, 65) * _DEG, rng.uniform(0, 2 * math.pi)
        sun = np.array([math.cos(el) * math.sin(az), -math.sin(el), math.cos(el) * math.cos(az)])
        road = np.zeros(NUM_PARAMS)
        road[0:3] = rng.uniform(0.26, 0.36) * np.array([1.0, 1.0, 1.02])
        road[3:6] = road[0:3] * rng.uniform(0.75, 0.9)  # fresh, uniform asphalt patches
        road[6] = rng.integers(1 << 24)
        road[7] = float(rng.random() < 0.6)  # dashed (1) or solid (0) centre line
        road[8] = right_edge - 0.25  # |x| of the solid edge lines
        road[9] = rng.uniform(0.15, 0.4)  # fraction of road covered by uniform patches
        road[10] = rng.uniform(0.6, 1.0)  # asphalt texture amplitude
        paving = np.zeros(NUM_PARAMS)
        paving[0:3] = rng.uniform(0.5, 0.7) * np.array([1.0, rng.uniform(0.9, 1.0), rng.uniform(0.8, 1.0)])
        paving[3:6] = rng.uniform(0.6, 0.75)  # kerb stone
        paving[6] = rng.integers(1 << 24)
        paving[7] = w
        paving[8] = rng.uniform(0.3, 0.5)  # slab size
        return StreetLayout(
            road_half_width=w,
            kerb_height=rng.uniform(0.1, 0.18),
            pavement=(rng.uniform(2.5, 5.0), rng.uniform(2.5, 5.0)),
            parking=parking,
            lane_x=lane_x,
            sun=sun,
            ambient=rng.uniform(0.4, 0.55),
            road=road,
            paving=paving,
            trajectory=Trajectory.sample(rng, lane_x),
        )


class _Builder:
    """Collects primitives row by row, then packs them into ``Primitives``."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, kind: int, center, half, yaw: float, material: int, params) -> None:
        self.rows.append((kind, center, half, yaw, material, params))

    def box(self, center, half, yaw: float, material: int, params) -> None:
        self.add(BOX, center, half, yaw, material, params)

    def build(self) -> Primitives:
        if not self.rows:
            return Primitives(
                np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64),
                np.zeros((0, NUM_PARAMS), np.float32),
            )  # fmt: skip
        kind, center, half, yaw, material, params = zip(*self.rows)
        return Primitives(
            np.array(kind, np.int64), np.array(center, np.float64), np.array(half, np.float64),
            np.array(yaw, np.float64), np.array(material, np.int64), np.array(params, np.float32),
        )  # fmt: skip


def _uniform(rng: np.random.Generator, low: float, high: float) -> float:
    """``rng.uniform(low, high)``: the same value from the same draw (numpy computes low + (high - low) * u with
    u = ``rng.random()``), at a third of the cost of the call (a block makes hundreds)."""
    return low + (high - low) * rng.random()


def _params(rng: np.random.Generator, a, b=(0.0, 0.0, 0.0), *scalars: float) -> list:
    """A parameter row (NUM_PARAMS values; a list: ``_Builder.build`` packs the rows into one float32 array)."""
    p = [*a, *b, rng.integers(1 << 24), *scalars]
    return p + [0.0] * (NUM_PARAMS - len(p))


def _jitter(rng: np.random.Generator, colour: np.ndarray, amount: float = 0.06) -> np.ndarray:
    # np.minimum / np.maximum: the values of np.clip without its Python-level overhead (a scene makes hundreds).
    low, high = 1 - amount, 1 + amount  # rng.uniform(low, high, 3), as in ``_uniform``
    return np.minimum(np.maximum(colour * (low + (high - low) * rng.random(3)), 0.0), 1.0)


def street_base(layout: StreetLayout) -> Primitives:
    """Road plane and both pavements (raised slabs whose road-side faces are the kerbs), endless along z."""
    b = _Builder()
    b.add(PLANE, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, ROAD, layout.road)
    w, k = layout.road_half_width, layout.kerb_height
    for side in (-1, 1):
        # The slab runs far out so that gaps between buildings show ground, not a hole to the sky.
        b.box((side * (w + 40.0), 0.5 * (0.5 - k), 0.0), (40.0, 0.5 * (0.5 + k), _ENDLESS), 0.0, PAVEMENT,
              layout.paving)  # fmt: skip
    return b.build()


def generate_block(
    layout: StreetLayout, key: Sequence[int], block: int, road_cars: list[tuple[int, int]] | None = None
) -> Primitives:
    """Street furniture of block ``block`` (z in [12 block, 12 block + 12)): buildings, cars, trees, poles.

    ``road_cars``, if given, gets the rows [start, end) of the block's car standing in the oncoming lane (if any):
    the one that ``traffic`` may set driving. The primitives are the same with or without it.
    """
    rng = np.random.default_rng([*key, 1, block + _BLOCK_OFFSET])
    b = _Builder()
    z0 = block * BLOCK_LENGTH
    for side in (-1, 1):
        i = 0 if side < 0 else 1
        pav_edge = layout.road_half_width + layout.pavement[i]
        setback = _building(b, rng, layout, side, z0, pav_edge, 0.0)
        if rng.random() < 0.5:
            _building(b, rng, layout, side, z0, pav_edge, setback + _uniform(rng, 8.0, 20.0))
        if rng.random() < 0.4:
            _tree(b, rng, layout, side, z0 + _uniform(rng, 0, BLOCK_LENGTH))
        if rng.random() < 0.4:
            _pole(b, rng, layout, side, z0 + _uniform(rng, 0, BLOCK_LENGTH))
        if layout.parking[i]:
            for slot in range(2):
                if rng.random() < 0.55:
                    x = side * (layout.road_half_width - 1.1 + _uniform(rng, -0.1, 0.1))
                    _car(b, rng, x, z0 + (slot + 0.5) * BLOCK_LENGTH / 2 + _uniform(rng, -0.8, 0.8))
    oncoming = layout.lane_x - _uniform(rng, 3.1, 3.4)
    left_limit = -layout.road_half_width + (2.2 if layout.parking[0] else 0.0)
    if oncoming - 1.0 > left_limit and rng.random() < 0.3:
        start = len(b.rows)
        _car(b, rng, oncoming, z0 + _uniform(rng, 0, BLOCK_LENGTH))
        if road_cars is not None:
            road_cars.append((start, len(b.rows)))
    return b.build()


def _building(
    b: _Builder, rng, layout: StreetLayout, side: int, z0: float, pav_edge: float, setback: float
) -> float:
    """Add a facade box (or nothing, leaving a gap) and return its set-back from the pavement edge.

    ``setback`` > 0 asks for a larger, taller building in the second row at that set-back.
    """
    behind = setback > 0
    if not behind and rng.random() < 0.15:
        return 0.0
    if not behind:
        setback = 0.0 if rng.random() < 0.5 else _uniform(rng, 0.5, 5.0)
    length = _uniform(rng, 6.0, BLOCK_LENGTH - 0.5) * (1.4 if behind else 1.0)
    depth, height = _uniform(rng, 8.0, 14.0), _uniform(rng, 5.0, 22.0) * (1.3 if behind else 1.0)
    if behind or rng.random() < 0.55:  # slanted facades, not only parallel to the street
        yaw = _uniform(rng, -40.0, 40.0) * _DEG
    else:
        yaw = rng.normal(0.0, 2.0) * _DEG
    zc = z0 + 0.5 * BLOCK_LENGTH + _uniform(rng, -0.5, 0.5) * max(BLOCK_LENGTH - length, 0.0)
    half = np.array([0.5 * depth, 0.5 * height, 0.5 * length])
    # Push the rotated footprint out until its nearest corner is behind the building line.
    c, s = math.cos(yaw), math.sin(yaw)
    reach = abs(c) * half[0] + abs(s) * half[2]
    xc = side * (pav_edge + setback + reach)
    style = rng.integers(3)  # plaster, brick, concrete panels
    wall = _jitter(
        rng, _BRICKS[rng.integers(len(_BRICKS))] if style == 1 else _WALLS[rng.integers(len(_WALLS))]
    )
    glass = np.array([0.16, 0.19, 0.24]) * _uniform(rng, 0.8, 1.4)
    has_windows = rng.random() < 0.85  # blank walls: large low-texture areas
    params = _params(
        rng, wall, glass, style, _uniform(rng, 1.8, 3.5), _uniform(rng, 2.8, 3.6),
        _uniform(rng, 0.35, 0.6) if has_windows else 0.0, _uniform(rng, 0.4, 0.6), height,
    )  # fmt: skip
    b.box((xc, -half[1], zc), half, yaw, FACADE, params)
    if not behind and setback > 1.0 and rng.random() < 0.4:
        material = FOLIAGE if rng.random() < 0.6 else STONE
        colour = np.array([0.22, 0.38, 0.16]) if material == FOLIAGE else np.array([0.55, 0.53, 0.5])
        hh = _uniform(rng, 0.3, 0.7)
        b.box((side * (pav_edge + 0.3), -layout.kerb_height - hh, zc), (0.25, hh, 0.5 * length), 0.0, material,
              _params(rng, _jitter(rng, colour)))  # fmt: skip
    return setback


def _tree(b: _Builder, rng, layout: StreetLayout, side: int, z: float) -> None:
    x = side * (layout.road_half_width + _uniform(rng, 0.8, 1.3))
    trunk_h, r = _uniform(rng, 2.2, 3.5), _uniform(rng, 1.3, 2.3)
    base = -layout.kerb_height
    trunk_r = _uniform(rng, 0.12, 0.2)
    b.add(CYLINDER, (x, base - 0.5 * trunk_h, z), (trunk_r, 0.5 * trunk_h, trunk_r), 0.0, BARK,
          _params(rng, _jitter(rng, np.array([0.33, 0.25, 0.18]))))  # fmt: skip
    green = _jitter(rng, np.array([0.25, 0.42, 0.16]), 0.15)
    b.add(SPHERE, (x + side * 0.3, base - trunk_h - 0.7 * r, z), (r, r, r), 0.0, FOLIAGE,
          _params(rng, green))  # fmt: skip


def _pole(b: _Builder, rng, layout: StreetLayout, side: int, z: float) -> None:
    x = side * (layout.road_half_width + 0.4)
    base = -layout.kerb_height
    metal = _params(rng, _jitter(rng, np.array([0.42, 0.43, 0.45])))
    if rng.random() < 0.5:  # street light with an arm over the road
        h = _uniform(rng, 6.0, 8.0)
        b.add(CYLINDER, (x, base - 0.5 * h, z), (0.08, 0.5 * h, 0.08), 0.0, METAL, metal)
        b.box((x - side * 0.8, base - h + 0.05, z), (0.8, 0.05, 0.05), 0.0, METAL, metal)
        b.box((x - side * 1.5, base - h + 0.12, z), (0.25, 0.07, 0.12), 0.0, METAL, metal)
    else:  # traffic sign facing the traffic, slightly turned
        h = _uniform(rng, 2.2, 2.8)
        b.add(CYLINDER, (x, base - 0.5 * h, z), (0.04, 0.5 * h, 0.04), 0.0, METAL, metal)
        size = _uniform(rng, 0.3, 0.4)
        b.box((x, base - h - size, z - 0.06), (size, size, 0.02), _uniform(rng, -25, 25) * _DEG, SIGN,
              _params(rng, _SIGNS[rng.integers(len(_SIGNS))], (0.9, 0.9, 0.9)))  # fmt: skip


def _car(b: _Builder, rng, x: float, z: float) -> None:
    """A car (body + cabin) or a van (tall body), aligned with the street up to a few degrees."""
    yaw = rng.normal(0.0, 2.0) * _DEG
    length, width = _uniform(rng, 3.8, 4.8), _uniform(rng, 1.7, 1.9)
    paint = _jitter(rng, _PAINT[rng.integers(len(_PAINT))], 0.04)
    van = rng.random() < 0.2
    hb = _uniform(rng, 1.8, 2.1) if van else _uniform(rng, 0.8, 0.95)
    b.box((x, -0.5 * hb, z), (0.5 * width, 0.5 * hb, 0.5 * length), yaw, CAR, _params(rng, paint))
    if van:
        return
    hc, lc = _uniform(rng, 0.45, 0.6), length * _uniform(rng, 0.45, 0.6)
    dz = _uniform(rng, -0.1, 0.05) * length
    glass = np.array([0.12, 0.14, 0.17]) * _uniform(rng, 0.8, 1.3)
    b.box((x + math.sin(yaw) * dz, -hb - 0.5 * hc, z + math.cos(yaw) * dz), (0.45 * width, 0.5 * hc, 0.5 * lc),
          yaw, CABIN, _params(rng, glass, paint, lc))  # fmt: skip
