"""The KITTI-format fixture is exactly consistent with the synthetic world it is rendered from: LiDAR points lie on
the surfaces camera 2 sees, generate_depth_map reproduces the rendered depth (monodepth2's pixel convention),
stereo 2015 disparities warp image_3 onto image_2, and odometry poses warp frame t-1 onto frame t."""

import shutil

import numpy as np
import pytest
import torch

from selfsup_geo.data.kitti import (
    generate_depth_map,
    load_raw_calibration,
    load_stereo2015_calibration,
    load_velodyne_points,
    odometry_calib_path,
    odometry_image_path,
    odometry_poses_path,
    raw_image_path,
    read_calib_file,
    read_disparity_png,
    read_image,
    read_odometry_calib,
    read_odometry_poses,
    read_split_file,
    read_train_mapping,
    stereo2015_paths,
    velodyne_path,
    write_kitti_fixture,
)
from selfsup_geo.data.kitti.fixture import write_raw_calibration
from selfsup_geo.data.kitti.fixture.rig import path_length
from selfsup_geo.geometry import inverse_warp, resize_intrinsics, sample

H, W = 94, 310
FRAMES = 4


@pytest.fixture(scope="module")
def info(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti")
    yield write_kitti_fixture(root, drives=2, frames_per_drive=FRAMES, image_size=(H, W), odometry_frames=5,
                              odometry_size=(48, 160), stereo2015_images=3, seed=0)  # fmt: skip
    shutil.rmtree(root, ignore_errors=True)


def _t(a):
    return torch.from_numpy(np.ascontiguousarray(a, np.float64))


def _photometric(target, source, depth, T_tgt_to_src, K):
    """Mean |target - source warped onto target| over valid pixels with known depth; (H,W,3) numpy images."""
    img = lambda x: _t(x).permute(2, 0, 1)[None]
    warped, valid = inverse_warp(img(source), _t(depth)[None, None], _t(T_tgt_to_src)[None], _t(K)[None])
    mask = valid[0, 0] & (_t(depth) > 0)
    return float((warped[0] - img(target)[0]).abs().mean(0)[mask].mean())


def test_layout_calibration_and_splits(info):
    calib = load_raw_calibration(info.root / "2011_09_26")
    assert calib.image_size == (H, W) and info.calibration.image_size == (H, W)
    # Rescaled like an image resize (f' = s f, c' = s (c + 1/2) - 1/2), to the 7 digits KITTI writes.
    full = write_raw_calibration(info.root / "full_size_calibration", (375, 1242))
    K = resize_intrinsics(_t(full.K(2))[None], (375, 1242), (H, W))[0].numpy()
    np.testing.assert_allclose(calib.K(2), K, rtol=1e-6)
    assert calib.baseline == pytest.approx(full.baseline, rel=1e-6)  # the rig itself does not change
    np.testing.assert_allclose(calib.rect_to_cam(3), full.rect_to_cam(3), atol=1e-6)
    assert read_calib_file(info.root / "2011_09_26" / "calib_cam_to_cam.txt")["calib_time"] == "09-Jan-2012 13:57:47"

    train, val, test = (read_split_file(info.splits[k]) for k in ("eigen_zhou_train", "eigen_zhou_val", "eigen_test"))
    assert {e.folder for e in test}.isdisjoint({e.folder for e in train + val})
    assert {e.side for e in train} == {"l", "r"}
    for e in train + val + test:
        for frame in (e.frame, e.frame - 1):  # every line has its previous frame
            for cam in (2, 3):
                assert read_image(raw_image_path(info.root, e.folder, frame, cam)).shape == (H, W, 3)
            assert velodyne_path(info.root, e.folder, frame).is_file()


def _lidar_in_view(info, folder, frame):
    """Unrounded cam-2 pixel coordinates (N,2) and z (N,) of the scan's points that land in the image."""
    pts = load_velodyne_points(velodyne_path(info.root, folder, frame))
    assert pts.dtype == np.float32 and 0 <= pts[:, 3].min() and pts[:, 3].max() <= 1
    assert (pts[:, 0] < 0).sum() > 100  # a full sweep: points behind the car too
    p = np.c_[pts[:, :3].astype(np.float64), np.ones(len(pts))] @ info.calibration.velo_to_rect_image(2).T
    p = p[(pts[:, 0] >= 0) & (p[:, 2] > 0)]
    uv = p[:, :2] / p[:, 2:]
    inside = (uv[:, 0] > -0.5) & (uv[:, 0] < W - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < H - 0.5)
    return uv[inside], p[inside, 2]


@pytest.mark.parametrize("frame", [0, FRAMES - 1])
def test_lidar_points_lie_on_what_camera_2_sees(info, frame):
    """Through the calibration as written, each LiDAR point projects to where camera 2's ray meets the same surface
    at the same depth (float32 storage: ~1e-7); the only exceptions are points hidden from the camera (the LiDAR
    sits 27 cm behind it), where the camera's ray stops NEARER. Checks P_rect / R_rect / velo_to_cam vs the rig."""
    folder = info.drives[0]
    uv, z = _lidar_in_view(info, folder, frame)
    cam_to_world = np.linalg.inv(info.world_to_cam(folder, frame, 2))
    rays = np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(info.calibration.K(2)).T  # z = 1: t is z-depth
    t = info.worlds[folder].intersect(cam_to_world[:3, 3], rays @ cam_to_world[:3, :3].T).t
    rel = (t - z) / z
    agree = np.abs(rel) < 1e-5
    assert len(z) > 2000 and agree.mean() > 0.97
    assert np.all(rel[~agree] < 0), "a LiDAR point lies in front of the surface the camera sees"


def test_depth_map_reproduces_rendered_depth(info):
    """map[r, c] comes from a point whose exact pixel coordinate is within half a pixel of (c + 1, r + 1) (KITTI's
    1-based rounding, as monodepth2). 1/z is affine in pixel coordinates on a plane, so the depth at a sub-pixel
    position lies between the rendered depths of the pixels around it: we require map[r, c] within [min, max]
    (+-1e-4 for float32) of the rendered depth over the 3x3 pixels centred at (r + 1, c + 1). Measured: ~97 % of
    the points (the rest are LiDAR points hidden from the camera, or at depth edges); with the centre at (r, c) or
    (r + 2, c + 2), i.e. an off-by-one in either direction, only ~55 %."""
    folder, frame = info.drives[1], 2
    z_map = generate_depth_map(info.root / info.date, velodyne_path(info.root, folder, frame), vel_depth=False)
    rendered = np.pad(info.depth[folder, frame], 3, mode="edge")
    r, c = np.nonzero(z_map)
    assert len(r) > 2000 and z_map.shape == (H, W)

    def fraction_in_hull(shift):
        lo = np.full(len(r), np.inf)
        hi = np.zeros(len(r))
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nb = rendered[r + shift + dr + 3, c + shift + dc + 3]
                lo, hi = np.minimum(lo, nb), np.maximum(hi, nb)
        d = z_map[r, c]
        return np.mean((d >= lo * (1 - 1e-4)) & (d <= hi * (1 + 1e-4)))

    assert fraction_in_hull(1) > 0.95
    assert fraction_in_hull(0) < 0.8 and fraction_in_hull(2) < 0.8
    # vel_depth (the Eigen ground truth): the velodyne x of the same points, ~27 cm more than camera z.
    x_map = generate_depth_map(info.root / info.date, velodyne_path(info.root, folder, frame), vel_depth=True)
    both = (x_map > 0) & (z_map > 0)
    assert both.sum() >= 0.99 * (z_map > 0).sum()
    assert np.median(x_map[both] - z_map[both]) == pytest.approx(0.27, abs=0.02)


def test_stereo2015_disparity_mapping_and_calibration(info):
    root = info.stereo2015_root
    mapping = read_train_mapping(root / "devkit" / "mapping" / "train_mapping.txt")
    assert len(mapping) == 200 and all(m is None for m in mapping[3:])
    train = {(e.folder, e.frame) for e in read_split_file(info.splits["eigen_zhou_train"])}
    kinds = []
    for image in info.stereo2015:
        paths = stereo2015_paths(root, image.index)
        entry = mapping[image.index]
        if entry is None:
            kinds.append("unmapped")
            assert image.source is None
        else:
            date, drive, frame = entry
            source = (f"{date}/{drive}", frame)
            assert source == image.source and (source in train) == image.in_eigen_zhou_train
            kinds.append("train" if source in train else "not train")
            assert paths.image_2.read_bytes() == raw_image_path(info.root, *source, cam=2).read_bytes()
        calib = load_stereo2015_calibration(paths.calib)
        assert calib.image_size == (H, W) and calib.baseline == pytest.approx(info.calibration.baseline)
        # Disparity: uint16 / 256, sparse (LiDAR pixels only), d = fx b / depth of the rendered camera-2 depth.
        disparity = read_disparity_png(paths.disp_noc_0)
        valid = disparity > 0
        assert 0.05 < valid.mean() < 0.5
        np.testing.assert_allclose(disparity, image.disparity, atol=0.5 / 256 + 1e-6)
        depth = calib.K(2)[0, 0] * calib.baseline / disparity[valid]
        np.testing.assert_allclose(depth, image.depth[valid], rtol=(0.5 / 256) / disparity[valid].min() + 1e-6)
        # The disparity carries image_3 onto image_2: I2(u, v) = I3(u - d, v); the opposite sign does not.
        left, right = read_image(paths.image_2), read_image(paths.image_3)
        v, u = np.nonzero(valid)
        for sign, good in ((-1, True), (1, False)):
            pixels = _t(np.stack([u + sign * disparity[valid], v], -1))[None, None]
            warped = sample(_t(right).permute(2, 0, 1)[None], pixels)[0, :, 0].T.numpy()
            inside = (u + sign * disparity[valid] >= 0) & (u + sign * disparity[valid] <= W - 1)
            error = np.abs(warped - left[v, u]).mean(1)[inside].mean()
            assert (error < 0.03) if good else (error > 0.06), (sign, error)
    assert kinds == ["train", "not train", "unmapped"]


def test_odometry_poses_calibration_and_images(info):
    root = info.odometry_root
    for seq in ("09", "10"):
        poses = read_odometry_poses(odometry_poses_path(root, seq))
        np.testing.assert_allclose(poses, info.odometry_poses[seq], rtol=1e-5, atol=2e-6)
        np.testing.assert_array_equal(poses[0], np.eye(4))
        assert np.all(np.diff(poses[:, 2, 3]) > 0.5)  # camera 0 drives forward (+z of frame 0), 0.6-1.4 m/frame
        assert info.odometry_lengths[seq] == pytest.approx(path_length(poses), rel=1e-5)
        calib = read_odometry_calib(odometry_calib_path(root, seq))
        assert calib.baseline == pytest.approx(info.calibration.baseline, rel=1e-6)
        assert read_image(odometry_image_path(root, seq, 4, cam=3)).shape == (48, 160, 3)

    # poses.txt holds T_cam0_i_to_cam0_0, so the motion from t to t-1 is inv(pose[t-1]) pose[t]; in camera 2
    # (6 cm beside cam 0) it is conjugated by cam0_to_cam(2). It warps image t-1 onto image t; its inverse does not.
    seq, t = "09", 3
    poses = read_odometry_poses(odometry_poses_path(root, seq))
    calib = read_odometry_calib(odometry_calib_path(root, seq))
    C2 = calib.cam0_to_cam(2)
    T_t_to_prev = C2 @ np.linalg.inv(poses[t - 1]) @ poses[t] @ np.linalg.inv(C2)
    world = info.worlds[f"odometry/{seq}"]
    # Camera 2 follows the synthetic drive: the same motion, to the 7 digits of poses.txt.
    np.testing.assert_allclose(T_t_to_prev, world.camera_pose(t - 1) @ np.linalg.inv(world.camera_pose(t)), atol=1e-5)
    depth = world.render(world.camera_pose(t), calib.K(2), 48, 160).depth
    current, previous = (read_image(odometry_image_path(root, seq, f)) for f in (t, t - 1))
    good = _photometric(current, previous, depth, T_t_to_prev, calib.K(2))
    bad = _photometric(current, previous, depth, np.linalg.inv(T_t_to_prev), calib.K(2))
    assert good < 0.03 and bad > 2 * good, (good, bad)


def test_fixture_rejects_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="frames_per_drive must be an integer >= 2"):
        write_kitti_fixture(tmp_path, frames_per_drive=1)
    with pytest.raises(ValueError, match=r"image_size must be \(H, W\)"):
        write_kitti_fixture(tmp_path, image_size=(94,))
    with pytest.raises(ValueError, match="stereo2015_images must be at most 200"):
        write_kitti_fixture(tmp_path, stereo2015_images=201)
