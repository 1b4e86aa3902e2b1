"""Moving cars in the synthetic street (``moving_cars``): the static part warps with the ego pose, the moving part
only with the scene flow, ``moving_mask`` says which is which, and with the option off nothing changes.

Geometry is checked exactly by ray casting the world at t-1 (``SyntheticWorld.at(t-1).intersect``) towards where a
pixel's surface point should be at t-1: the hit lies exactly there (ray parameter 1) if the point is on a surface
and visible, before it if the point is occluded, and beyond it ("through") if nothing is there at t-1.
"""

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from selfsup_geo.data import SyntheticDataModule, SyntheticStreetDataset, SyntheticWorld
from selfsup_geo.data.synthetic.traffic import DRIVE, FOLLOW, FRAME_RATE

H, W = 32, 104
N = 6
TOL = 1e-4  # of the ray parameter (relative distance): float32 depth is good to ~1e-6 here
ROOT = Path(__file__).resolve().parents[1]


def assert_same(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k, x in a.items():
        assert x.dtype == b[k].dtype and x.shape == b[k].shape, k
        assert torch.equal(x, b[k]), k


def moving(n=N, **kwargs):
    return SyntheticStreetDataset("train", n, H, W, **{"sensor_effects": False, "moving_cars": 1.0, **kwargs})


@pytest.fixture(scope="module")
def data():
    """Per sample: (sample, world, frames, X_t (H,W,3) camera-t points from depth_gt, valid (H,W))."""
    ds = moving()
    out = []
    v, u = np.mgrid[0:H, 0:W]
    for i in range(N):
        s = ds[i]
        K = s["K"].numpy().astype(np.float64)
        z = s["depth_gt"][0].numpy().astype(np.float64)
        X = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1)
        out.append((s, ds.world(i), ds.frames(i), X, z > 0))
    return out


def _apply(T: np.ndarray, X: np.ndarray) -> np.ndarray:
    return X @ T[:3, :3].T + T[:3, 3]


def ray_parameter(world: SyntheticWorld, frame: int, X_prev: np.ndarray) -> np.ndarray:
    """Ray parameter of the first hit in the world at ``frame`` along the ray from the left camera at ``frame`` to
    the points X_prev (N,3) in that camera's frame: 1 where X_prev is on a visible surface."""
    T = world.camera_pose(frame)
    R, t = T[:3, :3], T[:3, 3]
    centre = -R.T @ t
    return world.at(frame).intersect(centre, (X_prev - t) @ R - centre).t


def _heading(world_to_cam: np.ndarray) -> float:
    """Heading of a camera about world y: the angle of its optical axis (in the world) from +z towards +x."""
    axis = world_to_cam[2, :3]  # camera z in world coordinates (a row of the world-to-camera rotation)
    return float(np.arctan2(axis[0], axis[2]))


def _flow(s) -> np.ndarray:
    return s["scene_flow"].numpy().transpose(1, 2, 0).astype(np.float64)


def test_sample_keys_and_types(data):
    s = data[0][0]
    assert s["moving_mask"].shape == (1, H, W) and s["moving_mask"].dtype == torch.bool
    assert s["moving_id"].shape == (1, H, W) and s["moving_id"].dtype == torch.int64
    assert s["scene_flow"].shape == (3, H, W) and s["scene_flow"].dtype == torch.float32
    assert sum(bool(d[0]["moving_mask"].any()) for d in data) == N  # p = 1: a lead car in every street


def test_static_part_warps_with_the_ego_pose(data):
    """(a) Static pixels of a moving scene, back-projected at t and moved by pose_gt (T_t_to_prev), lie on the
    t-1 geometry: exactly there where visible, otherwise occluded, (almost) never in empty space."""
    agree, through, total = 0, 0, 0
    for s, world, frames, X, valid in data:
        static = valid & ~s["moving_mask"][0].numpy()
        assert np.all(_flow(s)[static] == 0)
        t = ray_parameter(world, frames[1], _apply(s["pose_gt"].numpy().astype(np.float64), X[static]))
        agree += np.sum(np.abs(t - 1) < TOL)
        through += np.sum(t > 1 + 1e-3)  # grazing silhouettes of thin poles (float32 vs float64 rays) only
        total += static.sum()
    assert agree / total > 0.93, agree / total  # the rest is occluded at t-1 (disocclusions)
    assert through / total < 1e-3, through / total


