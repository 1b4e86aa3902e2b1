"""KITTI readers: exact values from real-format files, the depth-map projection rules, and the errors that name the
file (and line / key) for every malformed or missing input."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from selfsup_geo.data.kitti import (
    KittiFormatError,
    SplitEntry,
    generate_depth_map,
    load_raw_calibration,
    load_velodyne_points,
    odometry_image_path,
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
)
from selfsup_geo.data.kitti.fixture import write_raw_calibration
from selfsup_geo.data.kitti.io import write_velodyne_points

# The published 2011_09_26 values (DESIGN.md / the data set), typed in here independently of the writer.
P_RECT_02 = np.array([7.215377e02, 0.0, 6.095593e02, 4.485728e01, 0.0, 7.215377e02, 1.728540e02, 2.163791e-01,
                      0.0, 0.0, 1.0, 2.745884e-03]).reshape(3, 4)  # fmt: skip
P_RECT_03 = np.array([7.215377e02, 0.0, 6.095593e02, -3.395242e02, 0.0, 7.215377e02, 1.728540e02, 2.199936e00,
                      0.0, 0.0, 1.0, 2.729905e-03]).reshape(3, 4)  # fmt: skip
R_RECT_00 = np.array([9.999239e-01, 9.837760e-03, -7.445048e-03, -9.869795e-03, 9.999421e-01, -4.278459e-03,
                      7.402527e-03, 4.351614e-03, 9.999631e-01]).reshape(3, 3)  # fmt: skip
VELO_R = np.array([7.533745e-03, -9.999714e-01, -6.166020e-04, 1.480249e-02, 7.280733e-04, -9.998902e-01,
                   9.998621e-01, 7.523790e-03, 1.480755e-02]).reshape(3, 3)  # fmt: skip
VELO_T = np.array([-4.069766e-03, -7.631618e-02, -2.717806e-01])
H, W = 375, 1242


@pytest.fixture
def date_dir(tmp_path):
    write_raw_calibration(tmp_path / "2011_09_26", (H, W))
    return tmp_path / "2011_09_26"


def _drop_line(path: Path, key: str, replacement: str | None = None) -> None:
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith(key + ":")]
    path.write_text("\n".join(lines + ([replacement] if replacement else [])) + "\n")


# ---- calibration -----------------------------------------------------------------------------------------


def test_read_calib_file_exact_values_and_text(date_dir):
    cam = read_calib_file(date_dir / "calib_cam_to_cam.txt")
    assert cam["calib_time"] == "09-Jan-2012 13:57:47"  # holds colons, stays text
    np.testing.assert_array_equal(cam["corner_dist"], [9.95e-02])
    np.testing.assert_array_equal(cam["S_rect_02"], [1242.0, 375.0])
    np.testing.assert_array_equal(cam["P_rect_02"], P_RECT_02.ravel())
    np.testing.assert_array_equal(cam["P_rect_03"], P_RECT_03.ravel())
    np.testing.assert_array_equal(cam["R_rect_00"], R_RECT_00.ravel())
    assert cam["P_rect_02"].dtype == np.float64
    # KITTI's full key set: S, K, D, R, T, S_rect, R_rect, P_rect for cameras 00-03.
    for c in range(4):
        for key, n in (("S", 2), ("K", 9), ("D", 5), ("R", 9), ("T", 3), ("S_rect", 2), ("R_rect", 9), ("P_rect", 12)):
            assert cam[f"{key}_0{c}"].shape == (n,), f"{key}_0{c}"
    velo = read_calib_file(date_dir / "calib_velo_to_cam.txt")
    np.testing.assert_array_equal(velo["R"], VELO_R.ravel())
    np.testing.assert_array_equal(velo["T"], VELO_T)
    assert velo["calib_time"] == "15-Mar-2012 11:37:16"
    assert read_calib_file(date_dir / "calib_imu_to_velo.txt")["T"].shape == (3,)


def test_load_raw_calibration(date_dir):
    calib = load_raw_calibration(date_dir)
    assert calib.image_size == (375, 1242)
    np.testing.assert_array_equal(calib.P_rect[2], P_RECT_02)
    np.testing.assert_array_equal(calib.K(2), P_RECT_02[:, :3])
    np.testing.assert_array_equal(calib.R_rect_00, R_RECT_00)
    np.testing.assert_array_equal(calib.velo_to_cam[:3, :3], VELO_R)
    np.testing.assert_array_equal(calib.velo_to_cam[:3, 3], VELO_T)
    assert calib.baseline == pytest.approx((4.485728e01 + 3.395242e02) / 7.215377e02, abs=1e-12)
    assert 0.53 < calib.baseline < 0.54
    R4 = np.eye(4)
    R4[:3, :3] = R_RECT_00
    V = np.vstack([np.c_[VELO_R, VELO_T], [0, 0, 0, 1]])
    np.testing.assert_allclose(calib.velo_to_rect_image(2), P_RECT_02 @ R4 @ V, rtol=1e-14, atol=1e-12)
    # P_rect_0c = K [I | t_c]: projecting rectified-cam0 points with P equals K applied to the moved points.
    X = np.random.default_rng(0).uniform([-5, -2, 4], [5, 2, 40], (20, 3))
    for cam, P in ((2, P_RECT_02), (3, P_RECT_03)):
        moved = (calib.rect_to_cam(cam) @ np.c_[X, np.ones(20)].T)[:3]
        np.testing.assert_allclose(calib.K(cam) @ moved, P @ np.c_[X, np.ones(20)].T, rtol=1e-12)
    # The colour cameras sit ~6 cm left (cam 2) and ~47 cm right (cam 3) of cam 0: a camera on the right sees
    # points at smaller x, so its offset is negative.
    assert calib.rect_to_cam(2)[0, 3] == pytest.approx(0.0599, abs=5e-4)
    assert calib.rect_to_cam(3)[0, 3] == pytest.approx(-0.4729, abs=5e-4)


@pytest.mark.parametrize(
    "filename, key, count",
    [("calib_cam_to_cam.txt", "P_rect_03", 12), ("calib_cam_to_cam.txt", "R_rect_00", 9),
     ("calib_cam_to_cam.txt", "S_rect_02", 2), ("calib_velo_to_cam.txt", "R", 9), ("calib_velo_to_cam.txt", "T", 3)],
)  # fmt: skip
def test_missing_calibration_key_names_file_key_and_count(date_dir, filename, key, count):
    _drop_line(date_dir / filename, key)
    with pytest.raises(KittiFormatError, match=rf"{filename}: key '{key}' is missing, expected {count} values"):
        load_raw_calibration(date_dir)


def test_wrong_value_count_and_text_values(date_dir):
    path = date_dir / "calib_cam_to_cam.txt"
    _drop_line(path, "P_rect_02", "P_rect_02: " + " ".join(["1.0"] * 11))
    with pytest.raises(KittiFormatError, match=r"calib_cam_to_cam.txt: key 'P_rect_02' has 11 values, expected 12"):
        load_raw_calibration(date_dir)
    _drop_line(path, "P_rect_02", "P_rect_02: not numbers")
    with pytest.raises(KittiFormatError, match=r"'P_rect_02' holds text 'not numbers', expected 12 numbers"):
        load_raw_calibration(date_dir)


def test_calibration_file_errors(tmp_path):
    with pytest.raises(KittiFormatError, match=r"nowhere.*calibration folder not found"):
        load_raw_calibration(tmp_path / "nowhere")
    (tmp_path / "d").mkdir()
    with pytest.raises(KittiFormatError, match=r"calib_velo_to_cam.txt: calibration file not found"):
        load_raw_calibration(tmp_path / "d")
    bad = tmp_path / "bad.txt"
    bad.write_text("S_rect_02: 1 2\n\nthis line has no colon\n")
    with pytest.raises(KittiFormatError, match=r"bad.txt:3: expected 'key: values', got 'this line has no colon'"):
        read_calib_file(bad)
    bad.write_text("\n  \n")
    with pytest.raises(KittiFormatError, match=r"bad.txt: calibration file is empty"):
        read_calib_file(bad)
    bad.write_text("T: 1 2 3\nT: 1 2 3\n")
    with pytest.raises(KittiFormatError, match=r"bad.txt:2: key 'T' appears twice"):
        read_calib_file(bad)


# ---- velodyne and the depth map --------------------------------------------------------------------------


def test_velodyne_round_trip_and_truncation(tmp_path):
    points = np.random.default_rng(1).normal(size=(7, 4)).astype(np.float32)
    path = velodyne_path(tmp_path, "2011_09_26/2011_09_26_drive_0001_sync", 12)
    assert path.as_posix().endswith("2011_09_26_drive_0001_sync/velodyne_points/data/0000000012.bin")
    write_velodyne_points(path, points)
    np.testing.assert_array_equal(load_velodyne_points(path), points)
    path.write_bytes(path.read_bytes()[:-6])
    with pytest.raises(KittiFormatError, match=r"truncated: 106 bytes, expected a multiple of 16 \(4 float32"):
        load_velodyne_points(path)
    with pytest.raises(KittiFormatError, match=r"0000000013.bin: velodyne scan not found"):
        load_velodyne_points(path.with_name("0000000013.bin"))


def _velo_point(calib, u, v, z, cam=2):
    """The velodyne-frame point that camera ``cam`` sees at pixel coordinate (u, v) with z-depth z."""
    X_cam = z * np.linalg.solve(calib.K(cam), [u, v, 1.0])
    return (np.linalg.inv(calib.velo_to_rect_cam(cam)) @ np.r_[X_cam, 1.0])[:3]


def test_depth_map_pixel_convention_duplicates_and_dropped_points(date_dir, tmp_path):
    calib = load_raw_calibration(date_dir)
    a = _velo_point(calib, 100.2, 50.3, 10.0)   # -> column round(100.2) - 1 = 99, row 49
    b = _velo_point(calib, 100.4, 49.6, 20.0)   # same pixel, farther: must lose
    c = _velo_point(calib, 600.6, 200.45, 7.5)  # -> (600, 199)
    edge = _velo_point(calib, W - 1 + 0.3, 0.7, 12.0)  # round -> W-1, -1 -> W-2: kept; u = 0.4 -> -1: dropped
    gone = _velo_point(calib, 0.4, 100.0, 12.0)
    behind = -_velo_point(calib, 300.0, 100.0, 30.0)      # x < 0 (behind the LiDAR); mirrored it lands in view
    near_plane = _velo_point(calib, 300.0, 100.0, -0.1)   # x >= 0 but behind the camera plane: dropped too
    assert behind[0] < 0 and near_plane[0] >= 0
    points = np.c_[np.stack([b, a, c, edge, gone, behind, near_plane]), np.full(7, 0.5)].astype(np.float32)
    scan = tmp_path / "scan.bin"
    write_velodyne_points(scan, points)

    z_map = generate_depth_map(date_dir, scan, cam=2, vel_depth=False)
    assert z_map.shape == (375, 1242) and z_map.dtype == np.float32
    expected = {(49, 99): 10.0, (199, 600): 7.5, (0, W - 2): 12.0}
    assert {tuple(map(int, p)): float(z_map[p]) for p in zip(*np.nonzero(z_map))} == pytest.approx(expected, rel=1e-5)
    # vel_depth: the same pixels hold the velodyne x (forward distance) of the nearest point instead.
    x_map = generate_depth_map(date_dir, scan, cam=2, vel_depth=True)
    assert set(zip(*np.nonzero(x_map))) == set(expected)
    assert x_map[49, 99] == pytest.approx(a[0], rel=1e-6) and x_map[199, 600] == pytest.approx(c[0], rel=1e-6)
    # Order in the file does not matter: the nearest point wins.
    write_velodyne_points(scan, points[[1, 0, 2]])
    assert generate_depth_map(date_dir, scan, vel_depth=False)[49, 99] == pytest.approx(10.0, rel=1e-5)
    # Camera 3 projects the same point elsewhere (it sits 0.53 m to the right).
    assert generate_depth_map(date_dir, scan, cam=3, vel_depth=False)[49, 99] == 0


# ---- images and disparity --------------------------------------------------------------------------------


def test_read_image_rgb_order_and_errors(tmp_path):
    bgr = np.zeros((4, 6, 3), np.uint8)
    bgr[..., 2] = 255  # red in OpenCV's BGR order
    bgr[0, 0] = (0, 128, 0)
    cv2.imwrite(str(tmp_path / "red.png"), bgr)
    rgb = read_image(tmp_path / "red.png")
    assert rgb.shape == (4, 6, 3) and rgb.dtype == np.float32
    np.testing.assert_array_equal(rgb[1, 1], [1.0, 0.0, 0.0])
    assert rgb[0, 0, 1] == pytest.approx(128 / 255)
    data = (tmp_path / "red.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(KittiFormatError, match=r"cut.png: image is truncated"):
        read_image(tmp_path / "cut.png")
    cv2.imwrite(str(tmp_path / "a.jpg"), np.full((32, 32, 3), 90, np.uint8))
    data = (tmp_path / "a.jpg").read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[:-40])
    with pytest.raises(KittiFormatError, match=r"cut.jpg: image is truncated"):
        read_image(tmp_path / "cut.jpg")
    (tmp_path / "junk.png").write_bytes(b"not an image at all")
    with pytest.raises(KittiFormatError, match=r"junk.png: not a readable image"):
        read_image(tmp_path / "junk.png")
    with pytest.raises(KittiFormatError, match=r"missing.png: image not found"):
        read_image(tmp_path / "missing.png")


def test_raw_image_path_layout_and_jpg_fallback(tmp_path):
    folder = "2011_09_26/2011_09_26_drive_0002_sync"
    png = raw_image_path(tmp_path, folder, 69, cam=3)
    assert png == tmp_path / folder / "image_03" / "data" / "0000000069.png"
    png.parent.mkdir(parents=True)
    cv2.imwrite(str(png.with_suffix(".jpg")), np.zeros((4, 4, 3), np.uint8))
    assert raw_image_path(tmp_path, folder, 69, cam=3) == png.with_suffix(".jpg")
    cv2.imwrite(str(png), np.zeros((4, 4, 3), np.uint8))
    assert raw_image_path(tmp_path, folder, 69, cam=3) == png  # the PNG wins when both exist


def test_disparity_png(tmp_path):
    raw = np.array([[0, 256, 1000], [65535, 128, 0]], np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), raw)
    disparity = read_disparity_png(tmp_path / "d.png")
    assert disparity.dtype == np.float32
    np.testing.assert_array_equal(disparity, raw / 256.0)
    cv2.imwrite(str(tmp_path / "d8.png"), raw.astype(np.uint8))
    with pytest.raises(KittiFormatError, match=r"d8.png is 8-bit, expected a 16-bit PNG \(KITTI disparity = uint16/256\)"):
        read_disparity_png(tmp_path / "d8.png")
    cv2.imwrite(str(tmp_path / "d3.png"), np.zeros((2, 3, 3), np.uint16))
    with pytest.raises(KittiFormatError, match=r"d3.png has 3 channels, expected a single-channel 16-bit PNG"):
        read_disparity_png(tmp_path / "d3.png")


def test_stereo2015_layout_and_mapping(tmp_path):
    paths = stereo2015_paths(tmp_path, 7)
    assert paths.image_2 == tmp_path / "training" / "image_2" / "000007_10.png"
    assert paths.image_3 == tmp_path / "training" / "image_3" / "000007_10.png"
    assert paths.disp_noc_0 == tmp_path / "training" / "disp_noc_0" / "000007_10.png"
    assert paths.calib == tmp_path / "training" / "calib_cam_to_cam" / "000007.txt"
    mapping = tmp_path / "train_mapping.txt"
    mapping.write_text("2011_09_26 2011_09_26_drive_0009_sync 0000000384\n\n2011_09_28 2011_09_28_drive_0002_sync 0000000010\n\n")
    assert read_train_mapping(mapping) == [
        ("2011_09_26", "2011_09_26_drive_0009_sync", 384), None, ("2011_09_28", "2011_09_28_drive_0002_sync", 10), None
    ]
    mapping.write_text("2011_09_26 2011_09_26_drive_0009_sync\n")
    with pytest.raises(KittiFormatError, match=r"train_mapping.txt:1: bad mapping line"):
        read_train_mapping(mapping)


# ---- split files -----------------------------------------------------------------------------------------


def test_split_file(tmp_path):
    split = tmp_path / "test_files.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n2011_09_26/2011_09_26_drive_0002_sync 70 r\n"
                     "2011_09_29/2011_09_29_drive_0004_sync 0000000005\n")  # fmt: skip
    entries = read_split_file(split)
    assert entries == [SplitEntry("2011_09_26/2011_09_26_drive_0002_sync", 69, "l"),
                       SplitEntry("2011_09_26/2011_09_26_drive_0002_sync", 70, "r"),
                       SplitEntry("2011_09_29/2011_09_29_drive_0004_sync", 5, "l")]  # fmt: skip
    assert entries[1].cam == 3 and entries[2].date == "2011_09_29"
    split.write_text("2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n2011_09_26/x 12 left\n")
    with pytest.raises(KittiFormatError, match=r"test_files.txt:2: bad split line '2011_09_26/x 12 left'"):
        read_split_file(split)
    split.write_text("2011_09_26/x twelve l\n")
    with pytest.raises(KittiFormatError, match=r"test_files.txt:1: bad split line"):
        read_split_file(split)
    split.write_text("\n")
    with pytest.raises(KittiFormatError, match=r"test_files.txt: split file is empty"):
        read_split_file(split)
    with pytest.raises(KittiFormatError, match=r"nope.txt: split file not found"):
        read_split_file(tmp_path / "nope.txt")


# ---- odometry --------------------------------------------------------------------------------------------


def test_odometry_poses_and_calib(tmp_path):
    assert odometry_image_path(tmp_path, 9, 12) == tmp_path / "sequences" / "09" / "image_2" / "000012.png"
    assert odometry_image_path(tmp_path, "10", 3, cam=3) == tmp_path / "sequences" / "10" / "image_3" / "000003.png"
    poses = tmp_path / "09.txt"
    poses.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0.1 0 1 0 0.2 0 0 1 1.5\n")
    T = read_odometry_poses(poses)
    assert T.shape == (2, 4, 4)
    np.testing.assert_array_equal(T[1, :3, 3], [0.1, 0.2, 1.5])
    np.testing.assert_array_equal(T[:, 3], [[0, 0, 0, 1]] * 2)
    poses.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(KittiFormatError, match=r"09.txt:2: expected 12 numbers"):
        read_odometry_poses(poses)

    calib = tmp_path / "calib.txt"
    P = "7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 {} 0.000000000000e+00 7.188560000000e+02 " \
        "1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.0"
    tr = " ".join(["0"] * 11 + ["1"])
    lines = [f"P0: {P.format(0)}", f"P1: {P.format(-386.1448)}", f"P2: {P.format(45.38225)}",
             f"P3: {P.format(-337.2877)}", f"Tr: {tr}"]  # fmt: skip
    calib.write_text("\n".join(lines) + "\n")
    odo = read_odometry_calib(calib)
    assert odo.P[2].shape == (3, 4) and odo.Tr.shape == (4, 4)
    assert odo.baseline == pytest.approx((45.38225 + 337.2877) / 718.856)
    calib.write_text("\n".join(lines[:4] + ["Tr: 1 2 3"]) + "\n")
    with pytest.raises(KittiFormatError, match=r"calib.txt:5: key 'Tr' has 3 values, expected 12"):
        read_odometry_calib(calib)
    calib.write_text("\n".join(lines[:4]) + "\n")
    with pytest.raises(KittiFormatError, match=r"calib.txt: key 'Tr' is missing, expected 12 values"):
        read_odometry_calib(calib)
