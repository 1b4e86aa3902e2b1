"""``SyntheticWorld``: one procedural street (a stretch of it) with its ego drive, rendering and ray queries."""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Sequence
from typing import NamedTuple

import numpy as np

from ... import kernels
from .hits import Hits, Params
from .materials import FACADE_GENERATORS, FACADE_STYLES, SHADER_GENERATORS, mix
from .plain import check_plain_share, paint_plain
from .raycast import BOX, PLANE, SURFACE_STRIDE, Primitives, _cast, cast_rays, surface_frame
from .render import _CLOUD, _HORIZON, _ZENITH, Rendering, hit_frames
from .scene import BLOCK_LENGTH, FACADE, NUM_MATERIALS, StreetLayout, generate_block, street_base
from .shading import shade_groups
from .textures import Fbm
from .traffic import Traffic, build_traffic, check_moving_cars

VIEW_DISTANCE = 150.0  # m of street generated ahead of the cameras


def _warm_allocator() -> None:
    """Let malloc keep the memory of freed temporaries instead of handing it back to the system at once.

    A view allocates many per-pixel temporaries of 0.1-1 MB. glibc serves blocks above its mmap threshold (128 KiB
    at start) with fresh pages and returns freed memory beyond a trim threshold at once, so the next temporaries
    page-fault again: without this, about 4,500 faults per training sample at 128x416, 17% of its CPU time on the
    project's VM. Freeing one mmapped block raises both thresholds (glibc adjusts them to its size and twice that),
    after which temporaries reuse the heap. One 16 MiB block, never touched (no memory used); with another
    allocator it is just a short-lived allocation.
    """
    np.empty(16 << 20, np.uint8)


_warm_allocator()


class RayHits(NamedTuple):
    """Result of ``SyntheticWorld.intersect`` for N rays o + t d.

    t (N,) ray parameter of the nearest hit, inf where the ray escapes to the sky (the Euclidean distance when d
    is unit); normal (N,3) unit, world frame, facing the ray (0 where no hit); surface (N,) id as in ``Rendering``
    (-1 where no hit).
    """

    t: np.ndarray
    normal: np.ndarray
    surface: np.ndarray


