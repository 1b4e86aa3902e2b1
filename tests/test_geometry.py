import math

import pytest
import torch
import torch.nn.functional as F
from _analytic import inverse_depth_of_plane, kitti_like_K, plane_normal, render_plane
from scipy.spatial.transform import Rotation

from selfsup_geo.geometry import (
    backproject,
    crop_intrinsics,
    inverse_warp,
    invert_pose,
    normals_from_depth,
    pose_vec_to_mat,
    project,
    resize_intrinsics,
    rotate_normals,
    stereo_transform,
    transform_points_map,
)
from selfsup_geo.geometry.warp import _normalised_grid, _source_pixels_composed, project_to_source

H, W = 48, 160


def angle_deg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.rad2deg(torch.arccos((a * b).sum(1).clamp(-1, 1)))


@pytest.mark.parametrize("skew", [0.0, 0.3])
def test_backproject_project_round_trip(skew):
    K = kitti_like_K(H, W, batch=2)
    K[:, 0, 1] = skew  # the rays invert the whole K, as project applies it
    depth = torch.rand(2, 1, H, W, dtype=torch.float64) * 30 + 1
    pixels, z = project(backproject(depth, K), K)
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    assert torch.allclose(pixels[..., 0], u.expand(2, H, W), atol=1e-9)
    assert torch.allclose(pixels[..., 1], v.expand(2, H, W), atol=1e-9)
    assert torch.allclose(z, depth)


def test_backprojected_points_are_nchw_contiguous_inside_and_outside_shared_geometry():
    # A channels-last points map (rays kept as kornia's permuted view) puts every transform's batched product and
    # the per-component maths on strided slow paths: the loss took 1.16x the time.
    from selfsup_geo.geometry.memo import shared_geometry

    K = kitti_like_K(H, W, batch=2)
    depth = torch.rand(2, 1, H, W, dtype=K.dtype) * 30 + 1
    assert backproject(depth, K).is_contiguous()
    with shared_geometry():
        backproject(depth, K)
        assert backproject(depth * 2, K).is_contiguous()  # the rays kept in the scope, a second depth map
    assert transform_points_map(pose_vec_to_mat(torch.rand(2, 6, dtype=K.dtype)), backproject(depth, K)).is_contiguous()


@pytest.mark.parametrize("k_batch", [1, 2])
def test_backproject_and_project_equal_kornia_in_value_and_gradient(k_batch):
    """The fast forms (shared rays, one matrix product) against kornia's depth_to_3d_v2 and project_points."""
    from kornia.geometry.camera.perspective import project_points
    from kornia.geometry.depth import depth_to_3d_v2

    K = kitti_like_K(H, W, batch=k_batch).double()
    K[:, 0, 1] = 0.0  # kornia's projection has no skew term
    depth = (torch.rand(2, 1, H, W, dtype=torch.float64) * 30 + 2).requires_grad_()
    ours = backproject(depth, K)
    theirs = depth_to_3d_v2(depth[:, 0], K.expand(2, 3, 3)).permute(0, 3, 1, 2)
    torch.testing.assert_close(ours, theirs, rtol=1e-12, atol=1e-12)
    g = torch.randn_like(ours)
    torch.testing.assert_close(torch.autograd.grad(ours, depth, g)[0], torch.autograd.grad(theirs, depth, g)[0])

    points = (torch.randn(2, 3, H, W, dtype=torch.float64) + torch.tensor([0.0, 0.0, 8.0]).view(1, 3, 1, 1)
              ).requires_grad_()
    pixels, z = project(points, K)
    reference = project_points(points.permute(0, 2, 3, 1), K.expand(2, 3, 3)[:, None, None])
    torch.testing.assert_close(pixels, reference, rtol=1e-10, atol=1e-9)
    assert torch.equal(z, points[:, 2:3])
    g = torch.randn_like(pixels)
    torch.testing.assert_close(torch.autograd.grad(pixels, points, g)[0],
                               torch.autograd.grad(reference, points, g)[0], rtol=1e-9, atol=1e-9)


def test_backproject_follows_camera_convention():
    K = kitti_like_K(H, W)
    points = backproject(torch.full((1, 1, H, W), 10.0, dtype=torch.float64), K)
    # x grows to the right, y grows downwards, z is the depth.
    assert points[0, 0, 0, -1] > 0 > points[0, 0, 0, 0]
    assert points[0, 1, -1, 0] > 0 > points[0, 1, 0, 0]
    assert torch.all(points[0, 2] == 10.0)


