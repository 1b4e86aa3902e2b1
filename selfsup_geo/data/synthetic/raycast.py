"""Analytic ray casting against a small set of primitives (numpy, vectorised over rays).

World frame: x right across the street, y down (the road is the plane y = 0), z along the street.
Primitive kinds: horizontal planes, yawed boxes, vertical cylinders (no caps) and spheres. For every primitive the
rays are first culled (screen rectangle for images, bounding sphere for arbitrary rays), then intersected
analytically over all surviving rays at once; the nearest hit wins.
"""

from __future__ import annotations

import itertools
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


def screen_rects(prims: Primitives, world_to_cam: np.ndarray, K: np.ndarray, H: int, W: int) -> np.ndarray:
    """Pixel rectangles [v0, v1, u0, u1) that can see each primitive, (M,4) int; empty where culled.

    The bounding box is clipped against the near plane (corners in front plus edge/plane crossings), so the
    rectangle is conservative even for primitives that extend behind the camera. Pixel (v, u) looks along
    K^-1 (u, v, 1): integer pixel coordinates, as the geometry package warps.
    """
    return _screen_rects(prims, world_to_cam, K, H, W)[0]


_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8) if (i ^ j).bit_count() == 1])


def _screen_rects(prims: Primitives, world_to_cam: np.ndarray, K: np.ndarray, H: int, W: int):
    """``screen_rects`` and the smallest camera z of each primitive's bounding box (M,) (-inf for planes)."""
    R, t = world_to_cam[:3, :3], world_to_cam[:3, 3]
    pts = prims._corners @ R.T + t  # (M,8,3) camera frame
    p1, p2 = pts[:, _EDGES[:, 0]], pts[:, _EDGES[:, 1]]
    z1, z2 = p1[..., 2], p2[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (_NEAR - z1) / (z2 - z1)
        cross = p1 + s[..., None] * (p2 - p1)
        crosses = (z1 - _NEAR) * (z2 - _NEAR) < 0
        cand = np.concatenate([pts, cross], 1)
        ok = np.concatenate([pts[..., 2] >= _NEAR, crosses], 1)
        z = np.where(ok, cand[..., 2], 1.0)
        u = np.where(ok, K[0, 0] * cand[..., 0] / z + K[0, 2], np.inf)
        v = np.where(ok, K[1, 1] * cand[..., 1] / z + K[1, 2], np.inf)
        any_ok = ok.any(1)
        u0 = np.where(any_ok, np.floor(u.min(1)), 0)
        v0 = np.where(any_ok, np.floor(v.min(1)), 0)
        u[~ok] = -np.inf
        v[~ok] = -np.inf
        u1 = np.where(any_ok, np.ceil(u.max(1)) + 1, 0)
        v1 = np.where(any_ok, np.ceil(v.max(1)) + 1, 0)
        zmin = pts[..., 2].min(1)
    rects = np.stack([np.clip(v0, 0, H), np.clip(v1, 0, H), np.clip(u0, 0, W), np.clip(u1, 0, W)], 1)
    planes = prims.kind == PLANE
    rects[planes] = (0, H, 0, W)
    zmin[planes] = -np.inf
    return rects.astype(np.int64), zmin


def cast_image(
    prims: Primitives, world_to_cam: np.ndarray, K: np.ndarray, H: int, W: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cast one ray per pixel through integer pixel coordinates.

    Returns origin (3,) world, dirs (3,H*W) float32 world (planar: cheap per-component gathers) with camera-z
    component 1 (so t is z-depth), t (H*W,) float32 (inf for sky) and primitive index (H*W,) int (-1 for sky).

    Primitives are intersected in index order (the nearest hit wins, the first one on exact ties); a large one is
    skipped where the depth buffer already holds something nearer than its bounding box can be (occlusion culling,
    exact: it could not have won there).
    """
    origin, dirs, best_t, best_m = _cast(prims, world_to_cam, K, H, W)
    return origin, dirs.reshape(3, -1), best_t.ravel(), best_m.ravel().astype(np.int64)


def _cast(prims: Primitives, world_to_cam: np.ndarray, K: np.ndarray, H: int, W: int):
    """``cast_image`` with dirs (3,H,W), t (H,W) and the primitive index (H,W) int32."""
    R_c2w = world_to_cam[:3, :3].T
    origin = -R_c2w @ world_to_cam[:3, 3]
    # K^-1 (u, v, 1) is separable: x depends on the column only, y on the row only.
    x = ((np.arange(W) - K[0, 2]) / K[0, 0]).astype(np.float32)[None, :]
    y = ((np.arange(H) - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None]
    R = R_c2w.astype(np.float32)
    dirs = np.empty((3, H, W), np.float32)  # (3,H,W): row-contiguous views
    for i in range(3):
        np.add(R[i, 0] * x, R[i, 1] * y, out=dirs[i])
        dirs[i] += R[i, 2]
    best_t = np.full((H, W), np.inf, np.float32)
    best_m = np.full((H, W), -1, np.int32)
    rects, zmin = _screen_rects(prims, world_to_cam, K, H, W)
    area = np.maximum(rects[:, 1] - rects[:, 0], 0) * np.maximum(rects[:, 3] - rects[:, 2], 0)
    small = (area > 0) & (area <= _SMALL_AREA)
    kinds, halves, cos_sin = prims._lists
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for kind in np.unique(prims.kind[small]):
            _cast_batch(
                prims, np.flatnonzero(small & (prims.kind == kind)), rects, origin, dirs, best_t, best_m
            )
        large = np.flatnonzero(area > _SMALL_AREA)
        rels, bounds, lows = (
            (origin - prims.center[large]).tolist(),
            rects[large].tolist(),
            zmin[large].tolist(),
        )
        inv = None  # 1 / dirs over the whole image, made when first needed (shared by the boxes without yaw)
        for m, rel, (v0, v1, u0, u1), z_low in zip(large.tolist(), rels, bounds, lows):
            kind = kinds[m]
            if z_low > _NEAR:  # occlusion culling: keep the pixels where the primitive could still be nearest
                possible = best_t[v0:v1, u0:u1] > z_low * _CULL_MARGIN
                rows = possible.any(1)
                r0 = int(rows.argmax())
                if not rows[r0]:
                    continue
                cols = possible.any(0)
                c0 = int(cols.argmax())
                v0, v1, u0, u1 = (
                    v0 + r0,
                    v1 - int(rows[::-1].argmax()),
                    u0 + c0,
                    u1 - int(cols[::-1].argmax()),
                )
            # Work on rectangle views (no index arrays): the rays, and the depth buffer they update.
            win = (slice(v0, v1), slice(u0, u1))
            best = best_t[win]
            if kind == BOX:
                cs, sn = cos_sin[m]
                if cs == 1.0 and sn == 0.0 and inv is None:
                    inv = 1.0 / dirs
                near, far = _box_slabs(rel, halves[m], cs, sn, dirs, inv, win)
                closer = near <= far
                closer &= near > _EPS
                closer &= near < best
                t = near
            elif kind == PLANE:
                t = -rel[1] / dirs[1][win]
                closer = t > _EPS
                closer &= t < best
            else:
                t = hit_distance(prims, m, origin, *dirs[:, v0:v1, u0:u1])
                closer = t < best
            np.copyto(best, t, where=closer)
            np.copyto(best_m[win], m, where=closer)
    return origin, dirs, best_t, best_m


# Culling threshold relative to the nearest bounding-box depth: far beyond float32 rounding.
_CULL_MARGIN = 0.99


def _box_slabs(o: list[float], half: list[float], cs: float, sn: float, dirs: np.ndarray, inv, win):
    """Entry and exit ray parameters (near, far) of a yawed box for the rays dirs[:, win]; the box is hit where
    near <= far and near > eps. The same arithmetic as ``_intersect`` (so the same values), on the three slabs at
    once; ``inv`` (1 / dirs over the whole image) serves the boxes without yaw."""
    ox, oy, oz = o
    hx, hy, hz = half
    lx, lz = cs * ox - sn * oz, sn * ox + cs * oz
    if cs == 1.0 and sn == 0.0:  # cs dx - sn dz is dx (up to the sign of a zero: the same hits)
        iv = inv[:, win[0], win[1]]
    else:
        dx, dy, dz = dirs[0][win], dirs[1][win], dirs[2][win]
        iv = np.empty((3, *dx.shape), np.float32)
        np.multiply(dx, cs, out=iv[0])
        iv[0] -= dz * sn
        iv[1] = dy
        np.multiply(dx, sn, out=iv[2])
        iv[2] += dz * cs
        np.divide(1.0, iv, out=iv)
    # (-e - lo) and (e - lo) per slab, rounded to float32 as a Python float is in float32 arithmetic.
    t1 = iv * np.array([[[-hx - lx]], [[-hy - oy]], [[-hz - lz]]], np.float32)
    t2 = iv * np.array([[[hx - lx]], [[hy - oy]], [[hz - lz]]], np.float32)
    a = np.minimum(t1, t2)
    np.maximum(t1, t2, out=t1)
    return a.max(0), t1.min(0)


def _cast_batch(prims, ids, rects, origin, dirs, best_t, best_m) -> None:
    """Intersect many small primitives of one kind in one vectorised pass (per-call overhead dominates them)."""
    W = best_t.shape[1]
    v0, v1, u0, u1 = rects[ids].T
    widths, areas = u1 - u0, (v1 - v0) * (u1 - u0)
    rep = lambda x: np.repeat(x, areas)
    local = np.arange(areas.sum()) - rep(np.cumsum(areas) - areas)
    w = rep(widths)
    idx = (rep(v0) + local // w) * W + rep(u0) + local % w
    owner = rep(ids)
    rel = (origin - prims.center[ids]).astype(np.float32).T
    half = prims.half[ids].astype(np.float32).T
    yaw = prims.yaw[ids]
    cs, sn = rep(np.cos(yaw).astype(np.float32)), rep(np.sin(yaw).astype(np.float32))
    flat_dirs = dirs.reshape(3, -1)
    d = [flat_dirs[i].take(idx) for i in range(3)]
    t = _intersect(prims.kind[ids[0]], tuple(rep(r) for r in rel), tuple(rep(h) for h in half), cs, sn, *d)
    flat_t, flat_m = best_t.reshape(-1), best_m.reshape(-1)
    np.minimum.at(flat_t, idx, t)
    won = (t == flat_t[idx]) & np.isfinite(t)
    flat_m[idx[won]] = owner[won]


def cast_rays(prims: Primitives, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cast arbitrary rays; origins, dirs (N,3) world. Returns t (N,) (inf: no hit) and primitive index (-1)."""
    n = len(dirs)
    best_t = np.full(n, np.inf)
    best_m = np.full(n, -1, np.int64)
    corners = prims.corners()
    dd = np.einsum("ni,ni->n", dirs, dirs)
    for m in range(len(prims)):
        if prims.kind[m] == PLANE:
            idx = np.arange(n)
        else:
            # Bounding-sphere cull: the ray passes within r of the centre, in front of the origin.
            c = corners[m].mean(0)
            r = np.linalg.norm(corners[m] - c, axis=1).max()
            rel = c - origins
            s = np.einsum("ni,ni->n", rel, dirs) / dd
            dist2 = np.einsum("ni,ni->n", rel, rel) - s * s * dd
            idx = np.nonzero((dist2 <= r * r) & (s * np.sqrt(dd) > -r))[0]
            if len(idx) == 0:
                continue
        d = dirs[idx]
        _update(best_t, best_m, idx, hit_distance(prims, m, origins[idx], d[:, 0], d[:, 1], d[:, 2]), m)
    return best_t, best_m


def _update(best_t: np.ndarray, best_m: np.ndarray, idx: np.ndarray, t: np.ndarray, m: int) -> None:
    closer = t < best_t[idx]
    sel = idx[closer]
    best_t[sel] = t[closer]
    best_m[sel] = m


def groups(keys: np.ndarray):
    """Yield (key, selector) for each distinct key; selectors are slices (views, no copies) if keys are sorted."""
    if len(keys) and np.all(keys[1:] >= keys[:-1]):
        starts = np.concatenate([[0], np.flatnonzero(keys[1:] != keys[:-1]) + 1, [len(keys)]])
        for a, b in itertools.pairwise(starts):
            yield keys[a], slice(a, b)
    else:
        for k in np.unique(keys):
            yield k, np.nonzero(keys == k)[0]


def surface_frame(
    prims: Primitives, points: np.ndarray, m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geometry at hit points of primitives m (all hits, no sky); fastest with hits sorted by primitive kind.

    points (N,3) world, m (N,) -> outward normals (N,3) world, face (N,) int (box: 2*axis + (normal > 0), so 2 is
    a top face; curved and planes: 0), and surface coordinates uv (N,2) metres: boxes' vertical faces (position
    along the face, height above the road), horizontal faces and planes (x, z) in local / world axes, curved
    surfaces (x + z, height). Dtype follows ``points``.
    """
    dt, n = points.dtype, len(m)
    # Column-major storage: the per-component writes below are contiguous.
    normal, uv = np.empty((3, n), dt).T, np.empty((2, n), dt).T
    face = np.zeros(n, np.int64)
    cx, cy, cz, hx, hy, hz, cos, sin = prims._frame_tables(dt)
    for k, sel in groups(prims.kind[m]):
        p, ms = points[sel], m[sel]
        px, py, pz = p[:, 0], p[:, 1], p[:, 2]
        if k == PLANE:
            normal[sel] = (0.0, -1.0, 0.0)
            uv[sel, 0], uv[sel, 1] = px, pz
            continue
        rx, ry, rz = px - cx.take(ms), py - cy.take(ms), pz - cz.take(ms)  # relative to the centre
        if k == BOX:
            cs, sn = cos.take(ms), sin.take(ms)
            lx, ly, lz = cs * rx, ry, sn * rx
            lx -= sn * rz
            lz += cs * rz
            # The face hit is the one the point is closest to, relative to the box size.
            qx, qy, qz = np.abs(lx), np.abs(ly), np.abs(lz)
            qx /= hx.take(ms)
            qy /= hy.take(ms)
            qz /= hz.take(ms)
            x_axis = qx >= np.maximum(qy, qz)
            y_axis = qy >= qz
            y_axis &= ~x_axis
            z_axis = ~(x_axis | y_axis)
            positive = lz > 0
            np.copyto(positive, ly > 0, where=y_axis)
            np.copyto(positive, lx > 0, where=x_axis)
            f = np.multiply(y_axis, 2, dtype=np.int64)
            f += 4 * z_axis
            f += positive
            face[sel] = f
            sign = np.where(positive, dt.type(1.0), dt.type(-1.0))
            nx = np.where(x_axis, cs, sn)
            nx[y_axis] = 0.0
            nx *= sign
            nz = np.where(x_axis, -sn, cs)
            nz[y_axis] = 0.0
            nz *= sign
            normal[sel, 0] = nx
            normal[sel, 1] = np.where(y_axis, sign, dt.type(0.0))
            normal[sel, 2] = nz
            uv[sel, 0] = np.where(x_axis, lz, lx)
            uv[sel, 1] = np.where(y_axis, lz, -py)
            continue
        if k == CYLINDER:
            ry[:] = 0.0
        length = rx * rx  # the Euclidean norm, summed in the order np.linalg.norm sums
        length += ry * ry
        length += rz * rz
        np.sqrt(length, out=length)
        normal[sel, 0], normal[sel, 1], normal[sel, 2] = rx / length, ry / length, rz / length
        uv[sel, 0] = px + pz
        uv[sel, 1] = -py
    return normal, face, uv