class SyntheticWorld:
    """A street scene, a pure function of ``key``; the stretch z in ``z_range`` (world metres) is materialised.

    The street is endless: stretches of the same key agree wherever they overlap (blocks are generated
    independently). ``camera_pose(frame)`` follows the scene's ego drive; ``z_range=None`` covers ``frames`` (None:
    frame 0). ``moving_cars`` > 0 adds traffic (``traffic``, docs/data.md "Moving cars") for the views at ``frames``:
    the world holds the cars at frame 0, ``at(frame)`` moves them; 0 (default) is the static world. ``plain_share``
    > 0 paints that share of the surfaces in one flat colour (``plain.paint_plain``, docs/data.md "Textureless
    surfaces"); 0 (default) is the textured world.

    Example:
        >>> from selfsup_geo.data.synthetic import SyntheticWorld, kitti_intrinsics
        >>> world = SyntheticWorld(key=(0, 7))
        >>> out = world.render(world.camera_pose(0), kitti_intrinsics(128, 416), 128, 416)
        >>> out.image.shape, out.depth.shape, out.normals.shape
        ((128, 416, 3), (128, 416), (128, 416, 3))
    """

    def __init__(
        self,
        key: int | Sequence[int] = 0,
        z_range: tuple[float, float] | None = None,
        moving_cars: float = 0.0,
        frames: Iterable[float] | None = None,
        plain_share: float = 0.0,
    ) -> None:
        self.key = (key,) if isinstance(key, int) else tuple(int(k) for k in key)
        if any(k < 0 for k in self.key):
            raise ValueError(f"key must hold non-negative integers, got {self.key}")
        self.moving_cars = check_moving_cars(moving_cars)
        self.plain_share = check_plain_share(plain_share)
        self.frames = [0.0] if frames is None else [float(f) for f in frames]
        if not self.frames:
            raise ValueError("frames must name at least one frame, got none")
        self.layout = StreetLayout.sample(self.key)
        if z_range is None:
            z_range = self.z_range_for(self.layout, self.frames)
        z_min, z_max = z_range
        if not z_max > z_min:
            raise ValueError(f"z_range must be (z_min, z_max) with z_max > z_min, got {z_range}")
        blocks = range(math.floor(z_min / BLOCK_LENGTH), math.floor(z_max / BLOCK_LENGTH) + 1)
        self.z_range = (float(z_min), float(z_max))
        # Traffic (moving_cars > 0, ``traffic``): the rows of the cars standing in the oncoming lane, which may drive.
        road_cars: list[tuple[int, int]] | None = [] if self.moving_cars > 0 else None
        parts, n = [street_base(self.layout)], 0
        for b in blocks:
            n += len(parts[-1])
            found: list[tuple[int, int]] = []
            parts.append(generate_block(self.layout, self.key, b, found))
            if road_cars is not None:
                road_cars += [(n + start, n + end) for start, end in found]
        self.primitives = Primitives.concat(parts)
        self.traffic: Traffic | None = None
        if road_cars is not None:
            cars, self.traffic = build_traffic(self.layout, self.key, self.moving_cars, self.primitives, road_cars,
                                               blocks, self.frames)  # fmt: skip
            self.primitives = Primitives.concat([self.primitives, cars])
        self.primitives = paint_plain(self.primitives, self.plain_share)
        self._reference = self.primitives

    @classmethod
    def for_frames(
        cls, key: int | Sequence[int], frames: Iterable[float], moving_cars: float = 0.0, plain_share: float = 0.0
    ) -> SyntheticWorld:
        """The stretch seen from the cameras at ``frames`` of the drive (from just behind to VIEW_DISTANCE ahead)."""
        key = (key,) if isinstance(key, int) else tuple(key)
        frames = list(frames)
        return cls(key, cls.z_range_for(StreetLayout.sample(key), frames), moving_cars, frames, plain_share)

    def at(self, frame: float) -> SyntheticWorld:
        """The world at ``frame`` of the drive: every moving car (``traffic``) where it is then; ``self`` for a static
        world. The world itself holds the cars at frame 0. Render and intersect the views of a frame with it."""
        if self.traffic is None:
            return self
        self._tables  # noqa: B018 - made once, then shared by the copies
        moved = copy.copy(self)
        moved.primitives = self.traffic.apply(self._reference, frame)
        return moved  # shares the shading tables: they do not depend on positions

    @staticmethod
    def z_range_for(layout: StreetLayout, frames: Iterable[float]) -> tuple[float, float]:
        """z range to materialise for cameras at ``frames``: one block behind (objects reach past their block)."""
        s = [layout.trajectory.distance(f) for f in frames]
        return min(s) - BLOCK_LENGTH, max(s) + VIEW_DISTANCE

    def camera_pose(self, frame: float) -> np.ndarray:
        """T_world_to_cam (4,4) of the left camera at ``frame`` of the drive (any real number)."""
        return self.layout.trajectory.pose(frame)

    def render(self, world_to_cam: np.ndarray, K: np.ndarray, height: int, width: int) -> Rendering:
        """Image, z-depth, camera-frame normals and surface ids seen by a camera T_world_to_cam (4,4), K (3,3)."""
        return _render(self.primitives, self._tables, self.layout.sun, self.layout.ambient, world_to_cam, K,
                       height, width)  # fmt: skip

    @property
    def _tables(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-primitive tables shared by all views: the code of its shader (uint8: kind and material, and the style
        of a facade) by primitive + 1, and the parameters transposed, (NUM_PARAMS, M)."""
        if getattr(self, "_shading_tables", None) is None:
            p = self.primitives
            style = np.where(p.material == FACADE, p.params[:, 7].astype(np.int64), 0)
            codes = ((p.kind * NUM_MATERIALS + p.material) * FACADE_STYLES + style).astype(np.uint8)
            # Indexed by primitive + 1: the sky (primitive -1) gets code 255, after every shader's.
            self._shading_tables = (
                np.concatenate([[255], codes]).astype(np.uint8),
                np.ascontiguousarray(p.params.T),
            )
        return self._shading_tables

    def intersect(self, origins: np.ndarray, dirs: np.ndarray) -> RayHits:
        """Nearest hits of arbitrary rays origins + t dirs, world frame (e.g. LiDAR beams).

        origins: (N,3) or one (3,) origin for all rays; dirs: (N,3), not necessarily unit.
        """
        dirs = np.asarray(dirs, np.float64)
        origins = np.asarray(origins, np.float64)
        if dirs.ndim != 2 or dirs.shape[1] != 3:
            raise ValueError(f"dirs must be (N, 3), got {dirs.shape}")
        if origins.shape not in ((3,), dirs.shape):
            raise ValueError(f"origins must be (3,) or (N, 3) like dirs {dirs.shape}, got {origins.shape}")
        origins = np.broadcast_to(origins, dirs.shape)
        t, m = cast_rays(self.primitives, origins, dirs)
        hit = np.nonzero(m >= 0)[0]
        normal = np.zeros_like(dirs)
        surface = np.full(len(dirs), -1, np.int64)
        n, face, _ = surface_frame(self.primitives, origins[hit] + t[hit, None] * dirs[hit], m[hit])
        n[np.einsum("ni,ni->n", n, dirs[hit]) > 0] *= -1.0
        normal[hit] = n
        surface[hit] = m[hit] * SURFACE_STRIDE + face
        return RayHits(t, normal, surface)

    def is_planar(self, surface: np.ndarray) -> np.ndarray:
        """True where a surface id (from ``render`` or ``intersect``) lies on a plane (road, box face), not on a
        curved surface (tree canopies and trunks, poles) or the sky. Same shape as ``surface``."""
        surface = np.asarray(surface)
        kind = self.primitives.kind[np.maximum(surface, 0) // SURFACE_STRIDE]
        return (surface >= 0) & ((kind == PLANE) | (kind == BOX))


def _shader(code: int):
    material, style = (code // FACADE_STYLES) % NUM_MATERIALS, code % FACADE_STYLES
    return FACADE_GENERATORS[style] if material == FACADE else SHADER_GENERATORS[material]


def _render(
    prims: Primitives,
    tables: tuple[np.ndarray, np.ndarray],
    sun: np.ndarray,
    ambient: float,
    world_to_cam: np.ndarray,
    K: np.ndarray,
    H: int,
    W: int,
) -> Rendering:
    """Render ``prims`` (with ``SyntheticWorld._tables``) seen by a pinhole camera at (H, W); see ``render.render``.

    The same computation as ``render.render``, organised for speed: hits sorted by shader (contiguous slices),
    per-primitive tables gathered per hit, and the noise of all shaders and of the sky evaluated in one batch.
    """
    origin, dirs, t, m = _cast(prims, world_to_cam, K, H, W)
    dirs, t, m = dirs.reshape(3, -1), t.reshape(-1), m.reshape(-1)
    f = float(np.sqrt(K[0, 0] * K[1, 1]))
    # Pixels sorted by shader (the sky, code 255, last), each group in raster order: geometry and shaders then work
    # on contiguous slices, not gathers. Per-hit vectors are stored planar, (3,N), and handed on as (N,3) views:
    # component access stays contiguous.
    codes, params_t = tables
    code = codes.take(m + 1)
    if kernels.numba_enabled():  # the same arithmetic as below, as a counting sort and one pass over the hits
        from ...kernels.hits import hit_geometry, sort_by_shader

        with kernels.launch():  # one thread: the renderer runs in one process per core
            order, ends = sort_by_shader(code)
            hit = order[: ends[254]]
            table = np.stack(prims._frame_tables(np.float32))
            pts, normal, face, uv, fp = hit_geometry(hit, dirs, t, m, prims.kind, table,
                                                     origin.astype(np.float32), np.float32(f))
        pts, normal, uv, mh, th = pts.T, normal.T, uv.T, m[hit], t[hit]
    else:
        order = np.argsort(code, kind="stable")
        ends = np.cumsum(np.bincount(code, minlength=256))
        hit = order[: ends[254]]
        mh, th = m[hit], t[hit]
        pts, normal, face, uv, fp = hit_frames(prims, origin, np.take(dirs, hit, axis=1), th, mh, f)
    sky_px = order[ends[254] :]

    jobs, slices = [], []
    for c in np.flatnonzero(np.diff(ends[:255], prepend=0)).tolist():
        s = slice(int(ends[c - 1]) if c else 0, int(ends[c]))
        # One primitive (the road): its parameters broadcast instead of being gathered per pixel.
        jobs.append((_shader(c), Hits(pts[s], face[s], uv[s], fp[s], Params(params_t, mh[s]))))
        slices.append(s)
    sky_dirs = np.take(dirs, sky_px, axis=1).T
    clouds, sky_finish = _sky(sky_dirs, f)
    albedos, (cloud_noise,) = shade_groups(jobs, (clouds,))
    albedo = np.empty((3, len(hit)), np.float32)
    for s, a in zip(slices, albedos):
        albedo[:, s] = a

    sun_term = np.maximum(normal @ sun.astype(np.float32), 0.0)
    R = world_to_cam[:3, :3].astype(np.float32)
    sky_colour = sky_finish(cloud_noise)
    if kernels.numba_enabled() and type(ambient) is float:  # a Python float: numpy rounds it to float32 as here
        from ...kernels.hits import compose

        with kernels.launch():
            colour, normals, depth, surface = compose(
                hit, sky_px, albedo, sun_term, normal.T, th, mh, face, sky_colour, R, np.float32(ambient),
                np.float32(1.0 - ambient), H * W)  # fmt: skip
    else:
        light = ambient * (0.8 - 0.2 * normal[:, 1]) + (1.0 - ambient) * sun_term  # hemispherical ambient + sun
        colour = np.empty((3, H * W), np.float32)
        normals = np.zeros((3, H * W), np.float32)
        for i in range(3):  # scatters into row views (1-D fancy assignment: twice as fast as colour[i, hit])
            albedo[i] *= light
            row = colour[i]
            row[hit] = albedo[i]
            row[sky_px] = sky_colour[i]
            n = R[i, 0] * normal[:, 0]
            n += R[i, 1] * normal[:, 1]
            n += R[i, 2] * normal[:, 2]
            normals[i][hit] = n
        depth = np.zeros(H * W, np.float32)
        depth[hit] = th
        surface = np.full(H * W, -1, np.int64)
        surface[hit] = mh * SURFACE_STRIDE + face
    np.clip(colour, 0.0, 1.0, out=colour)
    return Rendering(
        colour.reshape(3, H, W).transpose(1, 2, 0),
        depth.reshape(H, W),
        normals.reshape(3, H, W).transpose(1, 2, 0),
        surface.reshape(H, W),
    )


def _sky(dirs: np.ndarray, f: float):
    """``render.sky`` in two steps: the cloud noise request, and a function of its value giving the colours (3,N)."""
    d = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    el = np.maximum(-d[:, 1], 1e-3)
    # Clouds on a plane at infinity, in units of its height: coordinates d_xz / elevation.
    fp = 1.0 / (f * el * el)
    request = Fbm(d[:, 0] / el, d[:, 2] / el, fp, 9, wavelength=3.0, octaves=3)

    def finish(noise: np.ndarray) -> np.ndarray:
        colour = mix(_HORIZON[:, None], _ZENITH[:, None], np.clip(el / 0.5, 0.0, 1.0))
        cloud = np.clip(1.6 * noise, 0.0, 1.0)
        return mix(colour, _CLOUD[:, None], 0.8 * cloud * np.clip(el / 0.1, 0.0, 1.0))

    return request, finish
