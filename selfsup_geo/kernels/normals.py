"""Mean-cross-product normals of a point map and their gradient, one pass per pixel (numba).

The same computation as :class:`selfsup_geo.geometry.normals._MeanCrossNormals` (read its docstring for the
formulas): per pixel p the differences a_k = X(q_k) - X(p) to the right, lower, left and upper neighbour (0 where
q_k lies outside the map), ``n_k = a_k x a_{k+1}``, ``u_k = n_k / max(|n_k|, eps)``, ``s = sum_k u_k`` and
``N = sigma s / max(|s|, eps)``, sigma = -1 where ``<s, X(p)> > 0``. The torch version makes some 60 passes over
the map forward and 100 backward; here each pixel is computed once, in registers.

Backward: each pixel first gets the gradients of its four differences (``g_{a_k} = a_{k+1} x g_{n_k} +
g_{n_{k-1}} x a_{k-1}``), written to a scratch buffer of a block of rows plus the rows above and below it; then
dL/dX(p) gathers them: minus p's own four, plus the right difference of the pixel to its left, the left difference
of the pixel to its right, and so on. A difference across the border is a constant zero, so nothing is gathered
from it (its gradient can be of the order of 1/eps and is dropped, not added and subtracted).

The j loops run inside the ``prange`` bodies: numba compiles those as kernels whose arrays cannot alias, which
LLVM vectorises; the same loop in a helper function it calls runs several times slower.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

ROWS_PER_BLOCK = 8  # backward: rows per task; each task recomputes one row above and below its block
_jit = {"cache": True, "error_model": "numpy"}  # numpy's error model: no zero-division checks in the loops


@nb.njit(inline="always", **_jit)
def _differences(P, b, i, j, H, W):
    """X at (i, j) and the differences to its right, lower, left and upper neighbour (0 outside the map)."""
    X, Y, Z = P[b, 0, i, j], P[b, 1, i, j], P[b, 2, i, j]
    zero = X * 0
    rx = ry = rz = dx = dy = dz = lx = ly = lz = ux = uy = uz = zero
    if j + 1 < W:
        rx, ry, rz = P[b, 0, i, j + 1] - X, P[b, 1, i, j + 1] - Y, P[b, 2, i, j + 1] - Z
    if i + 1 < H:
        dx, dy, dz = P[b, 0, i + 1, j] - X, P[b, 1, i + 1, j] - Y, P[b, 2, i + 1, j] - Z
    if j > 0:
        lx, ly, lz = P[b, 0, i, j - 1] - X, P[b, 1, i, j - 1] - Y, P[b, 2, i, j - 1] - Z
    if i > 0:
        ux, uy, uz = P[b, 0, i - 1, j] - X, P[b, 1, i - 1, j] - Y, P[b, 2, i - 1, j] - Z
    return X, Y, Z, rx, ry, rz, dx, dy, dz, lx, ly, lz, ux, uy, uz


@nb.njit(inline="always", **_jit)
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@nb.njit(inline="always", **_jit)
def _two_crosses(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz):
    """a x b + c x d."""
    px, py, pz = _cross(ax, ay, az, bx, by, bz)
    qx, qy, qz = _cross(cx, cy, cz, dx, dy, dz)
    return px + qx, py + qy, pz + qz


@nb.njit(inline="always", **_jit)
def _through_unit(gx, gy, gz, nx, ny, nz, inv, keep):
    """The gradient through v = n / max(|n|, eps): ``(g - v <v, g>) / |n|``, or ``g / eps`` where the clamp acted
    (keep = 0)."""
    vx, vy, vz = nx * inv, ny * inv, nz * inv
    along = (vx * gx + vy * gy + vz * gz) * keep
    return (gx - vx * along) * inv, (gy - vy * along) * inv, (gz - vz * along) * inv


@nb.njit(parallel=True, **_jit)
def mean_cross_forward(P, eps, N):
    """N (B, 3, H, W) <- the unit normals facing the camera of the point map P (B, 3, H, W)."""
    B, _, H, W = P.shape
    eps2 = P.dtype.type(eps * eps)
    for r in nb.prange(B * H):
        b, i = r // H, r % H
        for j in range(W):
            X, Y, Z, rx, ry, rz, dx, dy, dz, lx, ly, lz, ux, uy, uz = _differences(P, b, i, j, H, W)
            n0x, n0y, n0z = _cross(rx, ry, rz, dx, dy, dz)  # right x down
            n1x, n1y, n1z = _cross(dx, dy, dz, lx, ly, lz)  # down x left
            n2x, n2y, n2z = _cross(lx, ly, lz, ux, uy, uz)  # left x up
            n3x, n3y, n3z = _cross(ux, uy, uz, rx, ry, rz)  # up x right
            i0 = 1 / math.sqrt(max(n0x * n0x + n0y * n0y + n0z * n0z, eps2))
            i1 = 1 / math.sqrt(max(n1x * n1x + n1y * n1y + n1z * n1z, eps2))
            i2 = 1 / math.sqrt(max(n2x * n2x + n2y * n2y + n2z * n2z, eps2))
            i3 = 1 / math.sqrt(max(n3x * n3x + n3y * n3y + n3z * n3z, eps2))
            sx = n0x * i0 + n1x * i1 + n2x * i2 + n3x * i3
            sy = n0y * i0 + n1y * i1 + n2y * i2 + n3y * i3
            sz = n0z * i0 + n1z * i1 + n2z * i2 + n3z * i3
            rho = 1 / math.sqrt(max(sx * sx + sy * sy + sz * sz, eps2))
            if sx * X + sy * Y + sz * Z > 0:  # face the camera
                rho = -rho
            N[b, 0, i, j] = sx * rho
            N[b, 1, i, j] = sy * rho
            N[b, 2, i, j] = sz * rho


@nb.njit(parallel=True, **_jit)
def mean_cross_backward(P, G, eps, GP):
    """GP (B, 3, H, W) <- dL/dP for the point map P, given G = dL/dN (B, 3, H, W)."""
    B, _, H, W = P.shape
    eps2 = P.dtype.type(eps * eps)
    one, zero = P.dtype.type(1), P.dtype.type(0)
    blocks = (H + ROWS_PER_BLOCK - 1) // ROWS_PER_BLOCK
    for task in nb.prange(B * blocks):
        b, start = task // blocks, (task % blocks) * ROWS_PER_BLOCK
        stop = min(start + ROWS_PER_BLOCK, H)
        lo, hi = max(start - 1, 0), min(stop + 1, H)
        # GD[row - lo, k, c, j]: dL/d(difference k of pixel (row, j)), k = right, down, left, up.
        GD = np.empty((hi - lo, 4, 3, W), P.dtype)
        for i in range(lo, hi):
            for j in range(W):
                X, Y, Z, rx, ry, rz, dx, dy, dz, lx, ly, lz, ux, uy, uz = _differences(P, b, i, j, H, W)
                n0x, n0y, n0z = _cross(rx, ry, rz, dx, dy, dz)
                n1x, n1y, n1z = _cross(dx, dy, dz, lx, ly, lz)
                n2x, n2y, n2z = _cross(lx, ly, lz, ux, uy, uz)
                n3x, n3y, n3z = _cross(ux, uy, uz, rx, ry, rz)
                q0 = n0x * n0x + n0y * n0y + n0z * n0z
                q1 = n1x * n1x + n1y * n1y + n1z * n1z
                q2 = n2x * n2x + n2y * n2y + n2z * n2z
                q3 = n3x * n3x + n3y * n3y + n3z * n3z
                i0, i1 = 1 / math.sqrt(max(q0, eps2)), 1 / math.sqrt(max(q1, eps2))
                i2, i3 = 1 / math.sqrt(max(q2, eps2)), 1 / math.sqrt(max(q3, eps2))
                sx = n0x * i0 + n1x * i1 + n2x * i2 + n3x * i3
                sy = n0y * i0 + n1y * i1 + n2y * i2 + n3y * i3
                sz = n0z * i0 + n1z * i1 + n2z * i2 + n3z * i3
                qs = sx * sx + sy * sy + sz * sz
                rho = 1 / math.sqrt(max(qs, eps2))
                sigma = -one if sx * X + sy * Y + sz * Z > 0 else one
                gsx, gsy, gsz = _through_unit(G[b, 0, i, j], G[b, 1, i, j], G[b, 2, i, j], sx, sy, sz, rho,
                                              one if qs >= eps2 else zero)
                gsx, gsy, gsz = gsx * sigma, gsy * sigma, gsz * sigma
                g0x, g0y, g0z = _through_unit(gsx, gsy, gsz, n0x, n0y, n0z, i0, one if q0 >= eps2 else zero)
                g1x, g1y, g1z = _through_unit(gsx, gsy, gsz, n1x, n1y, n1z, i1, one if q1 >= eps2 else zero)
                g2x, g2y, g2z = _through_unit(gsx, gsy, gsz, n2x, n2y, n2z, i2, one if q2 >= eps2 else zero)
                g3x, g3y, g3z = _through_unit(gsx, gsy, gsz, n3x, n3y, n3z, i3, one if q3 >= eps2 else zero)
                # Difference k is the first factor of n_k and the second of n_{k-1}.
                row = i - lo
                GD[row, 0, 0, j], GD[row, 0, 1, j], GD[row, 0, 2, j] = _two_crosses(
                    dx, dy, dz, g0x, g0y, g0z, g3x, g3y, g3z, ux, uy, uz)
                GD[row, 1, 0, j], GD[row, 1, 1, j], GD[row, 1, 2, j] = _two_crosses(
                    lx, ly, lz, g1x, g1y, g1z, g0x, g0y, g0z, rx, ry, rz)
                GD[row, 2, 0, j], GD[row, 2, 1, j], GD[row, 2, 2, j] = _two_crosses(
                    ux, uy, uz, g2x, g2y, g2z, g1x, g1y, g1z, dx, dy, dz)
                GD[row, 3, 0, j], GD[row, 3, 1, j], GD[row, 3, 2, j] = _two_crosses(
                    rx, ry, rz, g3x, g3y, g3z, g2x, g2y, g2z, lx, ly, lz)
        for i in range(start, stop):
            row = i - lo
            for c in range(3):
                for j in range(W):
                    acc = zero
                    if j + 1 < W:  # right(p) = X(p+1) - X(p), left(p+1) = X(p) - X(p+1)
                        acc += GD[row, 2, c, j + 1] - GD[row, 0, c, j]
                    if j > 0:
                        acc += GD[row, 0, c, j - 1] - GD[row, 2, c, j]
                    if i + 1 < H:
                        acc += GD[row + 1, 3, c, j] - GD[row, 1, c, j]
                    if i > 0:
                        acc += GD[row - 1, 1, c, j] - GD[row, 3, c, j]
                    GP[b, c, i, j] = acc
