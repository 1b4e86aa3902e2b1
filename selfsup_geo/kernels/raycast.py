"""The renderer's ray cast (``raycast._cast``: screen rectangles, the per-primitive program, the intersections) in
numba, bit for bit the numpy path.

numpy intersects each large primitive with a dozen passes over its screen rectangle (and the small ones in batches
of gathered rays); here every primitive is one loop over its rectangle that keeps each ray in registers, the rows
of a large one inside a ``prange`` body (non-aliasing arrays, which LLVM vectorises).

The primitives are handed over as a program: one step per primitive, in the order numpy intersects them (the small
ones by kind, then index; then the large ones by index), each with its rectangle and a row of float32
coefficients. A large primitive behind the depth buffer is culled as numpy culls it: its rectangle shrunk to the
bounding rectangle of the pixels that could still see it (not pixel by pixel: a cylinder's bounding box is thinner
than the cylinder, and numpy's rule is the one to match). The coefficients are rounded where numpy rounds them: a large primitive's (the scalar path of
``hit_distance`` / ``_box_slabs``) are computed in float64 from Python floats and rounded once, a small one's
(``_cast_batch``) in float32 from float32 inputs; the per-ray arithmetic is then the same float32 operations in the
same order for both. Two rules differ as numpy's do: a large primitive takes a pixel where it is strictly nearer,
a small one where it is at least as near (``minimum.at`` and then the last primitive with the minimum).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..data.synthetic import primitives as _p
from ..data.synthetic.raycast import _EDGES  # the bounding box's 12 edges, as corner pairs

_jit = {"cache": True, "error_model": "numpy"}
_EPS = np.float32(_p._EPS)  # numpy compares float32 with a Python float in float32
_COEFFS = 9  # per step: up to 8 intersection coefficients, and the culling depth


def cast_program(prims: _p.Primitives, world_to_cam: np.ndarray, K: np.ndarray, H: int, W: int, origin: np.ndarray,
                 cull_margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The steps of ``raycast._cast`` for one view: (S, 8) int64 rows (kind, small, noyaw, v0, v1, u0, u1,
    primitive) and (S, 9) float32 coefficients (see ``_hit``), the last the culling depth (-inf: none).

    The screen rectangles are ``raycast._screen_rects``'s (the corners' matrix product stays numpy's, so the same
    float64 values go in); the yaw's cosines are numpy's for the small primitives and ``math``'s for the large ones,
    as the numpy path takes them."""
    R, t = world_to_cam[:3, :3], world_to_cam[:3, 3]
    corners = prims._corners @ R.T + t  # (M,8,3) camera frame
    rects, zmin = _screen_rects(corners, prims.kind, float(K[0, 0]), float(K[0, 2]), float(K[1, 1]),
                                float(K[1, 2]), H, W)  # fmt: skip
    return _program(rects, zmin, prims.kind, origin, prims.center, prims.half, *prims._cos_sin,
                    *prims._cos_sin_math, cull_margin)  # fmt: skip


@nb.njit(**_jit)
def _screen_rects(pts, kind, fx, cx, fy, cy, H, W):
    """``raycast._screen_rects`` from the corners in the camera frame (M,8,3): rects (M,4) int64, zmin (M,)."""
    M = pts.shape[0]
    rects = np.empty((M, 4), np.int64)
    zmin = np.empty(M)
    near = _p._NEAR
    for m in range(M):
        if kind[m] == 0:  # PLANE: the whole image, never culled
            rects[m, 0], rects[m, 1], rects[m, 2], rects[m, 3] = 0, H, 0, W
            zmin[m] = -np.inf
            continue
        u_lo, u_hi, v_lo, v_hi = np.inf, -np.inf, np.inf, -np.inf
        any_ok = False
        z_low = np.inf
        for c in range(20):  # the 8 corners in front of the near plane, then the 12 edges' crossings of it
            if c < 8:
                x, y, z = pts[m, c, 0], pts[m, c, 1], pts[m, c, 2]
                z_low = min(z_low, z)
                ok = z >= near
            else:
                i, j = _EDGES[c - 8, 0], _EDGES[c - 8, 1]
                z1, z2 = pts[m, i, 2], pts[m, j, 2]
                ok = (z1 - near) * (z2 - near) < 0
                s = (near - z1) / (z2 - z1)
                x = pts[m, i, 0] + s * (pts[m, j, 0] - pts[m, i, 0])
                y = pts[m, i, 1] + s * (pts[m, j, 1] - pts[m, i, 1])
                z = z1 + s * (z2 - z1)
            if ok:
                any_ok = True
                u, v = fx * x / z + cx, fy * y / z + cy
                u_lo, u_hi = min(u_lo, u), max(u_hi, u)
                v_lo, v_hi = min(v_lo, v), max(v_hi, v)
        if any_ok:
            bounds = (np.floor(v_lo), np.ceil(v_hi) + 1, np.floor(u_lo), np.ceil(u_hi) + 1)
        else:
            bounds = (0.0, 0.0, 0.0, 0.0)
        for k in range(4):
            top = H if k < 2 else W
            rects[m, k] = np.int64(min(max(bounds[k], 0.0), top))
        zmin[m] = z_low
    return rects, zmin


