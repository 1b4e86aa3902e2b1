"""SyntheticWorld: rendering conventions, arbitrary-ray queries, endless streets, scene variety."""

import math

import numpy as np
import pytest

from selfsup_geo import kernels
from selfsup_geo.data import SyntheticWorld, kitti_intrinsics
from selfsup_geo.data.synthetic import CAMERA_HEIGHT
from selfsup_geo.data.synthetic.raycast import BOX, CYLINDER
from selfsup_geo.data.synthetic.scene import FACADE

H, W = 64, 208
K = kitti_intrinsics(H, W)


@pytest.fixture(scope="module")
def world():
    return SyntheticWorld(key=(0, 0, 3))


@pytest.fixture(scope="module")
def view(world):
    return world.render(world.camera_pose(0), K, H, W)


def test_kitti_intrinsics():
    np.testing.assert_allclose(
        kitti_intrinsics(128, 416), [[0.58 * 416, 0, 208], [0, 1.92 * 128, 64], [0, 0, 1]]
    )


def test_render_shapes_and_sky(view):
    image, depth, normals, surface = view
    assert image.shape == (H, W, 3) and image.dtype == np.float32
    assert depth.shape == (H, W) and depth.dtype == np.float32
    assert normals.shape == (H, W, 3) and normals.dtype == np.float32
    assert surface.shape == (H, W)
    assert 0.0 <= image.min() and image.max() <= 1.0
    sky = depth == 0
    assert 0.01 < sky.mean() < 0.5  # some sky, mostly scene
    assert np.all(normals[sky] == 0) and np.all(surface[sky] == -1) and np.all(surface[~sky] >= 0)
    assert np.all(depth[~sky] > 0)


def test_normals_unit_and_facing_the_camera(view):
    _, depth, normals, _ = view
    valid = depth > 0
    np.testing.assert_allclose(np.linalg.norm(normals[valid], axis=-1), 1.0, atol=1e-5)
    v, u = np.mgrid[0:H, 0:W]
    X = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((H, W))], -1) * depth[..., None]
    assert np.all(np.einsum("hwc,hwc->hw", normals, X)[valid] < 0)


def test_road_below_the_camera(world, view):
    """The bottom-centre pixel sees the road: normal points up (-y) and depth matches the camera height."""
    _, depth, normals, _ = view
    v, u = H - 1, W // 2
    assert np.degrees(np.arccos(-normals[v, u, 1])) < 3.0  # up to the small pitch / roll of the drive
    height = depth[v, u] * (v - K[1, 2]) / K[1, 1] / -normals[v, u, 1]
    assert height == pytest.approx(CAMERA_HEIGHT, rel=0.05)


def test_intersect_matches_render(world, view):
    """Rays through pixel centres hit what the renderer saw: t = z-depth for camera-z unit directions."""
    _, depth, normals, surface = view
    T = world.camera_pose(0)
    R_c2w, origin = T[:3, :3].T, -T[:3, :3].T @ T[:3, 3]
    v, u = np.mgrid[0:H:3, 0:W:3]
    cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], -1).reshape(-1, 3)
    hits = world.intersect(np.broadcast_to(origin, cam.shape), cam @ R_c2w.T)
    d, n, s = depth[v, u].ravel(), normals[v, u].reshape(-1, 3), surface[v, u].ravel()
    same = s == hits.surface
    assert same.mean() > 0.99  # float32 vs float64 may flip a pixel on a silhouette
    sky = s == -1
    assert np.all(np.isinf(hits.t[sky & same]))
    np.testing.assert_allclose(hits.t[same & ~sky], d[same & ~sky], rtol=1e-3)
    # Curved surfaces take their normal from the (float32 in images) hit point: a little looser there.
    np.testing.assert_allclose(hits.normal[same & ~sky] @ R_c2w, n[same & ~sky], atol=1e-2)