def test_pose_vec_to_mat_matches_rodrigues():
    torch.manual_seed(0)
    vec = torch.randn(5, 6, dtype=torch.float64)
    vec[0, 3:] = 0.0  # identity rotation
    vec[1, 3:] = 1e-5  # Taylor branch
    T = pose_vec_to_mat(vec)
    R_ref = torch.from_numpy(Rotation.from_rotvec(vec[:, 3:].numpy()).as_matrix())
    assert torch.allclose(T[:, :3, :3], R_ref, atol=1e-12)
    assert torch.allclose(T[:, :3, 3], vec[:, :3])
    assert torch.all(T[:, 3] == torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64))


@pytest.mark.parametrize("rotation", [0.0, 1e-5, 0.3])
def test_pose_vec_to_mat_gradients_reach_all_six_inputs(rotation):
    vec = torch.full((1, 6), rotation, dtype=torch.float64)
    vec[:, :3] = torch.tensor([0.2, -0.1, 1.0])
    vec.requires_grad_(True)
    assert torch.autograd.gradcheck(pose_vec_to_mat, (vec,))
    jac = torch.autograd.functional.jacobian(lambda v: pose_vec_to_mat(v)[:, :3, :], vec)
    per_input = jac.reshape(12, 6).abs().sum(0)
    assert torch.all(per_input > 1e-3), per_input


def test_invert_pose_round_trip():
    T = pose_vec_to_mat(torch.randn(3, 6, dtype=torch.float64))
    eye = torch.eye(4, dtype=torch.float64).expand(3, 4, 4)
    assert torch.allclose(invert_pose(T) @ T, eye, atol=1e-12)


def test_stereo_transform_moves_points_left_in_the_right_camera():
    T = stereo_transform(0.54, batch_size=2, dtype=torch.float64)
    point = torch.tensor([1.0, 0.0, 10.0, 1.0], dtype=torch.float64)
    assert torch.allclose(T[0] @ point, torch.tensor([0.46, 0.0, 10.0, 1.0], dtype=torch.float64))
    assert T.shape == (2, 4, 4)


def _warp_error(T_tgt_to_src: torch.Tensor, T_used: torch.Tensor, normal, dist=8.0):
    K = kitti_like_K(H, W)
    target, depth = render_plane(normal, dist, K, H, W)
    source, _ = render_plane(normal, dist, K, H, W, T_ref_to_cam=T_tgt_to_src)
    warped, valid = inverse_warp(source, depth, T_used[None], K)
    assert valid.float().mean() > 0.5
    err = (warped - target).abs().mean(1, keepdim=True)[valid]
    return err.mean().item()


@pytest.mark.parametrize("tilt,yaw", [(0.0, 0.0), (60.0, 0.0), (10.0, 35.0)])
def test_inverse_warp_reproduces_target_for_stereo_pair(tilt, yaw):
    T = stereo_transform(0.54, dtype=torch.float64)[0]
    normal = plane_normal(tilt, yaw)
    assert _warp_error(T, T, normal) < 0.01
    # The wrong baseline sign (right camera on the left) must not pass.
    assert _warp_error(T, stereo_transform(-0.54, dtype=torch.float64)[0], normal) > 0.02


def test_inverse_warp_reproduces_target_for_known_motion():
    T = pose_vec_to_mat(torch.tensor([[0.1, 0.02, -0.9, 0.01, 0.04, -0.005]], dtype=torch.float64))[0]
    normal = plane_normal(20.0, 15.0)
    assert _warp_error(T, T, normal) < 0.01
    assert _warp_error(T, invert_pose(T[None])[0], normal) > 0.02  # transposed pose fails


def test_inverse_warp_validity_mask():
    K = kitti_like_K(H, W)
    depth = torch.full((1, 1, H, W), 5.0, dtype=torch.float64)
    src = torch.rand(1, 3, H, W, dtype=torch.float64)
    # Shift by exactly 4 pixels to the left: u' = u - 4 for a right camera 4 px of disparity away.
    baseline = 4 * 5.0 / K[0, 0, 0].item()
    warped, valid = inverse_warp(src, depth, stereo_transform(baseline, dtype=torch.float64), K)
    assert not valid[..., :4].any() and valid[..., 4:].all()
    assert torch.allclose(warped[..., 4:], src[..., :-4], atol=1e-9)  # no off-by-one pixel
    # Points behind the source camera are invalid.
    behind = torch.eye(4, dtype=torch.float64)[None].clone()
    behind[0, 2, 3] = -10.0
    assert not inverse_warp(src, depth, behind, K)[1].any()
    # Unknown depth (0) is invalid.
    assert not inverse_warp(src, torch.zeros_like(depth), torch.eye(4, dtype=torch.float64)[None], K)[1].any()


