"""The paper's depth (Table I) and normal (Table II) protocols against answers worked out by hand."""

import math

import numpy as np
import pytest
import torch

from selfsup_geo.data import SyntheticWorld, kitti_intrinsics
from selfsup_geo.data.kitti import SplitEntry
from selfsup_geo.eval.depth_protocol import (
    DepthEvaluator,
    crop_mask,
    eigen_crop_mask,
    evaluate_depth,
    garg_crop_mask,
    resize_depth,
)
from selfsup_geo.eval.normal_protocol import (
    NormalEvaluator,
    StereoCalibration,
    disparity_to_depth,
    normal_ground_truth,
    normals_from_depth_prediction,
    resize_normals,
    select_normal_eval_images,
    stereo2015_calibration,
)

# ---- depth ---------------------------------------------------------------------------------------------------


def _rows_cols(mask):
    rows, cols = np.nonzero(mask.any(1))[0], np.nonzero(mask.any(0))[0]
    return rows.min(), rows.max() + 1, cols.min(), cols.max() + 1


def test_garg_and_eigen_crops_at_kitti_size():
    garg = garg_crop_mask(375, 1242)
    assert _rows_cols(garg) == (153, 371, 44, 1197)
    assert garg.sum() == (371 - 153) * (1197 - 44)  # a full rectangle
    assert _rows_cols(eigen_crop_mask(375, 1242)) == (124, 342, 44, 1197)
    assert crop_mask(None, 4, 5).all()
    with pytest.raises(ValueError, match="crop must be one of"):
        crop_mask("centre", 4, 5)


def _gt_maps(n=3, h=30, w=60, seed=0):
    """Ground truths below 60 m (so 1.3x stays under the 80 m cap), with holes like LiDAR."""
    rng = np.random.default_rng(seed)
    maps = []
    for _ in range(n):
        gt = rng.uniform(2.0, 60.0, (h, w))
        gt[rng.random((h, w)) < 0.5] = 0.0
        maps.append(gt)
    return maps


def test_ground_truth_against_itself_is_perfect():
    gts = _gt_maps()
    m = evaluate_depth(gts, [np.where(g > 0, g, 10.0) for g in gts], crop=None)
    assert m["abs_rel"] == 0 and m["sq_rel"] == 0 and m["rmse"] == 0 and m["rmse_log"] == 0
    assert m["a1"] == m["a2"] == m["a3"] == 1 and m["n_images"] == 3


def test_ten_percent_too_far_gives_the_hand_computed_errors():
    gts = _gt_maps()
    m = evaluate_depth(gts, [1.1 * np.where(g > 0, g, 10.0) for g in gts], crop=None)
    assert m["abs_rel"] == pytest.approx(0.1, abs=1e-12)
    # sq_rel = mean((0.1 g)^2 / g) = 0.01 mean(g), per image, then averaged over the images.
    assert m["sq_rel"] == pytest.approx(np.mean([0.01 * g[g > 0].mean() for g in gts]), rel=1e-12)
    assert m["rmse"] == pytest.approx(np.mean([0.1 * np.sqrt(np.mean(g[g > 0] ** 2)) for g in gts]), rel=1e-12)
    assert m["rmse_log"] == pytest.approx(math.log(1.1), rel=1e-12)
    assert m["a1"] == 1.0  # 1.1 < 1.25


def test_thirty_percent_too_far_fails_the_first_threshold_only():
    gts = _gt_maps()
    m = evaluate_depth(gts, [1.3 * np.where(g > 0, g, 10.0) for g in gts], crop=None)
    assert m["a1"] == 0.0 and m["a2"] == 1.0 and m["a3"] == 1.0  # 1.25 < 1.3 < 1.5625