def test_intersect_arbitrary_rays(world):
    """A LiDAR-like ring from above the camera: horizontal rays hit something or escape, never behind."""
    origin = -world.camera_pose(0)[:3, :3].T @ world.camera_pose(0)[:3, 3] + [0.0, -0.3, 0.0]
    az = np.linspace(0, 2 * math.pi, 360, endpoint=False)
    dirs = np.stack([np.sin(az), np.full_like(az, 0.1), np.cos(az)], 1)  # slightly downwards, unit-ish
    hits = world.intersect(origin[None].repeat(len(az), 0), dirs)
    hit = np.isfinite(hits.t)
    assert hit.mean() > 0.9 and np.all(hits.t[hit] > 0)
    np.testing.assert_allclose(np.linalg.norm(hits.normal[hit], axis=1), 1.0, atol=1e-6)
    assert np.all(np.einsum("ni,ni->n", hits.normal[hit], dirs[hit]) < 0)
    assert np.all(hits.normal[~hit] == 0) and np.all(hits.surface[~hit] == -1)
    with pytest.raises(ValueError, match="dirs"):
        world.intersect(origin, dirs[:, :2])


def test_streets_are_endless():
    """Stretches of one street generated separately agree where they overlap (block-wise generation)."""
    a = SyntheticWorld(key=(5,), z_range=(0.0, 200.0))
    b = SyntheticWorld(key=(5,), z_range=(40.0, 260.0))
    T = a.camera_pose(0).copy()
    T[2, 3] -= 60.0  # a camera at z = 60 (+ start) looking down the street
    ra, rb = a.render(T, K, H, W), b.render(T, K, H, W)
    near = (ra.depth > 0) & (ra.depth < 100) & (rb.depth > 0) & (rb.depth < 100)
    assert near.mean() > 0.5
    np.testing.assert_array_equal(ra.image[near], rb.image[near])
    np.testing.assert_array_equal(ra.depth[near], rb.depth[near])


def test_facades_are_slanted():
    """Facade yaws vary: many are neither parallel nor perpendicular to the street."""
    yaws = []
    for k in range(5):
        p = SyntheticWorld(key=(0, 0, k)).primitives
        yaws.append(np.degrees(np.abs(p.yaw[(p.material == FACADE) & (p.kind == BOX)])))
    yaws = np.concatenate(yaws)
    assert len(yaws) > 50
    assert np.mean(yaws > 10.0) > 0.3 and yaws.max() > 30.0


def test_is_planar(world, view):
    planar = world.is_planar(view.surface)
    assert not planar[view.depth == 0].any()
    assert 0.8 < planar[view.depth > 0].mean() < 1.0  # trees and poles are curved


def test_bad_arguments():
    with pytest.raises(ValueError, match="key"):
        SyntheticWorld(key=(-1,))
    with pytest.raises(ValueError, match="z_range"):
        SyntheticWorld(key=0, z_range=(10.0, 5.0))


def test_render_matches_the_reference_pipeline(world):
    """``SyntheticWorld.render`` (hits sorted by shader, one noise batch per view) gives bit for bit what the
    straightforward pipeline of ``render.render`` gives (per-material shaders, noise evaluated call by call)."""
    from selfsup_geo.data.synthetic import BASELINE
    from selfsup_geo.data.synthetic.render import render

    left_to_right = np.eye(4)
    left_to_right[0, 3] = -BASELINE
    for T in (world.camera_pose(0), world.camera_pose(-1)):
        for pose in (T, left_to_right @ T):
            fast = world.render(pose, K, H, W)
            reference = render(world.primitives, world.layout.sun, world.layout.ambient, pose, K, H, W)
            for name, a, b in zip(fast._fields, fast, reference):
                assert a.dtype == b.dtype and np.array_equal(a, b), name


def test_occlusion_culling_is_exact(world, monkeypatch):
    """Skipping the pixels where a primitive's bounding box is behind the depth buffer changes no hit."""
    from selfsup_geo.data.synthetic import raycast

    T = world.camera_pose(0)
    culled = raycast.cast_image(world.primitives, T, K, H, W)
    monkeypatch.setattr(raycast, "_CULL_MARGIN", 0.0)  # every pixel kept
    full = raycast.cast_image(world.primitives, T, K, H, W)
    for a, b in zip(culled, full):
        np.testing.assert_array_equal(a, b)


NOISE_BACKENDS = ["torch", pytest.param("numba", marks=pytest.mark.skipif(not kernels.numba_available(),
                                                                            reason="numba is not installed"))]


