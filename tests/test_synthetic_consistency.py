"""Physical consistency of the synthetic ground truth, checked with the project's own geometry.

Warping the source view into the target with ground-truth depth and pose must reproduce the target wherever the
target point is visible in the source; normals computed from the depth must match the ground-truth normals on
planes; the previous frame's ground truth must be the current one moved by the pose.
"""

import numpy as np
import pytest
import torch

from selfsup_geo.data import SyntheticStreetDataset
from selfsup_geo.geometry import inverse_warp, normals_from_depth, project_to_source, rotate_normals, sample

INDICES = (0, 1)


@pytest.fixture(scope="module")
def dataset():
    return SyntheticStreetDataset("train", 4, 128, 416, seed=0, sensor_effects=False)


@pytest.fixture(scope="module")
def samples(dataset):
    return {i: dataset[i] for i in INDICES}


def _batch(x: torch.Tensor) -> torch.Tensor:
    return x[None]


def visible_in_source(depth, depth_src, T, K):
    """Target pixels whose point is what the source camera sees where it lands (not occluded, not near an edge).

    The source inverse depth, bilinearly sampled at the landing point (exact inside a plane, where inverse depth is
    affine in the pixel coordinates), must match the point's own inverse depth within 1%; landing next to sky is
    rejected.
    """
    pixels, points_src, valid = project_to_source(depth, T, K)
    inv_src = torch.where(depth_src > 0, 1.0 / depth_src.clamp(min=1e-6), torch.zeros_like(depth_src))
    inv_at = sample(inv_src, pixels)
    sky_at = sample((depth_src == 0).float(), pixels)
    return valid & (depth > 0) & (sky_at == 0) & ((inv_at * points_src[:, 2:3] - 1).abs() < 0.01)


def _check_warp(target, src, depth, depth_src, T, K):
    warped, valid = inverse_warp(_batch(src), _batch(depth), _batch(T), _batch(K))
    keep = visible_in_source(_batch(depth), _batch(depth_src), _batch(T), _batch(K)) & valid
    kept = keep.float().sum() / (depth > 0).float().sum()
    assert kept > 0.6, f"only {kept:.2f} of the valid pixels kept: the test would be vacuous"
    err = (warped - _batch(target)).abs().mean(1, keepdim=True)[keep]
    assert err.mean() < 0.01, f"mean abs error {err.mean():.4f} on {keep.sum()} pixels"
    return err.mean()


@pytest.mark.parametrize("index", INDICES)
def test_stereo_warp_reproduces_left(dataset, samples, index):
    s = samples[index]
    world = dataset.world(index)
    right_pose = s["T_stereo"].double().numpy() @ world.camera_pose(dataset.frames(index)[0])
    depth_right = torch.from_numpy(world.render(right_pose, dataset.K, 128, 416).depth)[None]
    _check_warp(s["image"], s["image_stereo"], s["depth_gt"], depth_right, s["T_stereo"], s["K"])


@pytest.mark.parametrize("index", INDICES)
def test_temporal_warp_reproduces_current(samples, index):
    s = samples[index]
    _check_warp(s["image"], s["image_prev"], s["depth_gt"], s["depth_gt_prev"], s["pose_gt"], s["K"])


def test_augmentation_keeps_views_consistent(dataset):
    """The colour jitter is one pointwise map for all images of a sample, so warps stay exact."""
    aug = SyntheticStreetDataset("train", 4, 128, 416, seed=0, sensor_effects=False, augment=True)[0]
    assert not torch.equal(aug["image"], dataset[0]["image"])
    _check_warp(
        aug["image"], aug["image_prev"], aug["depth_gt"], aug["depth_gt_prev"], aug["pose_gt"], aug["K"]
    )


def _planar_interior(world, surface: np.ndarray) -> torch.Tensor:
    """Pixels whose 3x3 neighbourhood lies on one plane (a single box face or the road)."""
    s = np.pad(surface, 1, constant_values=-1)
    same = np.ones(surface.shape, bool)
    H, W = surface.shape
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            same &= s[dy : dy + H, dx : dx + W] == surface
    return torch.from_numpy(same & world.is_planar(surface))


@pytest.mark.parametrize("index", INDICES)
def test_normals_from_depth_match_normals_gt(dataset, samples, index):
    s = samples[index]
    world = dataset.world(index)
    surface = world.render(world.camera_pose(dataset.frames(index)[0]), dataset.K, 128, 416).surface
    planar = _planar_interior(world, surface)
    assert planar.float().mean() > 0.5
    computed = normals_from_depth(_batch(s["depth_gt"]), _batch(s["K"]))[0]
    cos = (computed * s["normals_gt"]).sum(0).clamp(-1, 1)
    angle = torch.rad2deg(torch.acos(cos))[planar]
    assert angle.median() < 1.0, f"median angular error {angle.median():.3f} deg"


@pytest.mark.parametrize("index", INDICES)
def test_previous_ground_truth_is_current_moved_by_pose(samples, index):
    """depth_gt_prev / normals_gt_prev equal depth_gt / normals_gt moved into camera t-1 by pose_gt."""
    s = samples[index]
    depth, T, K = _batch(s["depth_gt"]), _batch(s["pose_gt"]), _batch(s["K"])
    keep = visible_in_source(depth, _batch(s["depth_gt_prev"]), T, K)  # z in t-1 matches depth_gt_prev there
    assert keep.float().mean() > 0.6
    pixels, _, _ = project_to_source(depth, T, K)
    normals_prev = sample(_batch(s["normals_gt_prev"]), pixels, mode="nearest")
    moved = rotate_normals(_batch(s["normals_gt"]), T)
    angle = torch.rad2deg(torch.acos((moved * normals_prev).sum(1, keepdim=True).clamp(-1, 1)))[keep]
    assert angle.median() < 0.5
