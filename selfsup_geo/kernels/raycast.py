"""The renderer's ray cast (``raycast._cast``) as one numba kernel, bit for bit the numpy path.

numpy intersects each large primitive with a dozen passes over its screen rectangle (and the small ones in batches
of gathered rays); here every primitive is one loop over its rectangle that keeps each ray in registers, the rows
of a large one inside a ``prange`` body (non-aliasing arrays, which LLVM vectorises).

The primitives are handed over as a program: one step per primitive, in the order numpy intersects them (the small
ones by kind, then index; then the large ones by index), each with its rectangle and a row of float32
coefficients. The coefficients are rounded where numpy rounds them: a large primitive's (the scalar path of
``hit_distance`` / ``_box_slabs``) are computed in float64 from Python floats and rounded once, a small one's
(``_cast_batch``) in float32 from float32 inputs; the per-ray arithmetic is then the same float32 operations in the
same order for both. Two rules differ as numpy's do: a large primitive takes a pixel where it is strictly nearer,
a small one where it is at least as near (``minimum.at`` and then the last primitive with the minimum).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..data.synthetic import primitives as _p

_jit = {"cache": True, "error_model": "numpy"}
_EPS = np.float32(_p._EPS)  # numpy compares float32 with a Python float in float32
_COEFFS = 9  # per step: up to 8 intersection coefficients, and the culling depth


def cast_program(prims: _p.Primitives, origin: np.ndarray, rects: np.ndarray, zmin: np.ndarray,
                 cull_margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The steps of ``raycast._cast`` for one view: (S, 8) int64 rows (kind, small, noyaw, v0, v1, u0,
    u1, primitive) and
    (S, 9) float32 coefficients (see ``_hit``), the last the culling depth (-inf: none)."""
    area = np.maximum(rects[:, 1] - rects[:, 0], 0) * np.maximum(rects[:, 3] - rects[:, 2], 0)
    small = (area > 0) & (area <= _p._SMALL_AREA)
    order = [np.flatnonzero(small & (prims.kind == k)) for k in np.unique(prims.kind[small])]
    small_ids = np.concatenate(order) if order else np.zeros(0, np.int64)
    large_ids = np.flatnonzero(area > _p._SMALL_AREA)
    n_small = len(small_ids)
    ints = np.zeros((n_small + len(large_ids), 8), np.int64)
    coeffs = np.zeros((len(ints), _COEFFS), np.float32)
    coeffs[:, 8] = -np.inf
    ints[:n_small, 0] = prims.kind[small_ids]
    ints[:n_small, 1] = 1
    ints[:n_small, 3:7] = rects[small_ids]
    ints[:n_small, 7] = small_ids
    ints[n_small:, 0] = prims.kind[large_ids]
    ints[n_small:, 3:7] = rects[large_ids]
    ints[n_small:, 7] = large_ids

    # Small primitives: float32 throughout, as _cast_batch's gathered arrays.
    f32 = np.float32
    ox, oy, oz = (origin - prims.center[small_ids]).astype(f32).T
    hx, hy, hz = prims.half[small_ids].astype(f32).T
    yaw = prims.yaw[small_ids]
    cs, sn = np.cos(yaw).astype(f32), np.sin(yaw).astype(f32)
    c = coeffs[:n_small]
    kind = prims.kind[small_ids]
    plane, box, cyl, sph = (kind == _p.PLANE), (kind == _p.BOX), (kind == _p.CYLINDER), (kind == _p.SPHERE)
    c[plane, 0] = -oy[plane]
    lx, lz = cs * ox - sn * oz, sn * ox + cs * oz
    c[box, :8] = np.stack([cs, sn, -hx - lx, hx - lx, -hy - oy, hy - oy, -hz - lz, hz - lz], 1)[box]
    c[cyl, :5] = np.stack([ox, oz, ox * ox + oz * oz - hx * hx, oy, hy], 1)[cyl]
    c[sph, :4] = np.stack([ox, oy, oz, ox * ox + oy * oy + oz * oz - hx * hx], 1)[sph]

    # Large primitives: Python floats (float64), rounded to float32 where numpy meets the float32 rays.
    kinds, halves, cos_sin = prims._lists
    for row, m in enumerate(large_ids.tolist(), n_small):
        rx, ry, rz = (origin - prims.center[m]).tolist()
        hx, hy, hz = halves[m]
        kind = kinds[m]
        if kind == _p.PLANE:
            coeffs[row, 0] = -ry
        elif kind == _p.BOX:
            cs, sn = cos_sin[m]
            lx, lz = cs * rx - sn * rz, sn * rx + cs * rz
            coeffs[row, :8] = (cs, sn, -hx - lx, hx - lx, -hy - ry, hy - ry, -hz - lz, hz - lz)
            ints[row, 2] = cs == 1.0 and sn == 0.0
        elif kind == _p.CYLINDER:
            coeffs[row, :5] = (rx, rz, rx * rx + rz * rz - hx * hx, ry, hy)
        else:
            coeffs[row, :4] = (rx, ry, rz, rx * rx + ry * ry + rz * rz - hx * hx)
        z_low = float(zmin[m])
        if z_low > _p._NEAR:
            coeffs[row, 8] = z_low * cull_margin
    return ints, coeffs


