"""L_DN's plane alternatives and the region oracle of the bounds: exact planes, which hypothesis wins,
and where NormalNet gets a gradient."""

import pytest
import torch
from _analytic import plane_sequence

from selfsup_geo.geometry import INV_DEPTH_EPS
from selfsup_geo.losses import DepthNormalConsistency, DepthNormalRegionOracle, DepthNormalWithTrueNormals
from selfsup_geo.losses.depth_normal import plane_prediction_errors
from selfsup_geo.losses.functional import depth_normal_consistency, inverse_depth_smoothness

FRONTO = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64)


def _inputs(tilt=35.0):
    torch.manual_seed(0)  # the tests' perturbations
    s = plane_sequence(32, 96, tilt=tilt)
    return s["inv_depth"], s["normals"], s["K"], s["image"]


def _fronto_normals(like):
    return FRONTO.view(1, 3, 1, 1).expand_as(like).clone()


def _fronto_wins(inv, normals, K):
    plane = plane_prediction_errors(inv, normals, K)
    fronto = plane_prediction_errors(inv, FRONTO.view(1, 3, 1, 1), K)
    return fronto[0] < plane[0], fronto[1] < plane[1]


def test_alternative_keeps_an_exact_tilted_plane_at_zero_and_the_paper_where_the_normals_are_right():
    inv, n, K, image = _inputs()
    term = DepthNormalConsistency(plane_alternatives=["fronto_parallel"])
    assert term(inv_depth=inv, normals=n, K=K, image=image).loss.abs() < 1e-12
    # Off the plane by a little, N's plane still predicts the neighbours better than the fronto-parallel one:
    # the term is the paper's.
    bumpy = inv * (1 + 1e-3 * torch.rand_like(inv))
    got = term(inv_depth=bumpy, normals=n, K=K, image=image).loss
    assert torch.allclose(got, depth_normal_consistency(bumpy, n, K, image))


def test_alternative_frees_a_fronto_parallel_depth_from_wrong_normals():
    inv, n, K, image = _inputs(tilt=35.0)
    flat = torch.full_like(inv, 1.0 / 6.0 - INV_DEPTH_EPS)  # a fronto-parallel plane at 6 m
    paper = depth_normal_consistency(flat, n, K, image)  # the tilted normals do not fit it
    assert paper > 1e-3
    term = DepthNormalConsistency(plane_alternatives=["fronto_parallel"])
    assert term(inv_depth=flat, normals=n, K=K, image=image).loss.abs() < 1e-12
    right, below = _fronto_wins(flat, n, K)
    assert right.all() and below.all()


def test_alternative_with_fronto_parallel_normals_is_the_baseline_smoothness():
    inv, n, K, image = _inputs()
    bumpy = inv * (1 + 0.05 * torch.rand_like(inv))
    front = _fronto_normals(n)
    got = DepthNormalConsistency(plane_alternatives=["fronto_parallel"])(inv_depth=bumpy, normals=front, K=K,
                                                                     image=image).loss
    assert torch.allclose(got, inverse_depth_smoothness(bumpy, image))


def test_alternative_sends_no_gradient_into_the_normals_where_the_fronto_parallel_plane_wins():
    inv, n, K, image = _inputs()
    mixed = inv.clone()
    mixed[..., :, :48] = 1.0 / 6.0 - INV_DEPTH_EPS  # left half fronto-parallel, right half the tilted plane
    normals = n.clone().requires_grad_(True)
    DepthNormalConsistency(plane_alternatives=["fronto_parallel"])(inv_depth=mixed, normals=normals, K=K,
                                                              image=image).loss.backward()
    right, below = _fronto_wins(mixed, n, K)
    assert right[..., :, :40].all() and not right[..., :, 50:].any() and below[..., :, :40].all()
    assert normals.grad[..., 2:30, 2:40].abs().max() == 0  # inside the fronto-parallel half


def test_the_ground_alternative_frees_a_road_from_wrong_normals():
    from _analytic import kitti_like_K

    K = kitti_like_K(32, 96)
    rays_y = (torch.arange(32, dtype=torch.float64) - K[0, 1, 2]) / K[0, 1, 1]  # K^-1 (u, v, 1): y of the ray
    below_horizon = rays_y > 0.05
    depth = torch.where(below_horizon, 1.65 / rays_y.clamp(min=0.05), torch.full_like(rays_y, 30.0))  # road 1.65 m down
    inv = (1.0 / depth - INV_DEPTH_EPS).view(1, 1, 32, 1).expand(1, 1, 32, 96).contiguous()
    tilted = torch.nn.functional.normalize(torch.tensor([0.3, -0.8, -0.5], dtype=torch.float64), dim=0)
    wrong = tilted.view(1, 3, 1, 1).expand(1, 3, 32, 96).clone()
    image = torch.rand(1, 3, 32, 96, dtype=torch.float64)
    rows = slice(20, 31)  # well below the horizon (a road's pixels and their lower neighbours)
    paper = DepthNormalConsistency()(inv_depth=inv, normals=wrong, K=K, image=image).map[..., rows, :-1]
    ground = DepthNormalConsistency(plane_alternatives=["ground"])(inv_depth=inv, normals=wrong, K=K,
                                                                   image=image).map[..., rows, :-1]
    assert paper.min() > 1e-3 and ground.abs().max() < 1e-12


def test_plane_alternatives_reject_unknown_names():
    with pytest.raises(ValueError, match="plane_alternatives must be distinct names"):
        DepthNormalConsistency(plane_alternatives=["ceiling"])


@pytest.mark.parametrize("region", ["fronto", "tilted"])
def test_region_oracle_replaces_the_normals_only_in_its_region(region):
    inv, n, K, image = _inputs(tilt=35.0)
    truth = n.clone()
    truth[..., :, :48] = FRONTO.view(1, 3, 1, 1)  # left half fronto-parallel, right half tilted by 35 degrees
    wrong = torch.nn.functional.normalize(truth + torch.tensor([0.6, -0.3, 0.0], dtype=torch.float64).view(1, 3, 1, 1),
                                          dim=1).requires_grad_(True)
    bumpy = inv * (1 + 0.05 * torch.rand_like(inv))
    term = DepthNormalRegionOracle(region=region)
    got = term(inv_depth=bumpy, normals=wrong, normals_gt=truth, K=K, image=image).loss
    expected_normals = wrong.detach().clone()
    cols = slice(0, 48) if region == "fronto" else slice(48, 96)
    expected_normals[..., :, cols] = truth[..., :, cols]
    assert torch.allclose(got, depth_normal_consistency(bumpy, expected_normals, K, image))
    got.backward()
    assert wrong.grad[..., :, cols].abs().max() == 0 and wrong.grad.abs().max() > 0


def test_region_oracle_with_true_normals_is_the_true_normals_bound():
    inv, n, K, image = _inputs()
    bumpy = inv * (1 + 0.05 * torch.rand_like(inv))
    oracle = DepthNormalRegionOracle(region="fronto")(inv_depth=bumpy, normals=n, normals_gt=n, K=K, image=image)
    bound = DepthNormalWithTrueNormals()(inv_depth=bumpy, normals_gt=n, K=K, image=image)
    assert torch.allclose(oracle.loss, bound.loss)


def test_region_oracle_rejects_an_unknown_region():
    with pytest.raises(ValueError, match="region must be one of"):
        DepthNormalRegionOracle(region="sky")
