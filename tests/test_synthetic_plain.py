"""Textureless surfaces (``plain_share``): a share of the world's surfaces in one flat colour, the same surfaces in
every view and stretch, a larger share only adding to them, the option off giving the textured world bit for bit."""

from pathlib import Path

import numpy as np
from hydra.utils import instantiate
from omegaconf import OmegaConf

from selfsup_geo.data import SyntheticStreetDataset, SyntheticWorld, kitti_intrinsics
from selfsup_geo.data.synthetic.raycast import BOX, PLANE
from selfsup_geo.data.synthetic.render import render
from selfsup_geo.data.synthetic.scene import PLAIN
from selfsup_geo.eval.regions import texture_magnitude

ROOT = Path(__file__).resolve().parents[1]
H, W = 64, 208
K = kitti_intrinsics(H, W)
KEY = (0, 0, 3)


def test_a_plain_surface_is_one_colour_per_face():
    """Lit by a sun and a sky that depend on the normal only, a plain plane is one colour and a plain box one
    colour per face; the textured world's surfaces are not."""
    for share, expect_flat in ((1.0, True), (0.0, False)):
        world = SyntheticWorld(key=KEY, plain_share=share)
        view = world.render(world.camera_pose(0), K, H, W)
        kind = world.primitives.kind[np.maximum(view.surface, 0) // 8]
        spreads = []
        for sid in np.unique(view.surface[(view.surface >= 0) & ((kind == PLANE) | (kind == BOX))]):
            pixels = view.image[view.surface == sid]
            if len(pixels) >= 20:
                spreads.append(float(pixels.std(axis=0).max()))
        assert len(spreads) >= 5
        if expect_flat:
            assert max(spreads) < 1e-4  # float32 normals: far below one grey level (0.004)
        else:
            assert np.median(spreads) > 0.01


def test_the_plain_surfaces_are_a_share_of_them_and_grow_with_it():
    worlds = {s: SyntheticWorld(key=KEY, plain_share=s) for s in (0.0, 0.3, 0.6, 1.0)}
    plain = {s: w.primitives.material == PLAIN for s, w in worlds.items()}
    assert not plain[0.0].any() and plain[1.0].all()
    assert np.all(plain[0.3] <= plain[0.6])  # a larger share only adds surfaces
    for s in (0.3, 0.6):
        assert abs(plain[s].mean() - s) < 0.15, (s, plain[s].mean())
    for field in ("kind", "center", "half", "yaw", "params"):  # the geometry and the colours stay
        assert np.array_equal(getattr(worlds[0.6].primitives, field), getattr(worlds[0.0].primitives, field))


def test_the_same_surface_is_plain_in_every_stretch_and_with_traffic():
    """A primitive's draw depends on its own parameters only: the stretches of one street, and a world with moving
    cars, agree on which of their shared surfaces are plain."""
    a = SyntheticWorld(key=KEY, z_range=(0.0, 60.0), plain_share=0.5)
    b = SyntheticWorld(key=KEY, z_range=(20.0, 90.0), plain_share=0.5)
    seeds_a = dict(zip(a.primitives.params[:, 6].tolist(), a.primitives.material.tolist()))
    shared = [(seed, m) for seed, m in zip(b.primitives.params[:, 6].tolist(), b.primitives.material.tolist())
              if seed in seeds_a]
    assert len(shared) > 10 and all(seeds_a[seed] == m for seed, m in shared)
    moving = SyntheticWorld.for_frames(KEY, [0, -1], moving_cars=1.0, plain_share=0.5)
    for frame in (0, -1):  # moved cars keep their paint
        assert np.array_equal(moving.at(frame).primitives.material, moving.primitives.material)


def test_render_matches_the_reference_pipeline_with_plain_surfaces():
    world = SyntheticWorld(key=KEY, plain_share=0.5)
    pose = world.camera_pose(0)
    fast = world.render(pose, K, H, W)
    reference = render(world.primitives, world.layout.sun, world.layout.ambient, pose, K, H, W)
    for name, a, b in zip(fast._fields, fast, reference):
        assert a.dtype == b.dtype and np.array_equal(a, b), name


def test_dataset_option_more_low_texture_and_its_own_cache_key(tmp_path):
    textured = SyntheticStreetDataset("test", 6, H, W)
    # 0 is the textured world, its cache entries included
    assert SyntheticStreetDataset("test", 6, H, W, plain_share=0.0).cache_key == textured.cache_key
    plain = SyntheticStreetDataset("test", 6, H, W, plain_share=0.5, cache_dir=tmp_path)
    assert plain.cache_key != textured.cache_key

    def low_texture_share(ds):
        low = valid = 0
        for i in range(len(ds)):
            s = ds[i]
            v = s["depth_gt"][0] > 0
            low += ((texture_magnitude(s["image"][None])[0, 0] < 0.01) & v).sum().item()
            valid += v.sum().item()
        return low / valid

    assert low_texture_share(plain) > low_texture_share(textured) + 0.05
    for key in ("depth_gt", "normals_gt", "pose_gt"):  # the geometry is the textured world's
        assert np.array_equal(plain[2][key].numpy(), textured[2][key].numpy()), key
    again = SyntheticStreetDataset("test", 6, H, W, plain_share=0.5, cache_dir=tmp_path)
    assert np.array_equal(again[2]["image"].numpy(), plain[2]["image"].numpy())  # read back from the cache


def test_config_and_datamodule():
    cfg = OmegaConf.load(ROOT / "conf" / "data" / "synthetic.yaml")
    assert cfg.plain_share == 0.0  # the textured world by default
    dm = instantiate(cfg, num_workers=0, height=H, width=W, num_train=2, num_val=1, num_test=1, plain_share=0.4,
                     cache_dir=None)  # fmt: skip
    assert dm.train_set.plain_share == dm.val_set.plain_share == dm.test_set.plain_share == 0.4