@pytest.mark.parametrize("backend", NOISE_BACKENDS)
def test_noise_batch_matches_the_plain_formula(backend):
    """The batched fractal noise (all requests together, each octave on a prefix of the hits sorted by how many
    octaves reach them, or the numba kernel's pass per octave) is bit for bit the plain per-octave formula of
    ``fbm``'s docstring."""
    from selfsup_geo.data.synthetic.textures import Fbm, NoiseBatch, octave_fade, value_noise

    def plain(u, v, footprint, seed, wavelength, octaves, gain=0.6):
        total, amp, lam, norm = np.zeros(len(u), np.float32), 1.0, wavelength, 0.0
        for k in range(octaves):
            w = amp * octave_fade(lam, footprint)
            on = w > 0
            if on.any():
                seed_on = seed[on] if np.ndim(seed) else seed
                n = value_noise(u[on] / lam + 17.3 * k, v[on] / lam - 5.1 * k, seed_on)
                total[on] += w[on] * (2.0 * n - 1.0)
            norm += amp
            amp, lam = amp * gain, lam / 2.0
        return total / norm

    rng = np.random.default_rng(0)
    n = 3000
    u, v = ((rng.random((2, n)) - 0.5) * 200).astype(np.float32)
    footprint = (rng.random(n) ** 3).astype(np.float32)
    seeds = rng.integers(0, 1 << 24, n)
    requests = [
        Fbm(u, v, footprint, seeds, 1.5, 5),
        Fbm(u[:700], v[:700], footprint[:700], 11, 0.8, 4),
        Fbm(v[5:], u[5:], footprint[5:], seeds[5:] + 3, 4.0, 2),
        Fbm(u[:0], v[:0], footprint[:0], 1, 3.0, 3),
    ]
    batch = NoiseBatch()
    handles = [batch.add(r) for r in requests]
    with kernels.use_backend(backend):
        values = batch.run()
    with kernels.use_backend("torch"):  # the plain formula's value noise is numpy's own
        for r, h in zip(requests, handles):
            expected = plain(*r)
            assert values[h].dtype == np.float32 and np.array_equal(values[h], expected)


@pytest.mark.skipif(not kernels.numba_available(), reason="numba is not installed")
@pytest.mark.parametrize("size", [(H, W), (16, 32)])  # at 16x32 the road is a small primitive (batched)
def test_render_with_the_numba_kernels_is_bit_for_bit_numpys(world, size):
    """Views rendered with the numba kernels (noise, ray cast, hit geometry) equal the numpy path's to the last bit,
    signed zeros included (images, depth, normals, surfaces): the render cache holds either."""
    h, w = size
    k = kitti_intrinsics(h, w)
    for T in (world.camera_pose(0), world.camera_pose(-1)):
        with kernels.use_backend("torch"):
            reference = world.render(T, k, h, w)
        with kernels.use_backend("numba"):
            fast = world.render(T, k, h, w)
        for name, a, b in zip(fast._fields, fast, reference):
            assert a.dtype == b.dtype and a.strides == b.strides, name
            assert np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes(), name


def test_cylinder_bounding_boxes_hold_the_cylinder():
    """A cylinder's half sizes are (r, h, r), so its bounding box (screen rectangle, occlusion culling, ray culling)
    holds the whole cylinder: with (r, h, 0) poles near the camera lost rows of pixels to their screen rectangle."""
    for street in range(6):
        p = SyntheticWorld((0, 0, street)).primitives
        cylinders = p.kind == CYLINDER
        assert cylinders.any()
        np.testing.assert_array_equal(p.half[cylinders, 2], p.half[cylinders, 0])


def test_scene_draws_match_numpy():
    """The scene generator's cheap uniform draws are numpy's ``Generator.uniform``, value for value."""
    from selfsup_geo.data.synthetic.scene import _jitter, _uniform

    a, b = np.random.default_rng(7), np.random.default_rng(7)
    for low, high in ((0.0, 12.0), (-25, 25), (0.8, 1.4), (6.0, 11.5)):
        assert _uniform(a, low, high) == b.uniform(low, high)
    colour = np.array([0.9, 0.5, 0.99])
    expected = np.clip(colour * b.uniform(1 - 0.06, 1 + 0.06, 3), 0.0, 1.0)  # the generator's former code
    np.testing.assert_array_equal(_jitter(a, colour, 0.06), expected)