def cast(x: np.ndarray, y: np.ndarray, R: np.ndarray, ints: np.ndarray, coeffs: np.ndarray):
    """dirs (3,H,W) float32, t (H,W) float32 and primitive (H,W) int32 of ``raycast._cast``; x (W,), y (H,) the
    rays' camera-frame coordinates, R (3,3) float32 camera-to-world."""
    H, W = len(y), len(x)
    dirs = np.empty((3, H, W), np.float32)
    best_t = np.empty((H, W), np.float32)
    best_m = np.empty((H, W), np.int32)
    _cast_kernel(x, y, R, ints, coeffs, dirs, best_t, best_m)
    return dirs, best_t, best_m


@nb.njit(inline="always", **_jit)
def _hit(kind, noyaw, c, dx, dy, dz):
    """(hit, t) of the ray (dx, dy, dz) with a primitive of ``kind`` and coefficients ``c``: ``_intersect``'s
    float32 arithmetic, operation for operation.

    plane (-o_y); box (cos, sin, the slabs' -e - lo and e - lo for x, y, z in the box frame); cylinder (o_x, o_z,
    o_x^2 + o_z^2 - r^2, o_y, half height); sphere (o_x, o_y, o_z, |o|^2 - r^2)."""
    f32 = np.float32
    if kind == 0:  # PLANE
        t = c[0] / dy
        return t > _EPS, t
    if kind == 1:  # BOX
        if noyaw:
            ix, iz = f32(1.0) / dx, f32(1.0) / dz
        else:
            ix = f32(1.0) / (dx * c[0] - dz * c[1])
            iz = f32(1.0) / (dx * c[1] + dz * c[0])
        iy = f32(1.0) / dy
        t1, t2, t3, t4, t5, t6 = ix * c[2], ix * c[3], iy * c[4], iy * c[5], iz * c[6], iz * c[7]
        if np.isnan(t1) or np.isnan(t2) or np.isnan(t3) or np.isnan(t4) or np.isnan(t5) or np.isnan(t6):
            return False, t1  # numpy's minimum / maximum carry the NaN: near <= far fails
        near = max(max(min(t1, t2), min(t3, t4)), min(t5, t6))
        far = min(min(max(t1, t2), max(t3, t4)), max(t5, t6))
        return (near <= far) and (near > _EPS), near
    if kind == 2:  # CYLINDER
        a = dx * dx + dz * dz
        b = dx * c[0] + dz * c[1]
        disc = b * b - a * c[2]
        t = (-b - np.sqrt(max(f32(0.0), disc))) / a
        return (disc > f32(0.0)) and (t > _EPS) and (np.abs(c[3] + t * dy) <= c[4]), t
    a = dx * dx + dy * dy + dz * dz  # SPHERE
    b = dx * c[0] + dy * c[1] + dz * c[2]
    disc = b * b - a * c[3]
    t = (-b - np.sqrt(max(f32(0.0), disc))) / a
    return (disc > f32(0.0)) and (t > _EPS), t


@nb.njit(parallel=True, **_jit)
def _cast_kernel(x, y, R, ints, coeffs, dirs, best_t, best_m):
    H, W = best_t.shape
    for v in nb.prange(H):
        for u in range(W):
            for i in range(3):
                dirs[i, v, u] = R[i, 0] * x[u] + R[i, 1] * y[v] + R[i, 2]
            best_t[v, u] = np.inf
            best_m[v, u] = -1
    for s in range(ints.shape[0]):
        kind, small, noyaw, v0, v1, u0, u1 = (ints[s, 0], ints[s, 1], ints[s, 2], ints[s, 3], ints[s, 4],
                                              ints[s, 5], ints[s, 6])
        c = coeffs[s]
        m = ints[s, 7]
        if small:  # at least as near wins, finite hits only; few pixels: a plain loop
            for v in range(v0, v1):
                for u in range(u0, u1):
                    ok, t = _hit(kind, False, c, dirs[0, v, u], dirs[1, v, u], dirs[2, v, u])
                    if ok and np.isfinite(t) and t <= best_t[v, u]:
                        best_t[v, u] = t
                        best_m[v, u] = m
        else:
            cull = c[8]
            for v in nb.prange(v0, v1):
                for u in range(u0, u1):
                    best = best_t[v, u]
                    if best > cull:  # culled pixels hold something nearer than the primitive can be
                        ok, t = _hit(kind, noyaw, c, dirs[0, v, u], dirs[1, v, u], dirs[2, v, u])
                        if ok and t < best:
                            best_t[v, u] = t
                            best_m[v, u] = m
