"""Traffic of the synthetic street (``moving_cars`` = p > 0): cars that drive in the lanes and a lead car that moves
with the camera, as rigid motions of their primitives between frames (docs/data.md, "Moving cars").

The static world (``scene``) is not changed: traffic adds cars (in the ego lane, and a lead car) and may set the
cars that stand in the oncoming lane driving. With p = 0 nothing of this module runs. Draws, all seeded:

- per street (rng ``[*key, 4]``): the oncoming lane drives with probability p (its cars come towards the camera at
  one lane speed drawn in SPEED_RANGE), the ego lane drives with probability p (then each block holds a car in it
  with probability EGO_LANE_CAR, all at one lane speed along +z), and with probability p a lead car 8-25 m ahead in
  the ego lane moves with the camera. Every value is drawn whatever p is, so raising p only adds motion.
- per block (rng ``[*key, 4, block]``): the ego lane's car of the block.

The cars of a lane share its speed, so they never run into each other. An ego-lane car that comes within 8 m
behind or 4 m ahead of the camera (ahead of the lead car's rear plus 3 m when there is one) at a frame of the
sample is left out of that sample: it would drive through the ego car or the lead car.

Motion (world frame): car c at frame f is its placement at frame 0 moved rigidly, X(f) = R_y(theta_c(f)) X(0) +
tau_c(f), R_y the yaw rotation of ``camera.rot_y``:

- DRIVE: theta = 0, tau = (0, 0, v f / FRAME_RATE), v the signed speed along the street (m/s, world +z).
- FOLLOW (moves with the camera): theta = h(f) - h(0), tau = C(f) - R_y(theta) C(0), with h and C the heading and
  centre of the left camera: the ego's translation and heading change. In the camera frame it stands still up to
  the ego's pitch and roll change between the frames (tenths of a degree).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .camera import Trajectory
from .primitives import SURFACE_STRIDE, Primitives
from .render import Rendering
from .scene import _BLOCK_OFFSET, BLOCK_LENGTH, StreetLayout, _Builder, _car, _uniform, generate_block

DRIVE, FOLLOW = 0, 1
FRAME_RATE = 10.0  # Hz, KITTI's: the drive's frames are 0.1 s apart
SPEED_RANGE = (2.0, 15.0)  # m/s of a driving lane (7-54 km/h); > 0, so every moving car has a non-zero flow
LEAD_GAP = (8.0, 25.0)  # m from the camera to the rear of the lead car
EGO_LANE_CAR = 0.4  # probability of a car per block in a driving ego lane
_BEHIND, _AHEAD, _LEAD_MARGIN = 8.0, 4.0, 3.0  # m of clearance around the camera for ego-lane cars
_MARGIN = 5.0  # m beyond the materialised stretch in which a driving car is still kept


def check_moving_cars(value) -> float:
    """``moving_cars`` as a float in [0, 1]; a ValueError naming it otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) or not 0.0 <= value <= 1.0:
        raise ValueError(f"moving_cars must be a number in [0, 1] (a probability), got {value!r}")
    return float(value)


def _rot_y(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R_y(theta) v for (N,) angles and (N,3) vectors (``camera.rot_y``: positive turns +z towards +x)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * v[:, 0] + s * v[:, 2], v[:, 1], c * v[:, 2] - s * v[:, 0]], 1)


def heading_and_centre(trajectory: Trajectory, frame: float) -> tuple[float, np.ndarray]:
    """Heading (rad, about world y) and centre (3,) world of the left camera at ``frame``."""
    T = trajectory.pose(frame)
    R = T[:3, :3].T  # camera -> world = rot_y(heading) rot_x(pitch) rot_z(roll)
    return math.atan2(R[0, 2], R[2, 2]), -R @ T[:3, 3]


def _rows(prims: Primitives, start: int, end: int) -> Primitives:
    return Primitives(*(getattr(prims, f)[start:end] for f in Primitives.__dataclass_fields__))


def _moved(prims: Primitives, theta: np.ndarray, tau: np.ndarray) -> Primitives:
    """``prims`` moved rigidly: centres R_y(theta) c + tau, yaws + theta; theta (M,), tau (M,3)."""
    return Primitives(prims.kind, _rot_y(theta, prims.center) + tau, prims.half, prims.yaw + theta,
                      prims.material, prims.params)  # fmt: skip


