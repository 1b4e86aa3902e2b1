"""Scene primitives of the synthetic world: horizontal planes, yawed boxes, vertical cylinders (no caps) and
spheres, as a struct of arrays, and their analytic ray intersections.

World frame: x right across the street, y down (the road is the plane y = 0), z along the street.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

PLANE, BOX, CYLINDER, SPHERE = 0, 1, 2, 3
_EPS = 1e-4  # minimum hit distance (in ray-parameter units), avoids self-hits at the origin
_NEAR = 0.05  # near plane (m) for screen-rectangle culling
SURFACE_STRIDE = 8  # surface id = primitive * SURFACE_STRIDE + face
_SMALL_AREA = 1024  # pixels; primitives with smaller screen rectangles are intersected in batches


@dataclass
class Primitives:
    """Struct-of-arrays scene geometry, all in the world frame (metres).

    kind (M,) int: PLANE | BOX | CYLINDER | SPHERE
    center (M,3): box / sphere centre, cylinder axis midpoint; for a PLANE only center[1] (its y) is used
    half (M,3): box half extents (local frame); cylinder (r, half height, r); sphere (r, r, r)
    yaw (M,): rotation of a box about world y, local -> world p = c + Ry(yaw) p_l, Ry(a) z = (sin a, 0, cos a)
    material (M,) int and params (M,P) float32: what the shaders in ``materials`` read
    """

    kind: np.ndarray
    center: np.ndarray
    half: np.ndarray
    yaw: np.ndarray
    material: np.ndarray
    params: np.ndarray

    def __len__(self) -> int:
        return len(self.kind)

    @staticmethod
    def concat(parts: list[Primitives]) -> Primitives:
        return Primitives(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in Primitives.__dataclass_fields__)
        )

    def corners(self) -> np.ndarray:
        """Corners of each primitive's bounding box, (M,8,3); planes get NaN (unbounded)."""
        return self._corners.copy()

    # Derived per-primitive tables, computed once per scene and shared by all its views (the arrays above must not
    # be modified after the first render or query).
    @cached_property
    def _corners(self) -> np.ndarray:
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64)
        local = signs[None] * self.half[:, None, :]
        c, s = np.cos(self.yaw)[:, None], np.sin(self.yaw)[:, None]
        x = c * local[..., 0] + s * local[..., 2]
        z = -s * local[..., 0] + c * local[..., 2]
        out = np.stack([x, local[..., 1], z], -1) + self.center[:, None, :]
        out[self.kind == PLANE] = np.nan
        return out

    @cached_property
    def _cos_sin(self) -> tuple[np.ndarray, np.ndarray]:
        return np.cos(self.yaw), np.sin(self.yaw)

    @cached_property
    def _lists(self) -> tuple[list[int], list[list[float]], list[tuple[float, float]]]:
        """Python scalars for per-primitive loops: kinds, half sizes, (cos, sin) of the yaw (``math``, as the
        scalar ``hit_distance`` computes them)."""
        return self.kind.tolist(), self.half.tolist(), [(math.cos(a), math.sin(a)) for a in self.yaw.tolist()]

    @cached_property
    def _cos_sin_math(self) -> tuple[np.ndarray, np.ndarray]:
        """The yaw's cosines and sines as ``math`` computes them (``_lists``), as float64 arrays (numba kernels)."""
        yaw = self.yaw.tolist()
        return np.array([math.cos(a) for a in yaw], np.float64), np.array([math.sin(a) for a in yaw], np.float64)

    def _frame_tables(self, dtype) -> tuple[np.ndarray, ...]:
        """Centre x, y, z, half sizes x, y, z, cos and sin of the yaw, each (M,) contiguous in ``dtype`` (per-hit
        gathers with ``take``)."""
        tables = self.__dict__.setdefault("_frame_tables_by_dtype", {})
        key = np.dtype(dtype)
        if key not in tables:
            c, s = self._cos_sin
            columns = [*self.center.T, *self.half.T, c, s]
            tables[key] = tuple(np.ascontiguousarray(x, key) for x in columns)
        return tables[key]


def hit_distance(prims: Primitives, m: int, o: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray):
    """Ray parameter t of the first hit of rays o + t d with primitive m (inf where missed).

    o: (3,) shared origin or (N,3); dx, dy, dz: components of d, any (same) shape, d not necessarily unit.
    Returns t with the shape and dtype of dx, in d's units.
    """
    rel = o - prims.center[m]
    # Python floats for a shared origin keep float32 rays in float32 (numpy scalars would promote).
    rel = tuple(float(r) for r in rel) if rel.ndim == 1 else tuple(rel[:, i] for i in range(3))
    yaw = float(prims.yaw[m])
    half = tuple(float(e) for e in prims.half[m])
    return _intersect(prims.kind[m], rel, half, math.cos(yaw), math.sin(yaw), dx, dy, dz)


def _intersect(kind: int, o: tuple, half: tuple, cs, sn, dx, dy, dz) -> np.ndarray:
    """Elementwise ray / primitive intersection; every argument is a scalar or an array broadcasting with d.

    o = (ox, oy, oz): ray origin relative to the primitive's centre; half: its half sizes; (cs, sn): cos and sin
    of its yaw (boxes). Returns the nearest t > eps, inf where missed.
    """
    ox, oy, oz = o
    hx, hy, hz = half
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if kind == PLANE:
            t = -oy / dy
            return np.where(t > _EPS, t, np.inf)
        if kind == BOX:  # slabs in the box frame
            lx, lz = cs * ox - sn * oz, sn * ox + cs * oz
            near, far = None, None
            for lo, ld, e in ((lx, cs * dx - sn * dz, hx), (oy, dy, hy), (lz, sn * dx + cs * dz, hz)):
                inv = 1.0 / ld
                t1, t2 = (-e - lo) * inv, (e - lo) * inv
                a, b = np.minimum(t1, t2), np.maximum(t1, t2)
                near = a if near is None else np.maximum(near, a)
                far = b if far is None else np.minimum(far, b)
            return np.where((near <= far) & (near > _EPS), near, np.inf)
        if kind == CYLINDER:  # vertical axis, no caps
            a = dx * dx + dz * dz
            b = dx * ox + dz * oz
            disc = b * b - a * (ox * ox + oz * oz - hx * hx)
            t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
            return np.where((disc > 0) & (t > _EPS) & (np.abs(oy + t * dy) <= hy), t, np.inf)
        a = dx * dx + dy * dy + dz * dz  # SPHERE
        b = dx * ox + dy * oy + dz * oz
        disc = b * b - a * (ox * ox + oy * oy + oz * oz - hx * hx)
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
        return np.where((disc > 0) & (t > _EPS), t, np.inf)
