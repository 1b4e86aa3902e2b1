"""benchmarks/normal_teachers.py's plane fits on analytic planes: exact normals where the answer is exact."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import torch
from _analytic import kitti_like_K, plane_normal, render_plane

from selfsup_geo.eval.metrics import angular_error_deg
from selfsup_geo.geometry import backproject

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))  # the script's own imports
_spec = importlib.util.spec_from_file_location(
    "normal_teachers", Path(__file__).resolve().parents[1] / "benchmarks" / "normal_teachers.py")
teachers = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(teachers)

H, W = 24, 64


def _two_planes():
    """Left half a plane tilted 40 deg, right half one yawed 35 deg (both in front of the camera everywhere): points (1, 3, H, W) and true normals."""
    K = kitti_like_K(H, W)
    normals, depths = [plane_normal(40.0, 0.0), plane_normal(0.0, 35.0)], []
    for n in normals:
        depths.append(render_plane(n, 5.0, K, H, W)[1])
    assert all((d > 0).all() for d in depths)
    left = torch.arange(W) < W // 2
    depth = torch.where(left, depths[0], depths[1])
    normals_gt = torch.where(left, normals[0].view(3, 1, 1), normals[1].view(3, 1, 1)).expand(3, H, W)[None]
    return backproject(depth, K), normals_gt.contiguous(), K


def test_window_fit_is_exact_inside_each_plane_and_wrong_across_the_edge():
    points, normals_gt, _ = _two_planes()
    fitted = teachers.window_plane_normals(points, radius=2)
    error = angular_error_deg(normals_gt, fitted, dim=1)[0]
    inside = torch.zeros(H, W, dtype=torch.bool)
    inside[:, 2:W // 2 - 2] = inside[:, W // 2 + 2:-2] = True
    assert error[inside].max() < 1e-4  # degrees; E[xx] - E[x]E[x] cancels in float64
    assert error[:, W // 2 - 1].min() > 1.0  # the window straddles both planes there


def test_surface_plane_fit_is_exact_and_faces_the_camera():
    points, normals_gt, _ = _two_planes()
    valid = torch.ones(H, W, dtype=torch.bool)
    assert len(teachers.true_surfaces(normals_gt[0].numpy(), valid.numpy())) == 2
    fitted = teachers.plane_fit_normals(points[0], normals_gt[0], valid)
    assert angular_error_deg(normals_gt[0], fitted, dim=0).max() < 1e-6
    assert ((fitted * points[0]).sum(0) < 0).all()


def test_a_ramp_in_depth_across_a_fronto_parallel_surface_tilts_the_fit_by_atan_e_over_theta():
    """The reading of docs/benchmarks.md: a relative depth error e across a surface of angular size theta."""
    K = kitti_like_K(H, W)
    depth = torch.full((1, 1, H, W), 20.0, dtype=torch.float64)
    e = 0.2  # the depth grows by 20% from the left edge to the right one
    depth = depth * (1 + e * torch.linspace(-0.5, 0.5, W, dtype=torch.float64))
    points = backproject(depth, K)
    fronto = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64).view(3, 1, 1).expand(3, H, W).contiguous()
    fitted = teachers.plane_fit_normals(points[0], fronto, torch.ones(H, W, dtype=torch.bool))
    theta = W / K[0, 0, 0].item()  # angular width of the surface, radians (small angles)
    error = angular_error_deg(fronto, fitted, dim=0).mean().item()
    assert abs(error - math.degrees(math.atan(e / theta))) < 3.0, error