def test_moving_part_warps_only_with_the_scene_flow(data):
    """(b) Moving pixels: X_t - flow moved by pose_gt lies exactly on the t-1 geometry; X_t moved by pose_gt alone
    mostly does not (the car has moved: its front and back faces are elsewhere)."""
    flow_agree, flow_through, ego_agree, total = 0, 0, 0, 0
    for s, world, frames, X, valid in data:
        mask = s["moving_mask"][0].numpy()
        assert np.all(valid[mask])  # a car is never sky
        T = s["pose_gt"].numpy().astype(np.float64)
        t = ray_parameter(world, frames[1], _apply(T, X[mask] - _flow(s)[mask]))
        flow_agree += np.sum(np.abs(t - 1) < TOL)
        flow_through += np.sum(t > 1 + TOL)
        ego_agree += np.sum(np.abs(ray_parameter(world, frames[1], _apply(T, X[mask])) - 1) < TOL)
        total += mask.sum()
    assert total > 200, total
    assert flow_agree / total > 0.97 and flow_through == 0, (flow_agree / total, flow_through)
    assert ego_agree / total < 0.2, ego_agree / total  # only side and top faces, sliding along themselves


def test_moving_mask_is_exactly_where_the_flow_is_nonzero(data):
    """(c) moving_mask == (scene_flow != 0) == (moving_id > 0). Driving cars: |flow| = |speed| / 10 Hz along the
    street, one value per car. Cars moving with the camera: flow != 0 (they move in the world: the ego
    translation), yet they stand still in the camera frame: flow = X_t - T_prev_to_t X_t up to pitch and roll."""
    kinds_seen = set()
    for s, world, frames, X, valid in data:
        mask, ids, flow = s["moving_mask"][0].numpy(), s["moving_id"][0].numpy(), _flow(s)
        assert np.array_equal(mask, np.any(flow != 0, -1)) and np.array_equal(mask, ids > 0)
        traffic = world.traffic
        R_t = world.camera_pose(frames[0])[:3, :3]
        T_prev_to_t = np.linalg.inv(s["pose_gt"].numpy().astype(np.float64))
        for k in np.unique(ids[ids > 0]):
            car = ids == k
            kind, speed = traffic.kind[k - 1], traffic.speed[k - 1]
            kinds_seen.add(int(kind))
            if kind == DRIVE:
                expected = R_t @ np.array([0.0, 0.0, speed / FRAME_RATE])  # world +z in camera t
                np.testing.assert_allclose(flow[car], np.broadcast_to(expected, flow[car].shape), atol=1e-6)
                assert abs(speed) >= 2.0
            else:
                assert kind == FOLLOW
                # Exactly: the car turns with the camera's heading about the camera centre and moves with it, so
                # its point at t-1 in camera t-1 is W_prev R_y(h_prev - h_t) W_t^T X_t (W: world-to-camera rotation).
                W_t, W_prev = R_t, world.camera_pose(frames[1])[:3, :3]
                dh = _heading(W_prev) - _heading(W_t)
                R_y = np.array([[np.cos(dh), 0, np.sin(dh)], [0, 1, 0], [-np.sin(dh), 0, np.cos(dh)]])
                expected = X[car] @ (W_prev @ R_y @ W_t.T).T
                got = _apply(s["pose_gt"].numpy().astype(np.float64), X[car] - flow[car])
                np.testing.assert_allclose(got, expected, atol=1e-4, rtol=0)
                ego = X[car] - _apply(T_prev_to_t, X[car])  # the flow of a point fixed in the camera frame
                err = np.linalg.norm(flow[car] - ego, axis=1) / X[car][:, 2]
                assert err.max() < 5e-3, err.max()
                assert np.linalg.norm(flow[car], axis=1).min() > 0.3  # the ego moves 0.5-1.5 m per frame
                # ... so in the image it stays put: T_t_to_prev (X_t - flow) projects to the same pixel.
                K = s["K"].numpy().astype(np.float64)
                X_prev = _apply(s["pose_gt"].numpy().astype(np.float64), X[car] - flow[car]) @ K.T
                v, u = np.nonzero(car)
                shift = np.hypot(X_prev[:, 0] / X_prev[:, 2] - u, X_prev[:, 1] / X_prev[:, 2] - v)
                assert shift.max() < 0.5, shift.max()
    assert kinds_seen == {DRIVE, FOLLOW}


