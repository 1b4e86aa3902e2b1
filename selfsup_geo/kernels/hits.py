"""The renderer's per-hit work around the shaders (``world._render``) as numba passes, bit for bit the numpy path.

Before the shaders: the pixels sorted by shader, hit points, ``surface.surface_frame``'s normals, faces and surface
coordinates, the normals turned to the camera, the texture footprint (``sort_by_shader``, ``hit_geometry``). After
them: the lighting and the scatters into the view's colour, camera-frame normals, depth and surface ids
(``compose``). numpy spends some 80 passes and a dozen gathers and scatters on these; here they are a counting sort
(numpy's stable argsort of the uint8 shader codes, the same order) and two loops over the hits. Every float32
operation is numpy's, in numpy's order; ``np.maximum``'s NaN is carried where numpy would carry it.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_jit = {"cache": True, "error_model": "numpy"}
SKY_CODE = 255  # world._tables gives the sky (primitive -1) the last code


@nb.njit(inline="always", **_jit)
def _maximum(a, b):
    """``np.maximum`` of two floats: NaN if either is."""
    if np.isnan(a):
        return a
    if np.isnan(b):
        return b
    return max(a, b)


@nb.njit(**_jit)
def sort_by_shader(code):
    """(order (P,) int64, ends (256,) int64): ``np.argsort(code, kind="stable")`` and the cumulative counts of each
    uint8 code, by counting."""
    ends = np.zeros(256, np.int64)
    for i in range(code.shape[0]):
        ends[code[i]] += 1
    start = np.empty(256, np.int64)
    total = 0
    for c in range(256):
        start[c] = total
        total += ends[c]
        ends[c] = total
    order = np.empty(code.shape[0], np.int64)
    for i in range(code.shape[0]):
        c = code[i]
        order[start[c]] = i
        start[c] += 1
    return order, ends


@nb.njit(parallel=True, **_jit)
def hit_geometry(hit, dirs, t, m, kind, table, origin, f):
    """For the pixels ``hit`` (N,) (sorted by shader) of the view's dirs (3,P), t (P,) and primitive m (P,):
    pts, normal (3,N) float32, face (N,) int64, uv (2,N) float32, fp (N,) float32, as ``world._render`` and
    ``surface_frame`` compute them. ``table`` (8,M) float32: centre x, y, z, half sizes, cos and sin of the yaw
    (``Primitives._frame_tables``); origin (3,) float32; f the focal length (float32)."""
    f32 = np.float32
    n = hit.shape[0]
    pts = np.empty((3, n), np.float32)
    normal = np.empty((3, n), np.float32)
    uv = np.empty((2, n), np.float32)
    fp = np.empty(n, np.float32)
    face = np.zeros(n, np.int64)
    for i in nb.prange(n):
        j = hit[i]
        mi = m[j]
        ti = t[j]
        dx, dy, dz = dirs[0, j], dirs[1, j], dirs[2, j]
        px, py, pz = origin[0] + ti * dx, origin[1] + ti * dy, origin[2] + ti * dz
        pts[0, i], pts[1, i], pts[2, i] = px, py, pz
        k = kind[mi]
        if k == 0:  # PLANE
            nx, ny, nz = f32(0.0), f32(-1.0), f32(0.0)
            u0, u1 = px, pz
        else:
            rx, ry, rz = px - table[0, mi], py - table[1, mi], pz - table[2, mi]
            if k == 1:  # BOX: the face the point is nearest to, relative to the box size
                cs, sn = table[6, mi], table[7, mi]
                lx = cs * rx - sn * rz
                ly = ry
                lz = sn * rx + cs * rz
                qx, qy, qz = np.abs(lx) / table[3, mi], np.abs(ly) / table[4, mi], np.abs(lz) / table[5, mi]
                x_axis = qx >= _maximum(qy, qz)
                y_axis = (qy >= qz) and not x_axis
                positive = (lx > 0) if x_axis else ((ly > 0) if y_axis else (lz > 0))
                face[i] = 2 * y_axis + 4 * (not (x_axis or y_axis)) + positive
                sign = f32(1.0) if positive else f32(-1.0)
                nx = (f32(0.0) if y_axis else (cs if x_axis else sn)) * sign
                ny = sign if y_axis else f32(0.0)
                nz = (f32(0.0) if y_axis else (-sn if x_axis else cs)) * sign
                u0 = lz if x_axis else lx
                u1 = lz if y_axis else -py
            else:  # CYLINDER (radial: no y) or SPHERE
                if k == 2:
                    ry = f32(0.0)
                length = np.sqrt(rx * rx + ry * ry + rz * rz)
                nx, ny, nz = rx / length, ry / length, rz / length
                u0, u1 = px + pz, -py
        inv_len = f32(1.0) / np.sqrt(dx * dx + dy * dy + dz * dz)
        cos = (nx * dx + ny * dy + nz * dz) * inv_len
        if cos > 0:  # face the camera (only matters for surfaces seen from behind)
            nx, ny, nz = nx * f32(-1.0), ny * f32(-1.0), nz * f32(-1.0)
        normal[0, i], normal[1, i], normal[2, i] = nx, ny, nz
        uv[0, i], uv[1, i] = u0, u1
        fp[i] = ti / (inv_len * f * _maximum(np.abs(cos), f32(0.15)))  # distance / f / |cos|
    return pts, normal, face, uv, fp


@nb.njit(parallel=True, **_jit)
def compose(hit, sky_px, albedo, sun_term, normal, th, mh, face, sky_colour, R, ambient, direct, pixels):
    """The view's colour (3,P) (before the clip to [0, 1]), camera-frame normals (3,P), depth (P,) and surface ids
    (P,) int64 from the hits' albedo, sun term max(n . sun, 0), world normals (3,N), t, primitive and face, and the
    sky's colour (3,S) at ``sky_px``: ``world._render``'s lighting and scatters. R (3,3) float32 world-to-camera;
    ambient and direct = 1 - ambient as float32."""
    f32 = np.float32
    colour = np.empty((3, pixels), np.float32)
    normals = np.zeros((3, pixels), np.float32)
    depth = np.zeros(pixels, np.float32)
    surface = np.full(pixels, -1, np.int64)
    for i in nb.prange(hit.shape[0]):
        j = hit[i]
        nx, ny, nz = normal[0, i], normal[1, i], normal[2, i]
        light = ambient * (f32(0.8) - f32(0.2) * ny) + direct * sun_term[i]  # hemispherical ambient + sun
        for c in range(3):
            colour[c, j] = albedo[c, i] * light
            normals[c, j] = R[c, 0] * nx + R[c, 1] * ny + R[c, 2] * nz
        depth[j] = th[i]
        surface[j] = np.int64(mh[i]) * 8 + face[i]  # SURFACE_STRIDE
    for i in nb.prange(sky_px.shape[0]):
        j = sky_px[i]
        for c in range(3):
            colour[c, j] = sky_colour[c, i]
    return colour, normals, depth, surface