@dataclass(frozen=True)
class Traffic:
    """The moving cars of a world of ``num_primitives`` primitives, C cars.

    rows (R,) int: the primitive rows that move; car (R,) int: the car (0..C-1) of each row; kind (C,) DRIVE or
    FOLLOW; speed (C,) m/s along world z (DRIVE; 0 for FOLLOW); trajectory: the ego drive (FOLLOW cars).
    """

    rows: np.ndarray
    car: np.ndarray
    kind: np.ndarray
    speed: np.ndarray
    trajectory: Trajectory
    num_primitives: int

    def __len__(self) -> int:
        return len(self.kind)

    @cached_property
    def car_of(self) -> np.ndarray:
        """(num_primitives,) int: the car of each primitive, -1 for the static world."""
        table = np.full(self.num_primitives, -1, np.int64)
        table[self.rows] = self.car
        return table

    def rigid(self, frame: float) -> tuple[np.ndarray, np.ndarray]:
        """theta (C,) and tau (C,3) of every car at ``frame``: X(frame) = R_y(theta) X(0) + tau (world)."""
        theta, tau = np.zeros(len(self)), np.zeros((len(self), 3))
        tau[:, 2] = self.speed * (frame / FRAME_RATE)
        if np.any(self.kind == FOLLOW):
            h0, c0 = heading_and_centre(self.trajectory, 0.0)
            h, c = heading_and_centre(self.trajectory, frame)
            follow = self.kind == FOLLOW
            theta[follow] = h - h0
            tau[follow] = c - _rot_y(np.array([h - h0]), c0[None])[0]
        return theta, tau

    def apply(self, prims: Primitives, frame: float) -> Primitives:
        """``prims`` (the world's, cars at frame 0) with every car moved to where it is at ``frame``."""
        theta, tau = self.rigid(frame)
        center, yaw = prims.center.copy(), prims.yaw.copy()
        center[self.rows] = _rot_y(theta[self.car], center[self.rows]) + tau[self.car]
        yaw[self.rows] += theta[self.car]
        return Primitives(prims.kind, center, prims.half, yaw, prims.material, prims.params)

    def displacement(
        self, points: np.ndarray, car: np.ndarray, frame_from: float, frame_to: float
    ) -> np.ndarray:
        """X(frame_to) - X(frame_from), (N,3) world, of the material points of cars ``car`` (N,) that are at
        ``points`` (N,3) world at ``frame_to``."""
        th0, tau0 = self.rigid(frame_from)
        th1, tau1 = self.rigid(frame_to)
        reference = _rot_y(-th1[car], points - tau1[car])  # where the point is at frame 0
        return points - (_rot_y(th0[car], reference) + tau0[car])


