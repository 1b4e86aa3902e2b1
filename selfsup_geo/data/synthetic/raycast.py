"""Analytic ray casting against a small set of primitives (numpy, vectorised over rays).

World frame: x right across the street, y down (the road is the plane y = 0), z along the street.
Primitive kinds: horizontal planes, yawed boxes, vertical cylinders (no caps) and spheres. For every primitive the
rays are first culled (screen rectangle for images, bounding sphere for arbitrary rays), then intersected
analytically over all surviving rays at once; the nearest hit wins.
"""

from __future__ import annotations

import numpy as np

from ... import kernels
from .primitives import (  # noqa: F401 - the primitives' names stay importable from here
    _EPS,
    _NEAR,
    _SMALL_AREA,
    BOX,
    CYLINDER,
    PLANE,
    SPHERE,
    SURFACE_STRIDE,
    Primitives,
    _intersect,
    hit_distance,
)
from .surface import groups, surface_frame  # noqa: F401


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
    if kernels.numba_enabled():  # the same arithmetic as below, in one compiled pass per primitive
        from ...kernels.raycast import cast, cast_program

        with kernels.launch():  # one thread: the renderer runs in one process per core
            ints, coeffs = cast_program(prims, world_to_cam, K, H, W, origin, _CULL_MARGIN)
            return (origin, *cast(x[0], y[:, 0], R, ints, coeffs))
    rects, zmin = _screen_rects(prims, world_to_cam, K, H, W)
    dirs = np.empty((3, H, W), np.float32)  # (3,H,W): row-contiguous views
    for i in range(3):
        np.add(R[i, 0] * x, R[i, 1] * y, out=dirs[i])
        dirs[i] += R[i, 2]
    best_t = np.full((H, W), np.inf, np.float32)
    best_m = np.full((H, W), -1, np.int32)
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
