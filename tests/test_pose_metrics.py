"""Pose conventions and the odometry metrics (snippet ATE, KITTI devkit t_err / r_err) on analytic trajectories."""

import logging
import math

import numpy as np
import pytest

from selfsup_geo.data import SyntheticStreetDataset
from selfsup_geo.eval.pose_metrics import (
    DEVKIT_LENGTHS,
    absolute_from_relative,
    compute_ate,
    evaluate_pose_sequence,
    kitti_odometry_errors,
    relative_from_absolute,
    snippet_ate,
)


def _rigid(R=None, t=(0.0, 0.0, 0.0)):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.eye(3) if R is None else R, t
    return T


def _yaw(a):
    """Rotation about the camera's y axis (down): positive turns +z towards +x (to the right)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _drive(n, step=1.0, yaw_per_frame=0.0):
    """KITTI-style poses T_cam_i_to_world of a camera moving `step` m forward and turning each frame."""
    motion = _rigid(_yaw(yaw_per_frame), (0.0, 0.0, step))  # T_t_to_prev: camera t sits `step` ahead of t-1
    poses = [np.eye(4)]
    for _ in range(n - 1):
        poses.append(poses[-1] @ motion)
    return np.stack(poses), motion


def test_relative_motion_of_a_straight_drive_puts_the_new_camera_ahead():
    poses = np.stack([_rigid(t=(0.0, 0.0, float(t))) for t in range(4)])  # driving along +z, 1 m per frame
    rel = relative_from_absolute(poses)
    assert rel.shape == (3, 4, 4)
    # Camera t's centre, in camera t-1's coordinates, is 1 m ahead.
    np.testing.assert_allclose(rel[:, :, :] @ [0, 0, 0, 1], [[0, 0, 1, 1]] * 3, atol=1e-12)


def test_relative_motion_of_a_turn_maps_points_from_camera_t_into_camera_t_minus_1():
    poses, motion = _drive(6, step=0.8, yaw_per_frame=0.1)
    rel = relative_from_absolute(poses)
    np.testing.assert_allclose(rel, np.broadcast_to(motion, rel.shape), atol=1e-12)
    X_world = np.array([3.0, -1.0, 12.0, 1.0])
    for t in range(1, 6):
        X_t = np.linalg.inv(poses[t]) @ X_world
        X_prev = np.linalg.inv(poses[t - 1]) @ X_world
        np.testing.assert_allclose(rel[t - 1] @ X_t, X_prev, atol=1e-12)
    np.testing.assert_allclose(absolute_from_relative(rel), poses, atol=1e-12)


def test_the_convention_matches_the_synthetic_datasets_pose_gt():
    ds = SyntheticStreetDataset("val", 3, 32, 96, frames_per_scene=3)
    world = ds.world(2)
    t, prev = ds.frames(2)[:2]
    cam_to_world = np.stack([np.linalg.inv(world.camera_pose(f)) for f in (prev, t)])  # T_world_to_cam inverted
    np.testing.assert_allclose(relative_from_absolute(cam_to_world)[0], ds[2]["pose_gt"].double().numpy(),
                               atol=1e-5)


def test_perfect_predictions_score_zero():
    poses, _ = _drive(160, step=1.0, yaw_per_frame=0.01)  # 159 m, a gentle curve
    out = evaluate_pose_sequence(poses, relative_from_absolute(poses))
    for key in ("ate_mean", "ate_metric_mean", "t_err"):
        assert out[key] == pytest.approx(0.0, abs=1e-9), key
    assert out["r_err"] == pytest.approx(0.0, abs=1e-5)  # arccos(1 - 1e-16) is already 1.5e-8 rad
    assert out["n_snippets"] == 160 - 4 and out["n_segments"] > 0 and out["length_m"] == pytest.approx(159.0)


def test_half_scale_predictions_are_perfect_after_scale_alignment_only():
    poses, _ = _drive(20, step=1.0)
    rel = relative_from_absolute(poses)
    half = rel.copy()
    half[:, :3, 3] *= 0.5
    assert snippet_ate(rel, half, align_scale=True) == pytest.approx(np.zeros(16), abs=1e-12)
    # Straight line: p_k = 0.5 g_k with |g_k| = k, so ATE = sqrt(sum_k (0.5 k)^2) / 5 for k = 0..4.
    expected = math.sqrt(sum((0.5 * k) ** 2 for k in range(5))) / 5
    assert snippet_ate(rel, half, align_scale=False) == pytest.approx(np.full(16, expected))
    out = evaluate_pose_sequence(poses, half)
    assert out["ate_mean"] == pytest.approx(0.0, abs=1e-12) and out["ate_metric_mean"] == pytest.approx(expected)


def test_ate_formula_divides_the_root_by_the_snippet_length():
    g = np.array([[0, 0, 0], [0, 0, 1], [0, 0, 2.0]])
    p = g + [[0, 0, 0], [1, 0, 0], [0, 1, 0]]  # 1 m off at two frames
    assert compute_ate(g, p, align_scale=False) == pytest.approx(math.sqrt(2) / 3)


def _segments(n_frames, step_frames=10):
    """(first, L, last) of the devkit on a straight 1 m/frame drive: last = first + L + 1 (d_last > d_first + L)."""
    return [(f, L, f + L + 1) for f in range(0, n_frames, step_frames) for L in DEVKIT_LENGTHS
            if f + L + 1 < n_frames]


def test_constant_scale_drift_gives_the_hand_computed_translation_error():
    n = 1001  # 1000 m
    poses, _ = _drive(n)
    rel = relative_from_absolute(poses)
    drift = rel.copy()
    drift[:, :3, 3] *= 1.01  # 1% too long each step
    out = kitti_odometry_errors(poses, absolute_from_relative(drift))
    segments = _segments(n)
    # Segment first -> last covers L + 1 m; the prediction is 1% longer, so |t_E| = 0.01 (L + 1).
    expected = 100 * np.mean([0.01 * (L + 1) / L for _, L, _ in segments])
    assert out["n_segments"] == len(segments)
    assert out["t_err"] == pytest.approx(expected, rel=1e-9)
    assert out["r_err"] == pytest.approx(0.0, abs=1e-9)


def test_constant_yaw_drift_gives_the_hand_computed_rotation_error():
    n, delta = 901, 1e-4  # rad of extra yaw per frame
    poses, _ = _drive(n)
    pred = relative_from_absolute(poses) @ _rigid(_yaw(delta))
    out = kitti_odometry_errors(poses, absolute_from_relative(pred))
    segments = _segments(n)
    # The error rotation over a segment is (last - first) * delta about y.
    expected = 100 * math.degrees(np.mean([(last - first) * delta / L for first, L, last in segments]))
    assert out["r_err"] == pytest.approx(expected, rel=1e-6)


def test_inverted_relative_poses_are_scored_badly():
    poses, _ = _drive(200, step=1.0, yaw_per_frame=0.02)
    rel = relative_from_absolute(poses)
    out = evaluate_pose_sequence(poses, np.linalg.inv(rel))  # T_prev_to_t given for T_t_to_prev
    # A usable VO has t_err of a few %; the inverted convention drives backwards and turns the other way.
    assert out["t_err"] > 50 and out["ate_metric_mean"] > 0.5 and out["r_err"] > 100, out


def test_transposed_or_non_rigid_poses_are_refused():
    poses, _ = _drive(10, step=1.0, yaw_per_frame=0.05)
    rel = relative_from_absolute(poses)
    with pytest.raises(ValueError, match=r"predicted T_t_to_prev\[0\] has bottom row .*transposed"):
        evaluate_pose_sequence(poses, rel.transpose(0, 2, 1))
    scaled = rel.copy()
    scaled[3, :3, :3] *= 1.1
    with pytest.raises(ValueError, match=r"predicted T_t_to_prev\[3\] has a rotation block that is not a rotation"):
        evaluate_pose_sequence(poses, scaled)
    with pytest.raises(ValueError, match="10 ground-truth poses need 9 relative predictions, got 8"):
        evaluate_pose_sequence(poses, rel[:8])
    with pytest.raises(ValueError, match=r"must be \(N, 4, 4\)"):
        relative_from_absolute(poses[:, :3])


def test_a_sequence_shorter_than_100_m_warns_and_gives_nan(caplog):
    poses, _ = _drive(50, step=1.0)
    with caplog.at_level(logging.WARNING):
        out = evaluate_pose_sequence(poses, relative_from_absolute(poses))
    assert math.isnan(out["t_err"]) and math.isnan(out["r_err"]) and out["n_segments"] == 0
    assert "49.0 m long, shorter than the shortest segment" in caplog.text
    assert out["ate_mean"] == pytest.approx(0.0, abs=1e-12)
