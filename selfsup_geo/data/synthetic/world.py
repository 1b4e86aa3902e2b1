"""``SyntheticWorld``: one procedural street (a stretch of it) with its ego drive, rendering and ray queries."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import NamedTuple

import numpy as np

from .raycast import BOX, PLANE, SURFACE_STRIDE, Primitives, cast_rays, surface_frame
from .render import Rendering, render
from .scene import BLOCK_LENGTH, StreetLayout, generate_block, street_base

VIEW_DISTANCE = 150.0  # m of street generated ahead of the cameras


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
    independently). ``camera_pose(frame)`` follows the scene's ego drive; ``z_range=None`` covers frame 0.

    Example:
        >>> from selfsup_geo.data.synthetic import SyntheticWorld, kitti_intrinsics
        >>> world = SyntheticWorld(key=(0, 7))
        >>> out = world.render(world.camera_pose(0), kitti_intrinsics(128, 416), 128, 416)
        >>> out.image.shape, out.depth.shape, out.normals.shape
        ((128, 416, 3), (128, 416), (128, 416, 3))
    """

    def __init__(self, key: int | Sequence[int] = 0, z_range: tuple[float, float] | None = None) -> None:
        self.key = (key,) if isinstance(key, int) else tuple(int(k) for k in key)
        if any(k < 0 for k in self.key):
            raise ValueError(f"key must hold non-negative integers, got {self.key}")
        self.layout = StreetLayout.sample(self.key)
        if z_range is None:
            z_range = self.z_range_for(self.layout, [0])
        z_min, z_max = z_range
        if not z_max > z_min:
            raise ValueError(f"z_range must be (z_min, z_max) with z_max > z_min, got {z_range}")
        blocks = range(math.floor(z_min / BLOCK_LENGTH), math.floor(z_max / BLOCK_LENGTH) + 1)
        self.z_range = (float(z_min), float(z_max))
        self.primitives = Primitives.concat(
            [street_base(self.layout)] + [generate_block(self.layout, self.key, b) for b in blocks]
        )

    @classmethod
    def for_frames(cls, key: int | Sequence[int], frames: Iterable[float]) -> SyntheticWorld:
        """The stretch seen from the cameras at ``frames`` of the drive (from just behind to VIEW_DISTANCE ahead)."""
        key = (key,) if isinstance(key, int) else tuple(key)
        return cls(key, cls.z_range_for(StreetLayout.sample(key), frames))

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
        return render(self.primitives, self.layout.sun, self.layout.ambient, world_to_cam, K, height, width)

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
