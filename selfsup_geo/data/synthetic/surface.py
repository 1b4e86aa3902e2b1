"""Surface geometry at ray hits: outward normals, faces and surface coordinates per primitive kind."""

from __future__ import annotations

import itertools

import numpy as np

from .primitives import BOX, CYLINDER, PLANE, Primitives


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
