"""KITTI-like stereo rig and the smooth ego trajectory of a drive.

Camera frame: x right, y down, z forward. Poses are 4x4 ``T_a_to_b`` (map camera-a coordinates to camera b);
a camera's pose in the world is given as ``T_world_to_cam``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

KITTI_FX, KITTI_FY, KITTI_CX, KITTI_CY = 0.58, 1.92, 0.5, 0.5  # fractions of W and H, as monodepth2
BASELINE = 0.54  # m, right camera at +baseline along camera x
CAMERA_HEIGHT = 1.65  # m above the road


def kitti_intrinsics(height: int, width: int) -> np.ndarray:
    """KITTI's normalised intrinsics at (height, width): [[0.58W, 0, 0.5W], [0, 1.92H, 0.5H], [0, 0, 1]], (3,3)."""
    return np.array(
        [
            [KITTI_FX * width, 0.0, KITTI_CX * width],
            [0.0, KITTI_FY * height, KITTI_CY * height],
            [0.0, 0.0, 1.0],
        ]
    )


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation about y (yaw); positive turns +z towards +x (to the right)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Wave:
    """amplitude * sin(2 pi x / period + phase): the smooth wobbles of a drive."""

    amplitude: float
    period: float
    phase: float

    def __call__(self, x: float) -> float:
        return self.amplitude * math.sin(2.0 * math.pi * x / self.period + self.phase)

    def slope(self, x: float) -> float:
        w = 2.0 * math.pi / self.period
        return self.amplitude * w * math.cos(w * x + self.phase)


@dataclass(frozen=True)
class Trajectory:
    """Ego motion of a drive along the street (+z), a pure function of the (real) frame number.

    Distance s(f) = start + speed f + surge(f): 0.5 to 1.5 m per frame. The camera drifts laterally around
    ``lane_x``, heads along its path plus a small yaw wobble (well under 2 degrees per frame), and pitches and
    rolls slightly, like a car on its suspension.
    """

    start: float
    speed: float
    surge: Wave
    lane_x: float
    drift: Wave
    yaw: Wave
    pitch: Wave
    roll: Wave
    height: float = CAMERA_HEIGHT

    @staticmethod
    def sample(rng: np.random.Generator, lane_x: float) -> Trajectory:
        speed = rng.uniform(0.6, 1.4)
        deg = math.pi / 180.0

        def wave(amp: float, lo: float, hi: float) -> Wave:
            return Wave(amp, rng.uniform(lo, hi), rng.uniform(0.0, 2.0 * math.pi))

        return Trajectory(
            start=rng.uniform(0.0, 12.0),
            speed=speed,
            surge=wave(rng.uniform(0.0, 0.1), 40.0, 80.0),  # frames; |d surge / df| <= 0.016 m
            lane_x=lane_x,
            drift=wave(rng.uniform(0.0, 0.35), 40.0, 120.0),  # metres of street
            yaw=wave(rng.uniform(0.0, 1.5) * deg, 15.0, 40.0),
            pitch=wave(rng.uniform(0.0, 0.5) * deg, 8.0, 20.0),
            roll=wave(rng.uniform(0.0, 0.3) * deg, 8.0, 20.0),
        )

    def distance(self, frame: float) -> float:
        """Position along the street (world z, metres) at ``frame``."""
        return self.start + self.speed * frame + self.surge(frame)

    def pose(self, frame: float) -> np.ndarray:
        """T_world_to_cam of the left camera at ``frame``, (4,4) float64."""
        s = self.distance(frame)
        heading = math.atan(self.drift.slope(s)) + self.yaw(s)
        R = rot_y(heading) @ _rot_x(self.pitch(s)) @ _rot_z(self.roll(s))  # camera -> world
        C = np.array([self.lane_x + self.drift(s), -self.height, s])
        T = np.eye(4)
        T[:3, :3] = R.T
        T[:3, 3] = -R.T @ C
        return T