def test_median_scaling_removes_a_global_scale_and_reports_it():
    gts = _gt_maps()
    m = evaluate_depth(gts, [1.1 * np.where(g > 0, g, 10.0) for g in gts], crop=None, median_scaling=True)
    assert m["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert m["ratio_median"] == pytest.approx(1 / 1.1) and m["ratio_std"] == pytest.approx(0.0, abs=1e-12)
    assert "ratio_median" not in evaluate_depth(gts, [np.where(g > 0, g, 1.0) for g in gts], crop=None)


def test_only_the_crop_and_the_depth_range_are_scored_and_predictions_are_clipped():
    h, w = 375, 1242
    gt = np.full((h, w), 20.0)
    pred = gt.copy()
    top, bottom, left, right = 153, 371, 44, 1197
    pred[:top] = pred[bottom:] = 200.0  # wrong only outside the Garg crop
    pred[:, :left] = pred[:, right:] = 200.0
    assert evaluate_depth([gt], [pred])["abs_rel"] == 0.0
    assert evaluate_depth([gt], [pred], crop=None)["abs_rel"] > 0.5
    # Row 153 is inside, row 152 outside: an error on row 153 counts.
    pred[top, left:right] = 22.0
    expected = 0.1 * (right - left) / ((bottom - top) * (right - left))
    assert evaluate_depth([gt], [pred])["abs_rel"] == pytest.approx(expected)
    # GT at or beyond 80 m is not scored; predictions beyond 80 m are clipped to 80 m.
    gt2, pred2 = np.full((10, 10), 70.0), np.full((10, 10), 100.0)
    gt2[0] = 85.0
    assert evaluate_depth([gt2], [pred2], crop=None)["abs_rel"] == pytest.approx(10 / 70)


def test_predictions_are_resized_bilinearly_on_inverse_depth():
    # A plane's inverse depth is affine in the pixel coordinates; bilinear upsampling keeps an affine function
    # exactly (away from the border, where it is clamped), resampling depth itself would not.
    H, W, h, w = 40, 120, 20, 60

    def inv_depth(rows, cols, height, width):
        u = (np.arange(cols) + 0.5) / cols * width - 0.5  # pixel centres of a (rows, cols) grid in full-size pixels
        v = (np.arange(rows) + 0.5) / rows * height - 0.5
        return 0.02 + 0.001 * u[None, :] + 0.002 * v[:, None]

    small = 1.0 / inv_depth(h, w, H, W)
    full = resize_depth(small, (H, W))
    truth = 1.0 / inv_depth(H, W, H, W)
    np.testing.assert_allclose(full[2:-2, 2:-2], truth[2:-2, 2:-2], rtol=1e-10)
    naive = torch.nn.functional.interpolate(torch.from_numpy(small)[None, None], size=(H, W), mode="bilinear")
    assert np.abs(naive[0, 0].numpy()[2:-2, 2:-2] / truth[2:-2, 2:-2] - 1).max() > 1e-3


def test_images_without_valid_ground_truth_are_skipped_and_counted():
    gts = _gt_maps(2)
    evaluator = DepthEvaluator(crop=None)
    evaluator.add(np.zeros((30, 60)), np.ones((15, 30)))
    for g in gts:
        evaluator.add(g, np.where(g > 0, g, 1.0))
    m = evaluator.result()
    assert m["n_images"] == 2 and m["n_skipped"] == 1 and m["abs_rel"] == 0.0
    with pytest.raises(ValueError, match="none of the 1 images had valid ground truth"):
        empty = DepthEvaluator()
        empty.add(np.zeros((5, 5)), np.ones((5, 5)))
        empty.result()


@pytest.mark.parametrize(
    ("gts", "preds", "message"),
    [
        ([np.ones((4, 4))], [], "1 ground-truth maps but 0 predictions"),
        ([np.ones((1, 4, 4))], [np.ones((4, 4))], r"ground truth of image 0 must be \(H, W\)"),
        ([np.ones((4, 4))], [-np.ones((4, 4))], "prediction of image 0 must be positive and finite"),
        ([np.ones((4, 4))], [np.full((4, 4), np.inf)], "prediction of image 0 must be positive and finite"),
        ([np.ones((4, 4))], [np.ones((3, 4, 4))], r"depth prediction must be \(h, w\)"),
    ],
)
def test_bad_depth_inputs_are_named(gts, preds, message):
    with pytest.raises(ValueError, match=message):
        evaluate_depth(gts, preds, crop=None)


# ---- normals -------------------------------------------------------------------------------------------------


def test_images_mapped_to_training_frames_are_dropped():
    mapping = [("2011_09_26", "2011_09_26_drive_0009_sync", 384), None,
               ("2011_09_26", "2011_09_26_drive_0009_sync", 390), ("2011_09_28", "2011_09_28_drive_0001_sync", 5)]
    train = [SplitEntry("2011_09_26/2011_09_26_drive_0009_sync", 384, "l"),
             SplitEntry("2011_09_26/2011_09_26_drive_0011_sync", 5, "r")]
    assert select_normal_eval_images(mapping, train) == ([1, 2, 3], [0])
    assert select_normal_eval_images(mapping, train, match="drive") == ([1, 3], [0, 2])
    with pytest.raises(ValueError, match="match must be"):
        select_normal_eval_images(mapping, train, match="date")


def test_disparity_to_depth_and_the_default_calibration(tmp_path):
    disp = np.array([[0.0, 10.0], [721.5377 * 0.54 / 20.0, 1.0]])
    depth = disparity_to_depth(disp, 721.5377, 0.54)
    assert depth[0, 0] == 0.0 and depth[0, 1] == pytest.approx(721.5377 * 0.54 / 10) and depth[1, 0] == pytest.approx(20)
    default = stereo2015_calibration(tmp_path / "missing.txt", (375, 1242))
    assert default.source == "default" and default.fx == 721.5377 and default.baseline == 0.54
    np.testing.assert_allclose(default.K[:2, 2], [609.5593, 172.854])
    calib = tmp_path / "000000.txt"
    calib.write_text("P_rect_02: 700 0 600 45 0 700 170 0 0 0 1 0\nP_rect_03: 700 0 600 -343 0 700 170 0 0 0 1 0\n")
    read = stereo2015_calibration(calib, (375, 1242))
    assert read.fx == 700 and read.baseline == pytest.approx(388 / 700) and read.K[0, 2] == 600


def _synthetic_stereo_view(h=96, w=320, key=(5, 1)):
    world = SyntheticWorld(key=key)
    K = kitti_intrinsics(h, w)
    return world, world.render(world.camera_pose(0), K, h, w), K


def _planar_interior(world, view):
    """Planar surfaces away from surface edges (the mean cross product straddles edges there)."""
    h, w = view.depth.shape
    s = np.pad(view.surface, 2, constant_values=-2)
    interior = np.ones((h, w), bool)
    for dy in range(5):
        for dx in range(5):
            interior &= s[dy:dy + h, dx:dx + w] == view.surface
    return interior & world.is_planar(view.surface)


def _angular_errors(normals, truth_hw3, mask):
    cos = np.clip((normals.transpose(1, 2, 0)[mask] * truth_hw3[mask]).sum(-1), -1, 1)
    return np.degrees(np.arccos(cos))


@pytest.mark.parametrize(("density", "median_below", "a11_above"), [(1.0, 3.0, 0.85), (0.3, 15.0, 0.45)])
def test_normal_ground_truth_recovers_the_rendered_normals_from_disparity(density, median_below, a11_above):
    """Disparity -> depth -> inpainting -> mean cross product with the full-size K gives the rendered normals.

    Dense disparity isolates the chain (a wrong K, baseline or sign is far off); sparse disparity adds the
    inpainting's texture-guided ripples, which the paper warns make GT normals unreliable (measured: median
    2.2 deg dense, 9 deg at 30% density on this view)."""
    world, view, K = _synthetic_stereo_view()
    rng = np.random.default_rng(0)
    fx, baseline = K[0, 0], 0.54
    lidar = (view.depth > 0) & (rng.random(view.depth.shape) < density)
    disparity = np.where(lidar, fx * baseline / np.where(view.depth > 0, view.depth, 1.0), 0.0)
    normals, mask = normal_ground_truth(view.image, disparity, StereoCalibration(fx, baseline, K, "test"), crop=None)
    assert np.array_equal(mask, lidar)
    scored = mask & _planar_interior(world, view)
    assert scored.sum() > 1000
    err = _angular_errors(normals, view.normals, scored)
    assert np.median(err) < median_below, np.median(err)
    assert np.mean(err < 11.25) > a11_above
    assert np.mean(err > 90) < 0.02  # facing the camera, like the rendered normals


def test_resized_normals_are_unit_and_predicted_depth_normals_face_the_camera():
    n = torch.zeros(3, 4, 6)
    n[0], n[2] = 0.6, -0.8
    n[:, :, 3:] = torch.tensor([0.0, -1.0, 0.0])[:, None, None]
    big = resize_normals(n, (8, 12))
    assert big.shape == (3, 8, 12) and torch.allclose(big.norm(dim=0), torch.ones(8, 12), atol=1e-6)
    assert torch.allclose(big[:, :, 0], torch.tensor([0.6, 0.0, -0.8])[:, None].expand(3, 8), atol=1e-6)
    # A wall at constant depth, predicted at half size: normal (0, 0, -1) at full size with the full-size K.
    K_full = np.array([[100.0, 0, 60], [0, 100, 20], [0, 0, 1]])
    normals = normals_from_depth_prediction(np.full((20, 60), 7.0), K_full, (40, 120))
    assert torch.allclose(normals, torch.tensor([0.0, 0.0, -1.0])[:, None, None].expand(3, 40, 120), atol=1e-5)


def test_normal_errors_are_pooled_over_pixels_or_averaged_over_images():
    def rotated(deg):  # a unit normal at `deg` degrees from (0, 0, -1)
        a = math.radians(deg)
        return torch.tensor([math.sin(a), 0.0, -math.cos(a)])

    gt = torch.tensor([0.0, 0.0, -1.0])[:, None, None].expand(3, 2, 2).clone()
    one = gt.clone()
    one[:, 0, 0] = rotated(10)
    mask_one = torch.zeros(2, 2, dtype=torch.bool)
    mask_one[0, 0] = True
    three = gt.clone()
    for r, c in ((0, 0), (0, 1), (1, 0)):
        three[:, r, c] = rotated(40)
    mask_three = torch.ones(2, 2, dtype=torch.bool)
    mask_three[1, 1] = False
    results = {}
    for average in ("pixels", "images"):
        ev = NormalEvaluator(average=average)
        ev.add("net", gt, one, mask_one)
        ev.add("net", gt, three, mask_three)
        results[average] = ev.result()["net"]
    assert results["pixels"]["mean"] == pytest.approx((10 + 3 * 40) / 4, abs=1e-3)
    assert results["pixels"]["a11"] == pytest.approx(0.25) and results["pixels"]["n_pixels"] == 4
    assert results["images"]["mean"] == pytest.approx((10 + 40) / 2, abs=1e-3)
    assert results["images"]["a11"] == pytest.approx(0.5) and results["images"]["n_images"] == 2
    with pytest.raises(ValueError, match="net: normals must be"):
        NormalEvaluator().add("net", gt, one[:, :1], mask_one)
