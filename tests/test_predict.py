"""python -m selfsup_geo.predict: outputs per frame, depth = 1/(upsampled inverse depth + 1e-4) at the input's
size, point clouds that back-project with the given intrinsics, and clear errors for bad input."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf

from selfsup_geo.checkpoint import CheckpointError, load_module
from selfsup_geo.config import compose
from selfsup_geo.data import SyntheticStreetDataset
from selfsup_geo.predict import PredictError, load_intrinsics, point_cloud, predict
from selfsup_geo.visualize import write_ply

NET_HW = (64, 192)


@pytest.fixture(scope="module")
def checkpoint(tiny_checkpoint):
    return tiny_checkpoint


def street_images(n, height, width):
    """Rendered street scenes as uint8 RGB, (height, width, 3) each."""
    ds = SyntheticStreetDataset("test", n, height=height, width=width, seed=3, sensor_effects=False)
    return [np.round(ds[i]["image"].permute(1, 2, 0).numpy() * 255).astype(np.uint8) for i in range(n)]


def write_png(path, rgb):
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def run_predict(ckpt, input_path, output, *extra):
    overrides = [f"ckpt_path={ckpt}", f"input={input_path}", f"output={output}", "progress=false", *extra]
    return predict(compose(overrides, config_name="predict"))


def expected_depth(module, rgb):
    """The net's inverse depth at its size, upsampled bilinearly to the input's size, then 1/(inv + 1e-4)."""
    small = cv2.resize(rgb, (NET_HW[1], NET_HW[0]), interpolation=cv2.INTER_AREA)
    x = torch.from_numpy(small).permute(2, 0, 1)[None].float() / 255.0
    with torch.no_grad():
        inv = module(x)["inv_depth"]
    inv = F.interpolate(inv, size=rgb.shape[:2], mode="bilinear", align_corners=False)
    return (1.0 / (inv + 1e-4))[0, 0].numpy()


def read_ply(path):
    """Minimal PLY reader for x y z float + red green blue uchar vertices (binary little-endian or ASCII)."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    count = int(next(line.split()[2] for line in header if line.startswith("element vertex")))
    props = [line.split()[1:] for line in header if line.startswith("property")]
    assert props == [
        ["float", "x"],
        ["float", "y"],
        ["float", "z"],
        ["uchar", "red"],
        ["uchar", "green"],
        ["uchar", "blue"],
    ]
    if "format binary_little_endian 1.0" in header:
        rec = np.frombuffer(data[end:], np.dtype([("xyz", "<f4", 3), ("rgb", "u1", 3)]), count=count)
        assert len(data) - end == count * 15
        return rec["xyz"].astype(np.float64), rec["rgb"]
    assert "format ascii 1.0" in header
    rows = np.array([line.split() for line in data[end:].decode("ascii").splitlines()], np.float64)
    assert rows.shape == (count, 6)
    return rows[:, :3], rows[:, 3:].astype(np.uint8)


def test_folder_one_output_set_per_image_and_depth_is_upsampled_inverse_depth(checkpoint, tmp_path):
    folder = tmp_path / "images"
    folder.mkdir()
    images = {"a": street_images(1, 96, 320)[0], "b": street_images(2, 80, 250)[1]}
    for name, rgb in images.items():
        write_png(folder / f"{name}.png", rgb)
    (folder / "broken.png").write_bytes(b"\x89PNG truncated")
    (folder / "notes.txt").write_text("not an image, ignored")
    out = tmp_path / "out"
    report = run_predict(checkpoint, folder, out)

    module, _ = load_module(checkpoint)
    assert [f["name"] for f in report["frames"]] == ["a", "b"]
    assert len(report["skipped"]) == 1 and "broken.png" in report["skipped"][0]["reason"]
    assert json.loads((out / "predictions.json").read_text())["skipped"] == report["skipped"]
    for name, rgb in images.items():
        for suffix in ("_depth.npy", "_normals.npy", "_depth.png", "_normals.png"):
            assert (out / f"{name}{suffix}").is_file(), name + suffix
        depth = np.load(out / f"{name}_depth.npy")
        assert depth.dtype == np.float32 and depth.shape == rgb.shape[:2]
        np.testing.assert_allclose(depth, expected_depth(module, rgb), rtol=1e-5)
        normals = np.load(out / f"{name}_normals.npy")
        assert normals.shape == (*rgb.shape[:2], 3)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=-1), 1.0, atol=1e-5)
        png = cv2.imread(str(out / f"{name}_depth.png"))
        assert png.shape[0] == rgb.shape[0] and png.shape[1] > rgb.shape[1]  # the colour bar is appended
    assert not (out / "broken_depth.npy").exists()