def build_traffic(
    layout: StreetLayout, key: Sequence[int], moving_cars: float, static: Primitives,
    road_cars: list[tuple[int, int]], blocks: range, frames: Sequence[float],
) -> tuple[Primitives, Traffic]:  # fmt: skip
    """The traffic of a stretch: (cars to append to ``static``, Traffic of the world static + cars).

    ``static``: the world's primitives from ``blocks`` (the materialised blocks); ``road_cars``: its rows [start,
    end) of the cars standing in the oncoming lane; ``frames``: the frames the world is seen at.
    """
    p = moving_cars
    rng = np.random.default_rng([*key, 4])
    oncoming_moves, oncoming_speed = bool(rng.random() < p), _uniform(rng, *SPEED_RANGE)
    ego_moves, ego_speed = bool(rng.random() < p), _uniform(rng, *SPEED_RANGE)
    lead = bool(rng.random() < p)
    gap, lateral = _uniform(rng, *LEAD_GAP), _uniform(rng, -0.15, 0.15)
    builder = _Builder()
    _car(builder, rng, 0.0, 0.0)
    lead_car = builder.build()

    z_lo, z_hi = min(blocks) * BLOCK_LENGTH, (max(blocks) + 1) * BLOCK_LENGTH
    reach = SPEED_RANGE[1] / FRAME_RATE * max(abs(f) for f in frames) + BLOCK_LENGTH
    near = range(math.floor((z_lo - reach) / BLOCK_LENGTH), math.floor((z_hi + reach) / BLOCK_LENGTH) + 1)
    seen = lambda z, v: any(z_lo - _MARGIN <= z + v * f / FRAME_RATE <= z_hi + _MARGIN for f in frames)
    rows, cars, kinds, speeds, parts = [], [], [], [], []
    n = len(static)

    def add(car_rows: np.ndarray, kind: int, speed: float) -> None:
        rows.append(car_rows)
        cars.append(np.full(len(car_rows), len(kinds)))
        kinds.append(kind)
        speeds.append(speed)

    def append(part: Primitives, kind: int, speed: float) -> None:
        nonlocal n
        parts.append(part)
        add(np.arange(n, n + len(part)), kind, speed)
        n += len(part)

    if oncoming_moves:
        for start, end in road_cars:
            add(np.arange(start, end), DRIVE, -oncoming_speed)
        for block in (b for b in near if b not in blocks):  # standing cars of blocks not materialised
            found: list[tuple[int, int]] = []
            prims = generate_block(layout, key, block, found)
            for start, end in found:
                if seen(prims.center[start, 2], -oncoming_speed):
                    append(_rows(prims, start, end), DRIVE, -oncoming_speed)
    if ego_moves:
        ahead = gap + 2 * lead_car.half[0, 2] + _LEAD_MARGIN if lead else _AHEAD
        cams = [layout.trajectory.distance(f) for f in frames]
        for block in near:
            block_rng = np.random.default_rng([*key, 4, block + _BLOCK_OFFSET])
            if not block_rng.random() < EGO_LANE_CAR:
                continue
            x = layout.lane_x + _uniform(block_rng, -0.15, 0.15)
            z = block * BLOCK_LENGTH + _uniform(block_rng, 2.5, 9.5)
            builder = _Builder()
            _car(builder, block_rng, x, z)
            car = builder.build()
            half = car.half[0, 2] + 0.2  # + the reach of a yaw of a few degrees
            at = [z + ego_speed * f / FRAME_RATE for f in frames]
            clear = all(zf - half > s + ahead or zf + half < s - _BEHIND for zf, s in zip(at, cams))
            if clear and seen(z, ego_speed):
                append(car, DRIVE, ego_speed)
    if lead:
        h0, c0 = heading_and_centre(layout.trajectory, 0.0)
        offset = _rot_y(np.array([h0]), np.array([[lateral, 0.0, gap + lead_car.half[0, 2]]]))[0]
        tau = np.array([c0[0], 0.0, c0[2]]) + offset
        m = len(lead_car)
        append(_moved(lead_car, np.full(m, h0), np.tile(tau, (m, 1))), FOLLOW, 0.0)
    if len(kinds) >= 255:
        raise ValueError(f"{len(kinds)} moving cars: moving_id holds at most 254")
    cat = lambda xs, dtype: np.concatenate(xs).astype(dtype) if xs else np.zeros(0, dtype)
    extra = Primitives.concat(parts) if parts else _rows(static, 0, 0)
    traffic = Traffic(cat(rows, np.int64), cat(cars, np.int64), np.array(kinds, np.int64),
                      np.array(speeds, np.float64), layout.trajectory, n)  # fmt: skip
    return extra, traffic


def scene_flow(
    traffic: Traffic,
    view: Rendering,
    world_to_cam: np.ndarray,
    K: np.ndarray,
    frame: float,
    frame_prev: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Scene flow and moving-car ids of a view at ``frame`` (T_world_to_cam (4,4), K (3,3)) of ``traffic``'s world.

    Returns flow (3,H,W) float32: X_frame(p) - X_frame_prev(the same material point), both in this camera's frame
    (metres; 0 on the static world and the sky), and ids (H,W) uint8: 1 + the car seen at p, 0 for the static
    world and the sky.
    """
    H, W = view.depth.shape
    m = view.surface // SURFACE_STRIDE
    car = np.where(view.surface >= 0, traffic.car_of[np.maximum(m, 0)], -1)
    v, u = np.nonzero(car >= 0)
    z = view.depth[v, u].astype(np.float64)
    X = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], 1)  # camera frame, (N,3)
    R, t = world_to_cam[:3, :3], world_to_cam[:3, 3]
    d = traffic.displacement((X - t) @ R, car[v, u], frame_prev, frame)  # world
    flow = np.zeros((3, H, W), np.float32)
    flow[:, v, u] = (d @ R.T).T
    return flow, (car + 1).astype(np.uint8)