def test_inverse_warp_gradcheck():
    K = kitti_like_K(6, 8)
    src = torch.rand(1, 2, 6, 8, dtype=torch.float64, requires_grad=True)
    depth = (torch.rand(1, 1, 6, 8, dtype=torch.float64) + 4).requires_grad_(True)
    # A generic pose: with ty = 0 every sample lands on an integer row, where bilinear sampling has a kink.
    vec = torch.tensor([[0.1, 0.013, 0.05, 0.007, 0.01, 0.003]], dtype=torch.float64, requires_grad=True)
    fn = lambda s, d, v: inverse_warp(s, d, pose_vec_to_mat(v), K)[0]
    assert torch.autograd.gradcheck(fn, (src, depth, vec), atol=1e-6)


def _awkward_projection_inputs(batch_T: int):
    """Depth with an unknown pixel, a skewed K, and poses that put some points behind the source camera."""
    gen = torch.Generator().manual_seed(3)
    B, h, w = 2, 5, 7
    K = torch.tensor([[[6.0, 0.3, 3.2], [0.1, 5.0, 2.1], [0.0, 0.0, 1.0]]], dtype=torch.float64).expand(B, 3, 3)
    depth = torch.rand(B, 1, h, w, dtype=torch.float64, generator=gen) * 3 + 0.5
    depth[0, 0, 1, 1] = 0.0
    vec = torch.randn(batch_T, 6, dtype=torch.float64, generator=gen) * 0.2
    vec[-1, 2] = -2.0  # the last pose moves the camera 2 m forward: the nearer points end up behind it
    return depth, vec, K.clone()


@pytest.mark.parametrize("batch_T", [2, 1])
def test_project_to_source_written_gradient_equals_autograd_of_the_composed_maths(batch_T):
    depth, vec, K = _awkward_projection_inputs(batch_T)
    T = pose_vec_to_mat(vec)
    pixels, points, valid = project_to_source(depth, T, K)
    ref_pixels, ref_points, in_front = _source_pixels_composed(depth, T.expand(2, 4, 4), K)
    assert 0 < (~in_front).sum() < in_front.numel()  # both kinds of point are there
    torch.testing.assert_close(pixels, ref_pixels, rtol=0, atol=1e-12)
    torch.testing.assert_close(points, ref_points, rtol=0, atol=1e-12)
    assert pixels.is_contiguous() and points.is_contiguous() and not (valid & ~in_front).any()
    # Behind the camera: the principal point, as the composed version's (0, 0, 1) stand-in gives.
    torch.testing.assert_close(pixels[~in_front[:, 0]][0], K[0, :2, 2])

    g_pixels = torch.randn(pixels.shape, dtype=torch.float64)
    g_points = torch.randn(points.shape, dtype=torch.float64)
    grads = []
    for composed in (False, True):
        d, v = depth.clone().requires_grad_(), vec.clone().requires_grad_()
        T = pose_vec_to_mat(v)
        p, x = (_source_pixels_composed(d, T.expand(2, 4, 4), K) if composed else project_to_source(d, T, K))[:2]
        grads.append(torch.autograd.grad((p * g_pixels).sum() + (x * g_points).sum(), (d, v)))
    for ours, ref in zip(*grads, strict=True):
        torch.testing.assert_close(ours, ref, rtol=1e-10, atol=1e-12)
    d, v = depth.clone().requires_grad_(), vec.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda d, v: project_to_source(d, pose_vec_to_mat(v), K)[:2], (d, v))
    # Only the pixels used (the photometric terms), only the points used: each gradient alone is right too.
    assert torch.autograd.gradcheck(lambda d, v: project_to_source(d, pose_vec_to_mat(v), K)[0], (d, v))
    assert torch.autograd.gradcheck(lambda d, v: project_to_source(d, pose_vec_to_mat(v), K)[1], (d, v))


def test_project_to_source_with_intrinsics_that_require_grad_falls_back_to_autograd():
    depth, vec, K = _awkward_projection_inputs(2)
    K = K.requires_grad_()
    pixels, _, _ = project_to_source(depth, pose_vec_to_mat(vec), K)
    (g_K,) = torch.autograd.grad(pixels.sum(), K)
    assert g_K[:, 0, 0].abs().min() > 0 and g_K[:, 1, 2].abs().min() > 0


def test_normalised_grid_addresses_the_border_pixel_centres():
    pixels = torch.tensor([[[[0.0, 0.0], [15.0, 11.0], [7.5, 5.5]]]], dtype=torch.float64)  # (1, 1, 3, 2)
    grid = _normalised_grid(pixels, 12, 16)
    torch.testing.assert_close(grid, torch.tensor([[[[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0]]]], dtype=torch.float64))
    x = torch.rand(1, 4, 5, 2, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p: _normalised_grid(p, 6, 9), (x,))