def test_video_frames_are_named_by_index_and_predicted(checkpoint, tmp_path):
    frames = street_images(3, 96, 320)
    video = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (320, 96))
    assert writer.isOpened()
    for rgb in frames:
        writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    writer.release()
    out = tmp_path / "out"
    report = run_predict(checkpoint, video, out, "save.normals_png=false")

    names = [f"{i:06d}" for i in range(len(frames))]
    assert [f["name"] for f in report["frames"]] == names
    assert sorted(p.name for p in out.glob("*_depth.npy")) == [n + "_depth.npy" for n in names]
    assert not list(out.glob("*_normals.png"))
    capture = cv2.VideoCapture(str(video))  # what the decoder gives is what the net saw
    decoded = []
    while True:
        ok, bgr = capture.read()
        if not ok:
            break
        decoded.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    module, _ = load_module(checkpoint)
    np.testing.assert_allclose(
        np.load(out / "000002_depth.npy"), expected_depth(module, decoded[2]), rtol=1e-5
    )


@pytest.mark.parametrize("binary", [True, False])
def test_point_cloud_back_projects_depth_with_the_given_intrinsics(checkpoint, tmp_path, binary):
    rgb = street_images(1, 90, 300)[0]
    write_png(tmp_path / "frame.png", rgb)
    fx, fy, cx, cy = 250.0, 240.0, 151.5, 40.25
    out = tmp_path / "out"
    report = run_predict(
        checkpoint,
        tmp_path / "frame.png",
        out,
        "save.ply=true",
        "ply.max_depth=null",
        f"ply.binary={str(binary).lower()}",
        f"intrinsics=[{fx},{fy},{cx},{cy}]",
    )

    depth = np.load(out / "frame_depth.npy").astype(np.float64)
    points, colors = read_ply(out / "frame.ply")
    assert len(points) == depth.size
    v, u = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
    expected = np.stack([(u - cx) / fx * depth, (v - cy) / fy * depth, depth], axis=-1).reshape(-1, 3)
    np.testing.assert_allclose(points, expected, rtol=1e-4 if not binary else 1e-6, atol=1e-6)
    np.testing.assert_array_equal(colors, rgb.reshape(-1, 3))
    frame = report["frames"][0]
    assert frame["K"] == [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    # Half-pixel-correct resizing: c' + 1/2 = s (c + 1/2), f' = s f.
    sx, sy = NET_HW[1] / 300, NET_HW[0] / 90
    np.testing.assert_allclose(
        np.array(frame["K_net"]),
        [[fx * sx, 0, (cx + 0.5) * sx - 0.5], [0, fy * sy, (cy + 0.5) * sy - 0.5], [0, 0, 1]],
    )


def test_point_cloud_drops_far_points_and_subsamples(tmp_path):
    depth = np.array([[1.0, 2.0, 100.0], [3.0, 200.0, 4.0]], np.float32)
    K = np.array([[2.0, 0.0, 1.0], [0.0, 2.0, 0.5], [0.0, 0.0, 1.0]])
    rgb = np.arange(18, dtype=np.uint8).reshape(2, 3, 3)
    points, colors = point_cloud(depth, K, rgb, max_depth=80.0)
    np.testing.assert_allclose(points[:, 2], [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(colors, rgb[depth <= 80])
    # Pixel (u=2, v=1) at depth 4: x = (2 - 1) / 2 * 4, y = (1 - 0.5) / 2 * 4.
    np.testing.assert_allclose(points[-1], [2.0, 1.0, 4.0])
    points, _ = point_cloud(depth, K, rgb, max_depth=None, stride=2)
    np.testing.assert_allclose(points[:, 2], [1.0, 100.0])
    write_ply(tmp_path / "x.ply", points, colors[:2], binary=False)
    np.testing.assert_allclose(read_ply(tmp_path / "x.ply")[0], points, rtol=1e-5)


def test_intrinsics_from_text_file_kitti_calib_and_command_line(tmp_path):
    K = np.array([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])
    np.savetxt(tmp_path / "K.txt", K)
    np.testing.assert_allclose(load_intrinsics(str(tmp_path / "K.txt")), K)
    P2 = np.hstack([K, [[44.85728], [0.2163791], [0.002745884]]])
    (tmp_path / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\nS_rect_02: 1.242000e+03 3.750000e+02\n"
        f"P_rect_02: {' '.join(f'{x:.6e}' for x in P2.ravel())}\n"
    )
    np.testing.assert_allclose(load_intrinsics(str(tmp_path / "calib_cam_to_cam.txt")), K, rtol=1e-6)
    (tmp_path / "calib.txt").write_text(f"P2: {' '.join(str(x) for x in P2.ravel())}\n")
    np.testing.assert_allclose(load_intrinsics(str(tmp_path / "calib.txt")), K)
    np.testing.assert_allclose(load_intrinsics([721.5377, 721.5377, 609.5593, 172.854]), K)
    assert load_intrinsics(None) is None


def test_bad_intrinsics_are_refused_with_what_was_expected(tmp_path):
    np.savetxt(tmp_path / "K23.txt", np.ones((2, 3)))
    with pytest.raises(PredictError, match=r"K23\.txt.*expected a 3x3 matrix \(9 numbers\), got 6"):
        load_intrinsics(str(tmp_path / "K23.txt"))
    with pytest.raises(PredictError, match=r"expected \[fx, fy, cx, cy\] \(4 numbers"):
        load_intrinsics([700.0, 700.0, 600.0])
    (tmp_path / "calib.txt").write_text("P_rect_02: 1 2 3 4 5 6\n")
    with pytest.raises(PredictError, match="P_rect_02 has 6 values, expected 12"):
        load_intrinsics(str(tmp_path / "calib.txt"))
    (tmp_path / "other.txt").write_text("R_rect_00: 1 0 0 0 1 0 0 0 1\n")
    with pytest.raises(PredictError, match=r"no P_rect_02 .* or P2 .*it has: R_rect_00"):
        load_intrinsics(str(tmp_path / "other.txt"))
    with pytest.raises(PredictError, match="not a camera matrix"):
        load_intrinsics([-5.0, 700.0, 600.0, 180.0])
    with pytest.raises(PredictError, match="no such file"):
        load_intrinsics(str(tmp_path / "missing.txt"))


def test_bad_inputs_give_clear_errors(checkpoint, tmp_path):
    with pytest.raises(PredictError, match="mandatory value.* not set: ckpt_path"):
        predict(compose([f"input={tmp_path}", f"output={tmp_path}"], config_name="predict"))
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"definitely not a png")
    with pytest.raises(PredictError, match=r"cannot read image .*bad\.png"):
        run_predict(checkpoint, bad, tmp_path / "o1")
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.txt").write_text("no pictures here")
    with pytest.raises(PredictError, match=r"empty.*has no images \(looked for \*\.png"):
        run_predict(checkpoint, empty, tmp_path / "o2")
    with pytest.raises(PredictError, match=r"nowhere.*no such file or folder"):
        run_predict(checkpoint, tmp_path / "nowhere", tmp_path / "o3")
    with pytest.raises(PredictError, match=r"K\.txt.*expected a 3x3 matrix"):
        np.savetxt(tmp_path / "K.txt", np.eye(4))
        write_png(tmp_path / "ok.png", street_images(1, 64, 192)[0])
        run_predict(checkpoint, tmp_path / "ok.png", tmp_path / "o4", f"intrinsics={tmp_path / 'K.txt'}")
    only_bad = tmp_path / "only_bad"
    only_bad.mkdir()
    (only_bad / "x.jpg").write_bytes(b"nope")
    with pytest.raises(PredictError, match=r"no frame .* could be read.*x\.jpg"):
        run_predict(checkpoint, only_bad, tmp_path / "o5")


def test_checkpoint_of_another_architecture_exits_with_the_message(checkpoint, tmp_path):
    state = torch.load(checkpoint, map_location="cpu", weights_only=False)
    paper = compose(["model=paper"])

    state["selfsup_geo_config"]["model"] = OmegaConf.to_container(paper.model, resolve=True)
    other = tmp_path / "other.ckpt"
    torch.save(state, other)
    write_png(tmp_path / "ok.png", street_images(1, 64, 192)[0])
    with pytest.raises(CheckpointError, match="another architecture"):
        run_predict(other, tmp_path / "ok.png", tmp_path / "o")
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "selfsup_geo.predict",
            f"ckpt_path={other}",
            f"input={tmp_path / 'ok.png'}",
            f"output={tmp_path / 'o'}",
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode != 0
    assert "another architecture" in result.stderr and "other.ckpt" in result.stderr
    assert "Traceback" not in result.stderr + result.stdout
