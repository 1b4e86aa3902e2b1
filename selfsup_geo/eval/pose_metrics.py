"""Visual-odometry metrics on KITTI odometry (sequences 09 and 10): snippet ATE and the devkit's t_err / r_err.

Conventions. PoseNet predicts ``T_t_to_prev`` (maps points of camera t into camera t-1). KITTI's poses/XX.txt line
i is ``T_cam_i_to_world`` (world = camera 0 at frame 0). Hence
    T_t_to_prev       = inv(T_{t-1}_to_world) @ T_t_to_world        (ground-truth relative motion)
    T_t_to_world      = T_{t-1}_to_world @ T_t_to_prev              (chaining predictions, frame 0 = identity)
and a camera's position is the translation column of its T_cam_to_world.

ATE on snippets (Zhou et al., SfMLearner; monodepth2 uses the same function). For every run of ``length`` = 5
consecutive frames i..i+4 (start every frame, full snippets only): chain the four relative poses into the
positions p_0..p_4 of the frames in frame i's coordinates (p_0 = 0), the same for the ground truth g_k, then
    s   = sum_k <g_k, p_k> / sum_k |p_k|^2          (least-squares scale; 1 without scale alignment)
    ATE = sqrt(sum_k |s p_k - g_k|^2) / 5           (the published code divides the root by N, not inside it)
The first positions coincide by construction, so SfMLearner's offset alignment is the identity. Reported: mean
and std over snippets, with the scale fitted (as published, for monocular methods) and without it (stereo
training makes the poses metric, so the unaligned number is the honest one).

KITTI devkit (evaluate_odometry.cpp). Chain the predictions into T_pred_i_to_world. Distances d_i along the GT
trajectory (d_0 = 0, d_i = d_{i-1} + |c_i - c_{i-1}|). For first = 0, 10, 20, ... and each length L in
100, 200, ..., 800 m: last = the first i with d_i > d_first + L (skip if none);
    E = inv(inv(P_first) P_last) @ (inv(G_first) G_last)            (predicted delta^-1 x GT delta)
    t_err = |translation(E)| / L,  r_err = arccos(clip((trace(R_E) - 1) / 2, -1, 1)) / L
averaged over all segments of the sequence; reported as t_err in % and r_err in degrees per 100 m.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

__all__ = ["DEVKIT_LENGTHS", "absolute_from_relative", "check_poses", "compute_ate", "evaluate_pose_sequence",
           "kitti_odometry_errors", "relative_from_absolute", "snippet_ate"]

log = logging.getLogger(__name__)

DEVKIT_LENGTHS = (100, 200, 300, 400, 500, 600, 700, 800)  # m
DEVKIT_STEP = 10  # frames between segment starts


def check_poses(T, name: str = "poses", atol: float = 1e-4) -> np.ndarray:
    """(N, 4, 4) rigid transforms as float64, or a ValueError naming the first bad one and what is wrong.

    Catches transposed matrices (translation in the bottom row), non-rotations and wrong shapes.
    """
    T = np.asarray(T.detach().cpu() if hasattr(T, "detach") else T, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"{name} must be (N, 4, 4) rigid transforms, got shape {T.shape}")
    bottom = np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(1)
    R = T[:, :3, :3]
    ortho = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max((1, 2))
    det = np.linalg.det(R)
    for i in range(len(T)):
        if not np.isfinite(T[i]).all():
            raise ValueError(f"{name}[{i}] has non-finite entries")
        if bottom[i] > atol:
            raise ValueError(f"{name}[{i}] has bottom row {T[i, 3].round(4).tolist()}, expected [0, 0, 0, 1] "
                             "(a transposed matrix? poses are [[R, t], [0, 1]] with t in the last column)")
        if ortho[i] > atol or det[i] < 0:
            raise ValueError(f"{name}[{i}] has a rotation block that is not a rotation (|R R^T - I| = "
                             f"{ortho[i]:.2g}, det = {det[i]:.3f})")
    return T


def relative_from_absolute(T_cam_to_world) -> np.ndarray:
    """(N, 4, 4) T_cam_i_to_world (KITTI poses.txt) -> (N-1, 4, 4) T_t_to_prev for t = 1..N-1."""
    P = check_poses(T_cam_to_world, "T_cam_to_world")
    return np.linalg.inv(P[:-1]) @ P[1:]


def absolute_from_relative(T_t_to_prev) -> np.ndarray:
    """(N-1, 4, 4) T_t_to_prev -> (N, 4, 4) T_cam_t_to_world with frame 0 at the identity."""
    rel = check_poses(T_t_to_prev, "T_t_to_prev")
    out = np.empty((len(rel) + 1, 4, 4))
    out[0] = np.eye(4)
    for t, T in enumerate(rel, start=1):
        out[t] = out[t - 1] @ T
    return out


def compute_ate(gt_xyz: np.ndarray, pred_xyz: np.ndarray, align_scale: bool = True) -> float:
    """SfMLearner's snippet ATE: sqrt(sum_k |s p_k - g_k|^2) / N, first positions aligned, s least squares.

    Args:
        gt_xyz, pred_xyz: (N, 3) positions.
    """
    gt_xyz, pred_xyz = np.asarray(gt_xyz, np.float64), np.asarray(pred_xyz, np.float64)
    pred_xyz = pred_xyz + (gt_xyz[0] - pred_xyz[0])
    denom = np.sum(pred_xyz**2)
    scale = np.sum(gt_xyz * pred_xyz) / denom if align_scale and denom > 0 else 1.0
    return float(np.sqrt(np.sum((scale * pred_xyz - gt_xyz) ** 2)) / len(gt_xyz))


def snippet_ate(gt_rel, pred_rel, length: int = 5, align_scale: bool = True) -> np.ndarray:
    """ATE of every full snippet of ``length`` frames (start every frame). gt_rel, pred_rel: (N-1, 4, 4)
    T_t_to_prev. Returns (N - length + 1,) ATEs (empty when the sequence is shorter than a snippet)."""
    gt_rel, pred_rel = check_poses(gt_rel, "gt T_t_to_prev"), check_poses(pred_rel, "predicted T_t_to_prev")
    if gt_rel.shape != pred_rel.shape:
        raise ValueError(f"got {len(gt_rel)} ground-truth and {len(pred_rel)} predicted relative poses")
    if length < 2:
        raise ValueError(f"snippet length must be at least 2 frames, got {length}")
    out = []
    for i in range(len(gt_rel) - length + 2):
        g = absolute_from_relative(gt_rel[i:i + length - 1])[:, :3, 3]
        p = absolute_from_relative(pred_rel[i:i + length - 1])[:, :3, 3]
        out.append(compute_ate(g, p, align_scale))
    return np.asarray(out)


def _trajectory_distances(P: np.ndarray) -> np.ndarray:
    steps = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def kitti_odometry_errors(gt_cam_to_world, pred_cam_to_world, lengths: Sequence[float] = DEVKIT_LENGTHS,
                          step: int = DEVKIT_STEP) -> dict[str, float]:
    """The devkit's sequence errors: t_err (%), r_err (deg / 100 m), averaged over all segments.

    Args:
        gt_cam_to_world, pred_cam_to_world: (N, 4, 4) T_cam_i_to_world (any common world frame each).

    Returns:
        t_err, r_err, n_segments, length_m (the GT trajectory's length). A sequence shorter than the shortest
        segment has no segment: t_err and r_err are NaN and a warning says why.
    """
    G = check_poses(gt_cam_to_world, "gt T_cam_to_world")
    P = check_poses(pred_cam_to_world, "predicted T_cam_to_world")
    if G.shape != P.shape:
        raise ValueError(f"got {len(G)} ground-truth and {len(P)} predicted poses")
    dist = _trajectory_distances(G)
    t_errs, r_errs = [], []
    for first in range(0, len(G), step):
        for L in lengths:
            last = int(np.searchsorted(dist, dist[first] + L, side="right"))  # first i with d_i > d_first + L
            if last >= len(G):
                continue
            gt_delta = np.linalg.inv(G[first]) @ G[last]
            pred_delta = np.linalg.inv(P[first]) @ P[last]
            E = np.linalg.inv(pred_delta) @ gt_delta
            cos = np.clip((np.trace(E[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
            t_errs.append(np.linalg.norm(E[:3, 3]) / L)
            r_errs.append(math.acos(cos) / L)
    length = float(dist[-1])
    if not t_errs:
        log.warning("KITTI odometry errors: the trajectory is %.1f m long, shorter than the shortest segment "
                    "(%g m); t_err and r_err are NaN", length, min(lengths))
        return {"t_err": float("nan"), "r_err": float("nan"), "n_segments": 0, "length_m": length}
    return {"t_err": 100.0 * float(np.mean(t_errs)), "r_err": 100.0 * math.degrees(float(np.mean(r_errs))),
            "n_segments": len(t_errs), "length_m": length}


def evaluate_pose_sequence(gt_cam_to_world, pred_t_to_prev, snippet_length: int = 5) -> dict[str, float]:
    """All pose metrics of one sequence.

    Args:
        gt_cam_to_world: (N, 4, 4) KITTI poses (T_cam_i_to_world).
        pred_t_to_prev: (N-1, 4, 4) PoseNet's T_t_to_prev for t = 1..N-1.

    Returns:
        ate_mean, ate_std (scale aligned), ate_metric_mean, ate_metric_std (no scale alignment), n_snippets,
        t_err (%), r_err (deg/100 m), n_segments, length_m, n_frames.
    """
    G = check_poses(gt_cam_to_world, "gt T_cam_to_world")
    pred_rel = check_poses(pred_t_to_prev, "predicted T_t_to_prev")
    if len(pred_rel) != len(G) - 1:
        raise ValueError(f"{len(G)} ground-truth poses need {len(G) - 1} relative predictions, got {len(pred_rel)}")
    gt_rel = relative_from_absolute(G)
    aligned = snippet_ate(gt_rel, pred_rel, snippet_length, align_scale=True)
    metric = snippet_ate(gt_rel, pred_rel, snippet_length, align_scale=False)
    out = {
        "ate_mean": float(aligned.mean()) if aligned.size else float("nan"),
        "ate_std": float(aligned.std()) if aligned.size else float("nan"),
        "ate_metric_mean": float(metric.mean()) if metric.size else float("nan"),
        "ate_metric_std": float(metric.std()) if metric.size else float("nan"),
        "n_snippets": int(aligned.size),
    }
    # The devkit's deltas inv(P_first) P_last ignore where the predicted trajectory starts, so frame 0 = identity.
    out.update(kitti_odometry_errors(G, absolute_from_relative(pred_rel)))
    out["n_frames"] = len(G)
    return out
