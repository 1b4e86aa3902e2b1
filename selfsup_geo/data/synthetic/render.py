"""Pinhole rendering: cast a ray per pixel, shade the nearest hit, sky where nothing is hit.

Shading is Lambertian from a fixed sun plus a hemispherical ambient term, a function of the world point and normal
only (no view dependence), so the same surface point has the same colour in every view.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .raycast import SURFACE_STRIDE, Primitives, cast_image, groups, surface_frame
from .scene import NUM_MATERIALS
from .shading import SHADERS
from .textures import fbm, mix

_HORIZON = np.array([0.80, 0.85, 0.90], np.float32)
_ZENITH = np.array([0.40, 0.56, 0.84], np.float32)
_CLOUD = np.array([0.93, 0.93, 0.94], np.float32)


class Rendering(NamedTuple):
    """One rendered view (numpy).

    image (H,W,3) float32 in [0,1]; depth (H,W) float32 z-depth, 0 where sky; normals (H,W,3) float32 unit, camera
    frame, facing the camera, 0 where sky; surface (H,W) int64: primitive * 8 + face, -1 where sky (equal ids are
    one smooth surface: a box face, a sphere, the road). image and normals are channel-major views
    (``.transpose(2, 0, 1)`` is contiguous, as torch wants it).
    """

    image: np.ndarray
    depth: np.ndarray
    normals: np.ndarray
    surface: np.ndarray


def sky(dirs: np.ndarray, f: float) -> np.ndarray:
    """Sky colour for world ray directions (N,3): a gradient with soft clouds, a function of direction only."""
    d = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    el = np.maximum(-d[:, 1], 1e-3)
    colour = mix(_HORIZON, _ZENITH, np.clip(el / 0.5, 0.0, 1.0))
    # Clouds on a plane at infinity, in units of its height: coordinates d_xz / elevation.
    fp = 1.0 / (f * el * el)
    cloud = np.clip(1.6 * fbm(d[:, 0] / el, d[:, 2] / el, fp, 9, wavelength=3.0, octaves=3), 0.0, 1.0)
    return mix(colour, _CLOUD, 0.8 * cloud * np.clip(el / 0.1, 0.0, 1.0))


def hit_frames(prims: Primitives, origin: np.ndarray, d: np.ndarray, th: np.ndarray, mh: np.ndarray, f: float):
    """The geometry the shaders need at N hits: rays d (3,N) float32 from ``origin`` (3,), ray parameters th (N,),
    primitives mh (N,), focal length f. Returns points, normals facing the camera (N,3) (views of planar arrays),
    faces (N,) int, surface coordinates uv (N,2) and the texture footprint fp (N,): distance / f / |cos|."""
    pts = (origin.astype(np.float32)[:, None] + th * d).T
    normal, face, uv = surface_frame(prims, pts, mh)
    inv_len = 1.0 / np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    cos = (normal[:, 0] * d[0] + normal[:, 1] * d[1] + normal[:, 2] * d[2]) * inv_len
    normal[cos > 0] *= -1.0  # face the camera (only matters for surfaces seen from behind)
    fp = th / (inv_len * f * np.maximum(np.abs(cos), 0.15))
    return pts, normal, face, uv, fp


def render(
    prims: Primitives,
    sun: np.ndarray,
    ambient: float,
    world_to_cam: np.ndarray,
    K: np.ndarray,
    height: int,
    width: int,
) -> Rendering:
    """Render ``prims`` seen by a pinhole camera (T_world_to_cam (4,4), K (3,3)) at (height, width).

    ``sun``: unit vector towards the sun (world); ``ambient`` in [0, 1]: share of light that is not direct sun.
    """
    H, W = height, width
    origin, dirs, t, m = cast_image(prims, world_to_cam, K, H, W)
    f = float(np.sqrt(K[0, 0] * K[1, 1]))
    hit = np.nonzero(m >= 0)[0]
    # Hits sorted by (kind, material): geometry and shaders then work on contiguous slices, not gathers. Per-hit
    # vectors are stored planar, (3,N), and handed on as (N,3) views: component access stays contiguous.
    group = prims.kind * NUM_MATERIALS + prims.material  # per primitive
    hit = hit[np.argsort(group[m[hit]].astype(np.uint8), kind="stable")]
    mh, th = m[hit], t[hit]
    pts, normal, face, uv, fp = hit_frames(prims, origin, np.take(dirs, hit, axis=1), th, mh, f)

    albedo = np.empty((3, len(hit)), np.float32).T
    for g, s in groups(group[mh]):
        ms = mh[s]
        # One primitive (the road): broadcast its parameters instead of gathering them per pixel.
        params = prims.params[ms[:1]] if np.all(ms == ms[0]) else prims.params[ms]
        albedo[s] = SHADERS[int(g) % NUM_MATERIALS](pts[s], face[s], uv[s], fp[s], params)
    sun_term = np.maximum(normal @ sun.astype(np.float32), 0.0)
    light = ambient * (0.8 - 0.2 * normal[:, 1]) + (1.0 - ambient) * sun_term  # hemispherical ambient + sun
    R = world_to_cam[:3, :3].astype(np.float32)
    colour = np.empty((3, H * W), np.float32)
    normals = np.zeros((3, H * W), np.float32)
    for i in range(3):
        colour[i, hit] = albedo[:, i] * light
        normals[i, hit] = R[i, 0] * normal[:, 0] + R[i, 1] * normal[:, 1] + R[i, 2] * normal[:, 2]
    sky_px = np.nonzero(m < 0)[0]
    colour[:, sky_px] = sky(np.take(dirs, sky_px, axis=1).T, f).T
    depth = np.zeros(H * W, np.float32)
    depth[hit] = th
    surface = np.full(H * W, -1, np.int64)
    surface[hit] = mh * SURFACE_STRIDE + face
    return Rendering(
        np.clip(colour, 0.0, 1.0).reshape(3, H, W).transpose(1, 2, 0),
        depth.reshape(H, W),
        normals.reshape(3, H, W).transpose(1, 2, 0),
        surface.reshape(H, W),
    )
