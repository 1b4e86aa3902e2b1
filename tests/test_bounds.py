"""The benchmark's bounds: supervised depth and normals, and L_DN fed the ground-truth normals."""

import pytest
import torch
from _analytic import plane_sequence

from selfsup_geo.geometry import inv_depth_to_depth
from selfsup_geo.losses import DepthNormalWithTrueNormals, SupervisedDepth, SupervisedNormals
from selfsup_geo.losses.bounds import depth_at, normals_at
from selfsup_geo.losses.functional import depth_normal_consistency


def _plane():
    s = plane_sequence(32, 96)
    s["depth_gt"] = inv_depth_to_depth(s["inv_depth"])
    s["normals_gt"] = s["normals"].clone()
    return s


def test_supervised_depth_is_zero_at_the_truth_and_the_log_error_elsewhere():
    s = _plane()
    term = SupervisedDepth()
    assert term(inv_depth=s["inv_depth"], depth_gt=s["depth_gt"]).loss.abs() < 1e-12
    far = 1.0 / (1.1 * s["depth_gt"]) - 1e-4  # 10% too far everywhere
    assert term(inv_depth=far, depth_gt=s["depth_gt"]).loss == pytest.approx(torch.log(torch.tensor(1.1)).item())


def test_supervised_depth_ignores_unknown_and_far_ground_truth():
    s = _plane()
    gt = s["depth_gt"].clone()
    gt[..., :10] = 0.0  # unknown (sky)
    gt[..., 10:20] = 500.0  # beyond max_depth
    wrong = s["inv_depth"].clone()
    wrong[..., :20] = 5.0  # wildly wrong exactly where nothing counts
    assert SupervisedDepth()(inv_depth=wrong, depth_gt=gt).loss.abs() < 1e-12


def test_supervised_depth_gradient_points_to_the_truth():
    s = _plane()
    inv = (s["inv_depth"] * 1.2).requires_grad_(True)  # too near
    SupervisedDepth()(inv_depth=inv, depth_gt=s["depth_gt"]).loss.backward()
    assert (inv.grad[inv.grad != 0] > 0).all()  # descending lowers the inverse depth


def test_supervised_normals_cosine_distance():
    s = _plane()
    n = s["normals_gt"]
    assert SupervisedNormals()(normals=n, normals_gt=n).loss.abs() < 1e-12
    assert SupervisedNormals()(normals=-n, normals_gt=n).loss == pytest.approx(2.0)


def test_ground_truth_on_coarser_levels():
    s = _plane()
    gt = s["depth_gt"].clone()
    gt[..., :4, :] = 0
    coarse = depth_at(gt, (16, 48))
    assert coarse.shape == (1, 1, 16, 48) and (coarse[..., :2, :] == 0).all() and (coarse[..., 2:, :] > 0).all()
    normals = s["normals_gt"].clone()
    normals[..., :, :3] = 0  # no ground truth in the first three columns
    n, valid = normals_at(normals, (16, 48))
    assert not valid[..., :2].any() and valid[..., 2:].all()  # a 2x2 cell half without ground truth is dropped
    assert torch.allclose(n[:, :, :, 2:].norm(dim=1), torch.ones(1, 16, 46, dtype=n.dtype))


def test_depth_normal_with_true_normals_is_l_dn_with_those_normals_and_zero_on_a_plane():
    s = _plane()
    term = DepthNormalWithTrueNormals()
    exact = term(inv_depth=s["inv_depth"], normals_gt=s["normals_gt"], K=s["K"], image=s["image"]).loss
    assert exact.abs() < 1e-12  # the plane's inverse depth is exactly consistent with its normal
    bumpy = s["inv_depth"] * (1 + 0.05 * torch.rand_like(s["inv_depth"]))
    got = term(inv_depth=bumpy, normals_gt=s["normals_gt"], K=s["K"], image=s["image"]).loss
    want = depth_normal_consistency(bumpy, s["normals_gt"], s["K"], s["image"])
    assert got > 0 and torch.allclose(got, want)


def test_bound_configs_need_ground_truth_and_no_pose_for_supervision():
    from hydra.utils import instantiate

    from selfsup_geo.config import compose

    needs = {name: instantiate(compose([f"loss={name}", "paths.output_dir=/tmp/b"]).loss).required_inputs
             for name in ("supervised", "true_normals", "photometric_only")}
    assert needs["supervised"] == {"inv_depth", "depth_gt", "normals", "normals_gt"}
    assert "normals_gt" in needs["true_normals"] and "normals" not in needs["true_normals"]
    assert not needs["photometric_only"] & {"normals", "normals_gt", "depth_gt"}
