"""Metrics by region: low-texture vs textured, tilted vs fronto-parallel surfaces."""

import pytest
import torch
from _analytic import plane_normal

from selfsup_geo.eval.regions import REGIONS, region_masks, tilt_from_fronto_parallel_deg


def _normal_map(n, H=24, W=40):
    return n.float().view(1, 3, 1, 1).expand(1, 3, H, W).clone()


@pytest.mark.parametrize(("tilt", "want"), [(0.0, 0.0), (29.0, 29.0), (31.0, 31.0), (90.0, 90.0)])
def test_tilt_is_the_angle_to_the_fronto_parallel_normal(tilt, want):
    assert tilt_from_fronto_parallel_deg(_normal_map(plane_normal(tilt))).mean().item() == pytest.approx(want, abs=1e-3)


def test_a_flat_image_is_low_texture_and_stripes_are_textured():
    H, W = 24, 40
    valid = torch.ones(1, 1, H, W, dtype=torch.bool)
    flat = torch.full((1, 3, H, W), 0.4) + 0.01 * torch.randn(1, 3, H, W)  # sensor noise is not texture
    stripes = (torch.arange(W) // 2 % 2).float().view(1, 1, 1, W).expand(1, 3, H, W) * 0.5
    n = _normal_map(plane_normal(0.0))
    assert region_masks(flat, n, valid)["low_texture"].all()
    assert region_masks(stripes, n, valid)["textured"].all()


def test_masks_partition_the_valid_pixels():
    H, W = 24, 40
    image = torch.zeros(1, 3, H, W)
    image[..., W // 2:] = (torch.arange(W // 2) % 2).float() * 0.6  # right half textured
    normals = _normal_map(plane_normal(0.0))
    normals[..., :H // 2, :] = _normal_map(plane_normal(60.0))[..., :H // 2, :]  # top half tilted by 60 degrees
    valid = torch.ones(1, 1, H, W, dtype=torch.bool)
    valid[..., -2:, :] = False
    m = region_masks(image, normals, valid)
    assert set(m) == set(REGIONS)
    for a, b in (("low_texture", "textured"), ("tilted", "fronto")):
        assert not (m[a] & m[b]).any() and ((m[a] | m[b]) == valid).all()
    quarters = sum(m[k].sum() for k in REGIONS[4:])
    assert quarters == valid.sum()
    assert m["tilted"][..., :H // 2, :].all() and not m["tilted"][..., H // 2:, :].any()
    assert m["low_texture_tilted"][..., 2:H // 2 - 2, 2:W // 2 - 3].all()


def test_geometry_metrics_by_region_on_the_synthetic_world():
    from selfsup_geo.data import SyntheticStreetDataset
    from selfsup_geo.lightning import SelfSupGeoModule
    from selfsup_geo.losses import CompositeLoss
    from selfsup_geo.models import DepthNet, NormalNet, PoseNet

    sample = SyntheticStreetDataset("val", num_samples=1, height=64, width=208)[0]
    batch = {k: v[None] for k, v in sample.items() if torch.is_tensor(v)}
    loss = CompositeLoss({"photometric": {"weight": 1.0}, "normal_smoothness": {"weight": 1.0}})
    model = SelfSupGeoModule(DepthNet("resnet18_small", scales=[0]), PoseNet(), loss,
                             normal_net=NormalNet("resnet18_small", scales=[0])).eval()
    with torch.no_grad():
        m = model.geometry_metrics(batch, by_region=True)
    assert sum(m[f"{r}_fraction"] for r in REGIONS[4:]) == pytest.approx(1.0)
    for r in ("low_texture", "textured", "tilted", "fronto"):
        if m[f"{r}_fraction"] > 0:
            assert {f"{r}_abs_rel", f"{r}_normals_net_mean", f"{r}_normals_from_depth_mean"} <= set(m)
    assert "abs_rel" in m and "low_texture_abs_rel" not in model.geometry_metrics(batch)


def test_motion_regions_split_the_valid_pixels_by_the_moving_mask():
    from selfsup_geo.eval.regions import MOTION_REGIONS, region_masks

    image = torch.rand(1, 3, 8, 10)
    normals = torch.zeros(1, 3, 8, 10)
    normals[:, 2] = -1
    valid = torch.ones(1, 1, 8, 10, dtype=torch.bool)
    valid[..., 0, :] = False
    moving = torch.zeros(1, 1, 8, 10, dtype=torch.bool)
    moving[..., 2:5, 3:7] = True
    masks = region_masks(image, normals, valid, moving=moving)
    assert set(MOTION_REGIONS) <= set(masks)
    assert torch.equal(masks["moving"], moving & valid) and torch.equal(masks["static"], ~moving & valid)
    assert "moving" not in region_masks(image, normals, valid)


def test_distance_regions_split_the_valid_pixels_at_20_m():
    from selfsup_geo.eval.regions import DISTANCE_REGIONS, region_masks, region_metrics

    image = torch.rand(1, 3, 6, 8)
    normals = torch.zeros(1, 3, 6, 8)
    normals[:, 2] = -1
    depth = torch.full((1, 1, 6, 8), 5.0)
    depth[..., 4:, :] = 20.0  # exactly 20 m is far
    depth[..., 5, :] = 60.0
    valid = torch.ones(1, 1, 6, 8, dtype=torch.bool)
    valid[..., 0, 0] = False
    masks = region_masks(image, normals, valid, depth_gt=depth)
    assert set(DISTANCE_REGIONS) <= set(masks)
    assert masks["near"].sum() == 4 * 8 - 1 and masks["far"].sum() == 2 * 8
    assert "near" not in region_masks(image, normals, valid)
    tilted = torch.nn.functional.normalize(normals + torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1), dim=1)
    m = region_metrics(image, normals, depth, depth, valid, {"normals_from_depth": torch.where(depth < 20, normals,
                                                                                               tilted)})
    assert m["near_fraction"] == pytest.approx(31 / 47) and m["near_abs_rel"] == 0
    assert m["near_normals_from_depth_mean"] == pytest.approx(0.0, abs=1e-3)
    assert m["far_normals_from_depth_mean"] == pytest.approx(45.0, abs=1e-3)
    with pytest.raises(ValueError, match="near_m"):
        region_masks(image, normals, valid, depth_gt=depth, near_m=0.0)