def test_every_view_has_the_cars_of_its_time(data):
    """The right image at t is rendered with the cars at t, the images at t-1 with the cars at t-1."""
    ds = moving(2)
    for i in range(2):
        s, world, (t, t_prev) = ds[i], ds.world(i), ds.frames(i)
        T_stereo = s["T_stereo"].numpy().astype(np.float64)
        K = ds.K  # float64, as the dataset renders with
        prev = world.at(t_prev).render(world.camera_pose(t_prev), K, H, W)
        assert np.array_equal(s["depth_gt_prev"][0].numpy(), prev.depth)
        for key, frame, T in (("image_stereo", t, T_stereo @ world.camera_pose(t)),
                              ("image_prev", t_prev, world.camera_pose(t_prev))):  # fmt: skip
            ours = world.at(frame).render(T, K, H, W).image
            other = world.at(t_prev if frame == t else t).render(T, K, H, W).image
            image = s[key].numpy().transpose(1, 2, 0)
            assert np.array_equal(image, np.rint(ours * 255).astype(np.float32) / 255)  # 8-bit, bit for bit
            assert np.abs(image - other).max() > 0.1, key


def test_drives_agree_across_samples():
    """frames_per_scene > 1: sample i+1's t-1 is sample i's t, moving cars included."""
    ds = moving(3, frames_per_scene=3)
    for i in range(2):
        a, b = ds[i], ds[i + 1]
        for now, prev in (
            ("image", "image_prev"),
            ("image_stereo", "image_prev_stereo"),
            ("depth_gt", "depth_gt_prev"),
        ):
            assert torch.equal(a[now], b[prev]), now


def test_option_off_is_the_static_world():
    """(d) moving_cars = 0 (the default) gives the samples of the static world, bit for bit, and no new keys; with
    the option on the static world stays as it was (traffic is appended; standing cars are where they stood)."""
    plain = SyntheticStreetDataset("val", 2, H, W)
    zero = SyntheticStreetDataset("val", 2, H, W, moving_cars=0.0)
    assert plain.cache_key == zero.cache_key
    for i in range(2):
        a, b = plain[i], zero[i]
        assert_same(a, b)
        assert not {"moving_mask", "moving_id", "scene_flow"} & set(a)
        world = plain.world(i)
        assert world.traffic is None and world.at(plain.frames(i)[1]) is world
        direct = world.render(world.camera_pose(plain.frames(i)[0]), plain.K, H, W)
        assert np.array_equal(a["depth_gt"][0].numpy(), direct.depth)
        assert np.array_equal(a["normals_gt"].numpy(), direct.normals.transpose(2, 0, 1))
        static, traffic = (
            world.primitives,
            SyntheticWorld.for_frames(plain.scene_key(i), plain.frames(i), 1.0),
        )
        n = len(static)
        assert len(traffic.primitives) > n
        for field in ("kind", "center", "half", "yaw", "material", "params"):
            assert np.array_equal(getattr(traffic.primitives, field)[:n], getattr(static, field)), field


def test_cache_keys_on_the_option_and_stores_the_new_arrays(tmp_path):
    """(d) A moving sample is never served from a static entry or vice versa; cached moving samples are the fresh
    ones bit for bit, mask and ids included."""
    static = SyntheticStreetDataset("train", 2, H, W, cache_dir=tmp_path)
    half = SyntheticStreetDataset("train", 2, H, W, cache_dir=tmp_path, moving_cars=0.5)
    full = SyntheticStreetDataset("train", 2, H, W, cache_dir=tmp_path, moving_cars=1.0)
    assert len({static.cache.directory, half.cache.directory, full.cache.directory}) == 3
    fresh = SyntheticStreetDataset("train", 2, H, W, moving_cars=1.0, augment=True)
    for i in range(2):
        expected_static = SyntheticStreetDataset("train", 2, H, W)[i]
        assert_same(static[i], expected_static)  # fills the static entry first
        cached = SyntheticStreetDataset("train", 2, H, W, cache_dir=tmp_path, moving_cars=1.0, augment=True)
        assert_same(cached[i], fresh[i])  # miss: rendered (not read from the static entry) and stored
        assert_same(cached[i], fresh[i])  # hit
        assert "scene_flow" in full.cache.load(i) and "scene_flow" not in static.cache.load(i)
        assert_same(static[i], expected_static)


def test_config_and_datamodule():
    cfg = OmegaConf.load(ROOT / "conf" / "data" / "synthetic.yaml")
    assert cfg.moving_cars == 0.0  # off by default
    dm = instantiate(cfg, num_workers=0, height=H, width=W, num_train=2, num_val=1, num_test=1, moving_cars=0.5,
                     cache_dir=None)  # fmt: skip
    assert dm.train_set.moving_cars == dm.val_set.moving_cars == dm.test_set.moving_cars == 0.5
    batch = next(iter(SyntheticDataModule(height=H, width=W, batch_size=2, num_workers=0, num_train=2,
                                          moving_cars=1.0).train_dataloader()))  # fmt: skip
    assert batch["moving_mask"].shape == (2, 1, H, W) and batch["moving_mask"].dtype == torch.bool
    assert batch["scene_flow"].shape == (2, 3, H, W)