@pytest.mark.parametrize("tilt,yaw", [(70.0, 0.0), (15.0, 40.0), (-30.0, -20.0)])
def test_normals_from_depth_of_slanted_plane(tilt, yaw):
    K = kitti_like_K(H, W)
    normal = plane_normal(tilt, yaw)
    _, depth = render_plane(normal, 6.0, K, H, W)
    assert (depth > 0).all()
    n = normals_from_depth(depth, K)
    err = angle_deg(n, normal.view(1, 3, 1, 1))[:, 2:-2, 2:-2]
    assert err.max() < 0.5
    assert ((n * backproject(depth, K)).sum(1) < 0).all()  # facing the camera


def test_normals_from_depth_fronto_parallel():
    K = kitti_like_K(H, W, dtype=torch.float32)
    n = normals_from_depth(torch.full((2, 1, H, W), 7.0), K.expand(2, 3, 3))
    assert torch.allclose(n, torch.tensor([0.0, 0.0, -1.0]).view(1, 3, 1, 1).expand_as(n), atol=1e-6)


def test_normals_from_depth_gradcheck():
    K = kitti_like_K(5, 7)
    normal = plane_normal(30.0, 10.0)
    depth = (1.0 / inverse_depth_of_plane(normal, 5.0, K, 5, 7)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda d: normals_from_depth(d, K), (depth,))


def test_rotate_normals_round_trip_and_sign():
    R = pose_vec_to_mat(torch.tensor([[0, 0, 0, 0.0, math.pi / 2, 0]], dtype=torch.float64))
    n = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64).view(1, 3, 1, 1).expand(1, 3, 2, 2)
    turned = rotate_normals(n, R)
    # A quarter turn about +y (right-hand rule) maps -z to -x.
    assert torch.allclose(turned[0, :, 0, 0], torch.tensor([-1.0, 0.0, 0.0], dtype=torch.float64), atol=1e-12)
    assert torch.allclose(rotate_normals(turned, invert_pose(R)), n, atol=1e-12)


def test_resize_intrinsics_follow_the_image():
    K = kitti_like_K(96, 320)
    normal = plane_normal(50.0, 10.0)
    full, _ = render_plane(normal, 6.0, K, 96, 320, freq=0.6)
    half = F.interpolate(full, size=(48, 160), mode="bilinear", align_corners=False, antialias=True)
    direct, _ = render_plane(normal, 6.0, resize_intrinsics(K, (96, 320), (48, 160)), 48, 160, freq=0.6)
    err = (half - direct).abs()[..., 4:-4, 4:-4].mean()
    # Scaling the principal point naively (c' = s c) misplaces the image by a quarter pixel.
    naive_K = K.clone()
    naive_K[:, :2] *= 0.5
    naive, _ = render_plane(normal, 6.0, naive_K, 48, 160, freq=0.6)
    naive_err = (half - naive).abs()[..., 4:-4, 4:-4].mean()
    assert err < 0.5 * naive_err, (err, naive_err)


def test_crop_intrinsics_follow_the_image():
    K = kitti_like_K(H, W)
    normal = plane_normal(40.0, -10.0)
    full, depth = render_plane(normal, 6.0, K, H, W)
    crop, crop_depth = render_plane(normal, 6.0, crop_intrinsics(K, top=5, left=9), H - 10, W - 20)
    assert torch.allclose(crop, full[..., 5:H - 5, 9:W - 11], atol=1e-12)
    assert torch.allclose(crop_depth, depth[..., 5:H - 5, 9:W - 11], atol=1e-12)


def test_bad_shapes_name_the_argument():
    K = kitti_like_K(H, W)
    with pytest.raises(ValueError, match="depth must have shape"):
        backproject(torch.ones(1, H, W, dtype=torch.float64), K)
    with pytest.raises(ValueError, match="K must have shape"):
        backproject(torch.ones(1, 1, H, W, dtype=torch.float64), torch.eye(4)[None])
    with pytest.raises(ValueError, match=r"\(B, 6\)"):
        pose_vec_to_mat(torch.zeros(2, 7))


def test_unit_vectors_match_f_normalize_in_value_and_gradient():
    from selfsup_geo.geometry.normals import unit_vectors

    x = torch.randn(2, 3, 5, 7, dtype=torch.float64)
    x[0, :, 0, 0] = 0.0  # the eps branch
    a = x.clone().requires_grad_(True)
    b = x.clone().requires_grad_(True)
    w = torch.randn_like(x)
    (unit_vectors(a) * w).sum().backward()
    (torch.nn.functional.normalize(b, dim=1, eps=1e-8) * w).sum().backward()
    assert torch.allclose(unit_vectors(x), torch.nn.functional.normalize(x, dim=1, eps=1e-8), atol=1e-12)
    assert torch.allclose(a.grad, b.grad, atol=1e-9)