@nb.njit(**_jit)
def _coefficients(c, k, ox, oy, oz, hx, hy, hz, cs, sn):
    """c[:8] <- the intersection coefficients of a primitive of kind k (see ``_hit``), computed in the precision of
    the arguments (compiled once per precision: float32 for the small primitives, float64 for the large ones)."""
    if k == 0:
        c[0] = -oy
    elif k == 1:
        lx, lz = cs * ox - sn * oz, sn * ox + cs * oz
        c[0], c[1], c[2], c[3] = cs, sn, -hx - lx, hx - lx
        c[4], c[5], c[6], c[7] = -hy - oy, hy - oy, -hz - lz, hz - lz
    elif k == 2:
        c[0], c[1], c[2], c[3], c[4] = ox, oz, ox * ox + oz * oz - hx * hx, oy, hy
    else:
        c[0], c[1], c[2], c[3] = ox, oy, oz, ox * ox + oy * oy + oz * oz - hx * hx


@nb.njit(**_jit)
def _program(rects, zmin, kind, origin, center, half, cos_np, sin_np, cos_math, sin_math, cull_margin):
    """The steps of ``cast_program`` (see there): the small primitives by kind then index, then the large ones."""
    f32 = np.float32
    M = kind.shape[0]
    area = np.maximum(rects[:, 1] - rects[:, 0], 0) * np.maximum(rects[:, 3] - rects[:, 2], 0)
    order = []
    for k in range(4):  # small ones: by kind (numpy's np.unique), then index
        for m in range(M):
            if kind[m] == k and 0 < area[m] <= _p._SMALL_AREA:
                order.append(m)
    n_small = len(order)
    for m in range(M):
        if area[m] > _p._SMALL_AREA:
            order.append(m)
    ints = np.zeros((len(order), 8), np.int64)
    coeffs = np.zeros((len(order), _COEFFS), np.float32)
    for row in range(len(order)):
        m = order[row]
        k = kind[m]
        ints[row, 0], ints[row, 1], ints[row, 7] = k, row < n_small, m
        ints[row, 3:7] = rects[m]
        c = coeffs[row]
        c[8] = -np.inf
        if row < n_small:  # float32 throughout, as _cast_batch's gathered arrays
            _coefficients(c, k, f32(origin[0] - center[m, 0]), f32(origin[1] - center[m, 1]),
                          f32(origin[2] - center[m, 2]), f32(half[m, 0]), f32(half[m, 1]), f32(half[m, 2]),
                          f32(cos_np[m]), f32(sin_np[m]))  # fmt: skip
        else:  # Python floats (float64), rounded once where numpy meets the float32 rays
            _coefficients(c, k, origin[0] - center[m, 0], origin[1] - center[m, 1], origin[2] - center[m, 2],
                          half[m, 0], half[m, 1], half[m, 2], cos_math[m], sin_math[m])  # fmt: skip
            ints[row, 2] = k == 1 and cos_math[m] == 1.0 and sin_math[m] == 0.0
            if zmin[m] > _p._NEAR:
                c[8] = zmin[m] * cull_margin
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
            if cull > -np.inf:  # occlusion culling, as numpy has it: the rectangle shrunk to the pixels that hold
                r0, r1, c0, c1 = v1, v0, u1, u0  # nothing nearer than the primitive's bounding box can be
                for v in range(v0, v1):
                    for u in range(u0, u1):
                        if best_t[v, u] > cull:
                            r0, r1, c0, c1 = min(r0, v), max(r1, v + 1), min(c0, u), max(c1, u + 1)
                if r0 >= r1:
                    continue
                v0, v1, u0, u1 = r0, r1, c0, c1
            for v in nb.prange(v0, v1):
                for u in range(u0, u1):
                    ok, t = _hit(kind, noyaw, c, dirs[0, v, u], dirs[1, v, u], dirs[2, v, u])
                    if ok and t < best_t[v, u]:
                        best_t[v, u] = t
                        best_m[v, u] = m
