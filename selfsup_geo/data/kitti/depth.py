"""Sparse depth ground truth from a velodyne scan, as the KITTI Eigen protocol (and monodepth2) computes it."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from .calib import KittiCalibration, load_raw_calibration
from .io import load_velodyne_points


class ProjectedPoints(NamedTuple):
    """Velodyne points that land in the image: integer pixel (u, v) columns/rows and their depth, (N,) each."""

    u: np.ndarray
    v: np.ndarray
    depth: np.ndarray


def project_velodyne(
    calib: KittiCalibration,
    points: np.ndarray,
    cam: int = 2,
    vel_depth: bool = True,
    one_based: bool = True,
    image_size: tuple[int, int] | None = None,
) -> ProjectedPoints:
    """Project a scan into rectified camera ``cam``.

    Steps: keep x >= 0 (in front of the LiDAR); ``p = P_rect_0c R_rect_00 velo_to_cam [x y z 1]``; divide by
    p_z (points with p_z <= 0, behind the camera plane, are dropped: they would project mirrored); pixel =
    ``round(p_xy) - 1`` when ``one_based`` (the MATLAB-era convention monodepth2 keeps, so Eigen numbers
    compare), else ``round(p_xy)`` (pixel centres at integers, aligned with the image); keep pixels inside
    ``image_size`` (default S_rect_02). Depth is the velodyne x (forward distance) when ``vel_depth``, else the
    camera z-depth p_z.

    Args:
        points: (N, 3+) velodyne x y z [reflectance].
    """
    H, W = calib.image_size if image_size is None else image_size
    points = np.asarray(points, np.float64)
    points = points[points[:, 0] >= 0, :3]
    p = np.c_[points, np.ones(len(points))] @ calib.velo_to_rect_image(cam).T  # (N, 3)
    in_front = p[:, 2] > 0
    points, p = points[in_front], p[in_front]
    uv = np.round(p[:, :2] / p[:, 2:3]) - (1 if one_based else 0)
    u, v = uv[:, 0].astype(np.int64), uv[:, 1].astype(np.int64)
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    depth = points[:, 0] if vel_depth else p[:, 2]
    return ProjectedPoints(u[inside], v[inside], depth[inside].astype(np.float32))


def depth_map_from_points(projected: ProjectedPoints, image_size: tuple[int, int]) -> np.ndarray:
    """(H, W) float32 map of projected points; several points on one pixel keep the NEAREST; 0 = no point."""
    H, W = image_size
    depth = np.full(H * W, np.inf, np.float32)
    np.minimum.at(depth, projected.v * W + projected.u, projected.depth)  # unbuffered: duplicates reduce by min
    depth[~np.isfinite(depth)] = 0.0
    return depth.reshape(H, W)


def generate_depth_map(
    calib_dir: str | Path | KittiCalibration, velo_path: str | Path, cam: int = 2, vel_depth: bool = True
) -> np.ndarray:
    """Sparse depth of camera ``cam`` from one velodyne scan, (H, W) float32, 0 = no data; monodepth2-compatible.

    H, W from S_rect_02. See :func:`project_velodyne` for the projection (x >= 0, P_rect . R_rect . [R|T],
    round - 1, in bounds) and :func:`depth_map_from_points` for the duplicate rule (nearest kept).

    Args:
        calib_dir: the date folder holding calib_cam_to_cam.txt and calib_velo_to_cam.txt (or its calibration).
        velo_path: the scan, ``velodyne_points/data/%010d.bin``.
        vel_depth: depth = velodyne x (forward distance; the Eigen protocol) instead of the camera z.
    """
    calib = calib_dir if isinstance(calib_dir, KittiCalibration) else load_raw_calibration(calib_dir)
    projected = project_velodyne(calib, load_velodyne_points(velo_path), cam, vel_depth)
    return depth_map_from_points(projected, calib.image_size)
