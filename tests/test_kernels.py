"""The numba kernels (selfsup_geo.kernels) against the torch formulation they replace on the CPU, and the choice
of backend."""

from __future__ import annotations

import threading

import pytest
import torch

from selfsup_geo import kernels
from selfsup_geo.geometry import normals_from_depth
from selfsup_geo.geometry.normals import mean_cross_normals

numba_only = pytest.mark.skipif(not kernels.numba_available(), reason="numba is not installed")


def _points(B, H, W, dtype, seed=0, degenerate=True):
    """A rough point map in front of the camera, with a patch of equal points (every cross product there is 0:
    the clamps act) and a column that repeats its neighbour (zero differences)."""
    g = torch.Generator().manual_seed(seed)
    points = 0.1 * torch.randn(B, 3, H, W, generator=g, dtype=dtype)
    points[:, 2] += 5.0
    if degenerate and H > 4 and W > 4:
        points[0, :, 1:4, 1:4] = points[0, :, 2:3, 2:3].clone()
        points[-1, :, :, 2] = points[-1, :, :, 3]
    return points


def _normals_and_gradient(points, upstream, backend):
    with kernels.use_backend(backend):
        x = points.clone().requires_grad_(True)
        normals = mean_cross_normals(x)
        (normals * upstream).sum().backward()
    return normals.detach(), x.grad


@numba_only
@pytest.mark.parametrize("shape", [(2, 9, 13), (1, 1, 7), (1, 6, 1), (1, 2, 2), (3, 17, 5)])
def test_numba_normals_equal_the_torch_formulation_in_float64(shape):
    B, H, W = shape
    points = _points(B, H, W, torch.float64)
    upstream = torch.randn(B, 3, H, W, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    n_torch, g_torch = _normals_and_gradient(points, upstream, "torch")
    n_numba, g_numba = _normals_and_gradient(points, upstream, "numba")
    torch.testing.assert_close(n_numba, n_torch, rtol=0, atol=1e-12)
    # Where a clamp acts the gradients are of the order of 1/eps^2 (1e16): compare relative to their size.
    scale = g_torch.abs().amax().clamp_min(1.0)
    torch.testing.assert_close(g_numba / scale, g_torch / scale, rtol=0, atol=1e-12)


@numba_only
def test_numba_normals_in_float32_are_as_close_to_float64_as_torchs():
    points = _points(2, 24, 40, torch.float64, degenerate=False)
    upstream = torch.randn(2, 3, 24, 40, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    n64, g64 = _normals_and_gradient(points, upstream, "torch")
    errors = {}
    for backend in ("torch", "numba"):
        n32, g32 = _normals_and_gradient(points.float(), upstream.float(), backend)
        assert n32.dtype == g32.dtype == torch.float32
        errors[backend] = ((n32.double() - n64).abs().max().item(), (g32.double() - g64).abs().max().item())
    # (rough points 5 m away: float32 rounding of their 0.1 m differences is what both pay)
    assert errors["numba"][0] < 1e-3 and errors["numba"][1] < 1e-3 * g64.abs().max().item()
    assert errors["numba"][0] < 2 * errors["torch"][0] and errors["numba"][1] < 2 * errors["torch"][1]


@numba_only
def test_numba_normals_gradcheck_and_the_plane():
    points = _points(1, 5, 6, torch.float64, degenerate=False).requires_grad_(True)
    with kernels.use_backend("numba"):
        assert torch.autograd.gradcheck(mean_cross_normals, (points,))
        # a plane Z = 4 + 0.5 X seen by a pinhole camera: its normal (0.5, 0, -1)/|.| at every pixel, borders included
        H, W, f = 6, 8, 10.0
        K = torch.tensor([[[f, 0.0, W / 2], [0.0, f, H / 2], [0.0, 0.0, 1.0]]], dtype=torch.float64)
        u = torch.arange(W, dtype=torch.float64).expand(H, W)
        depth = (4.0 / (1 - 0.5 * (u - W / 2) / f)).view(1, 1, H, W)
        normals = normals_from_depth(depth, K)
    expected = torch.tensor([0.5, 0.0, -1.0], dtype=torch.float64) / 1.25**0.5
    torch.testing.assert_close(normals[0].permute(1, 2, 0), expected.expand(H, W, 3), rtol=0, atol=1e-12)


@numba_only
def test_numba_normals_of_a_non_contiguous_map_and_from_two_threads():
    points = _points(2, 10, 12, torch.float32).permute(0, 1, 3, 2).contiguous().permute(0, 1, 3, 2)
    assert not points.is_contiguous()
    with kernels.use_backend("torch"):
        reference = mean_cross_normals(points)
    results = [None] * 4

    def work(i):
        results[i] = mean_cross_normals(points)

    with kernels.use_backend("numba"):
        threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    for r in results:
        torch.testing.assert_close(r, reference, rtol=0, atol=1e-5)


def test_backend_choice():
    assert kernels.backend() in kernels.BACKENDS
    before = kernels.backend()
    with kernels.use_backend("torch"):
        assert kernels.backend() == "torch"
        assert not kernels.use_numba(torch.zeros(2))
    assert kernels.backend() == before
    with pytest.raises(ValueError, match="unknown kernel backend 'cuda'.*auto, torch, numba"):
        kernels.set_backend("cuda")
    with kernels.use_backend("auto"):
        assert kernels.use_numba(torch.zeros(2)) == kernels.numba_available()
        assert not kernels.use_numba(torch.zeros(2, dtype=torch.bfloat16))  # only float32 / float64
        assert not kernels.use_numba(torch.zeros(2), torch.zeros(2, dtype=torch.float64))  # one dtype
        assert not kernels.use_numba(torch.zeros(2, device="meta"))


def test_backend_from_the_environment_is_checked(monkeypatch):
    import importlib

    monkeypatch.setenv("SELFSUP_GEO_KERNELS", "fast")
    with pytest.raises(ValueError, match="SELFSUP_GEO_KERNELS: unknown kernel backend 'fast'"):
        importlib.reload(kernels)
    monkeypatch.setenv("SELFSUP_GEO_KERNELS", "Torch")
    importlib.reload(kernels)
    assert kernels.backend() == "torch"
    monkeypatch.delenv("SELFSUP_GEO_KERNELS")
    importlib.reload(kernels)
    assert kernels.backend() == "auto"


# The renderer's kernels: bit for bit the numpy path (the render cache stores either's samples).


def _cast_both(prims, world_to_cam, K, H, W):
    from selfsup_geo.data.synthetic.raycast import _cast

    with kernels.use_backend("torch"):
        reference = _cast(prims, world_to_cam, K, H, W)
    with kernels.use_backend("numba"):
        fast = _cast(prims, world_to_cam, K, H, W)
    return reference, fast


def _assert_bitwise(reference, fast, names):
    for name, a, b in zip(names, reference, fast):
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert a.tobytes() == b.tobytes(), name


@numba_only
def test_numba_ray_cast_on_ties_zero_components_and_near_misses():
    """An analytic scene built to reach every rule of the numpy cast: the principal column and row (ray components
    exactly 0, slabs at 0 / 0 = NaN where a box face passes through the camera), two identical boxes and two
    identical spheres (exact ties: the first large primitive keeps a pixel, the last small one takes it), small and
    large copies of each kind, a yawed box, a box behind the camera, and primitives grazing the image border."""
    import numpy as np

    from selfsup_geo.data.synthetic.camera import kitti_intrinsics
    from selfsup_geo.data.synthetic.raycast import BOX, CYLINDER, PLANE, SPHERE, Primitives

    rows = [  # kind, centre, half sizes, yaw
        (PLANE, (0, 0, 0), (0, 0, 0), 0.0),
        (BOX, (1.0, -1.0, 8.0), (1.0, 1.0, 1.0), 0.0),  # its left face is the plane x = 0, through the camera
        (BOX, (1.0, -1.0, 8.0), (1.0, 1.0, 1.0), 0.0),  # the same box: ties everywhere
        (BOX, (-3.0, -2.0, 12.0), (1.5, 2.0, 0.7), 0.6),
        (BOX, (0.0, -1.0, -5.0), (1.0, 1.0, 1.0), 0.0),  # behind the camera
        (SPHERE, (-1.0, -1.2, 6.0), (0.8, 0.8, 0.8), 0.0),
        (SPHERE, (-1.0, -1.2, 6.0), (0.8, 0.8, 0.8), 0.0),
        (CYLINDER, (2.5, -2.0, 9.0), (0.4, 2.0, 0.4), 0.0),
        (SPHERE, (8.0, -12.0, 60.0), (0.3, 0.3, 0.3), 0.0),  # small on screen: batched
        (SPHERE, (8.0, -12.0, 60.0), (0.3, 0.3, 0.3), 0.0),
        (BOX, (12.0, -12.0, 70.0), (0.5, 0.5, 0.5), 0.3),
        (BOX, (12.0, -12.0, 70.0), (0.5, 0.5, 0.5), 0.3),
        (CYLINDER, (4.0, -12.0, 50.0), (0.25, 1.0, 0.25), 0.0),
        (BOX, (30.0, -5.0, 20.0), (1.0, 5.0, 30.0), 0.0),  # past the right border
    ]
    kind = np.array([r[0] for r in rows])
    prims = Primitives(kind, np.array([r[1] for r in rows], float), np.array([r[2] for r in rows], float),
                       np.array([r[3] for r in rows]), np.zeros(len(rows), np.int64),
                       np.zeros((len(rows), 8), np.float32))
    world_to_cam = np.eye(4)
    world_to_cam[1, 3] = 1.0  # the camera 1 m above the road (y down)
    for H, W in ((64, 208), (128, 416)):
        K = kitti_intrinsics(H, W)  # principal point at (W/2, H/2): integer pixels, exact zeros in the rays
        reference, fast = _cast_both(prims, world_to_cam, K, H, W)
        _assert_bitwise(reference[1:], fast[1:], ("dirs", "t", "primitive"))
        m = reference[3]
        assert (m == 1).any() and (m == 5).any() and not (m == 2).any() and not (m == 6).any()  # large twins:
        # the first keeps the tie; small twins: the last takes it
        assert (m == 9).any() and (m == 11).any() and not (m == 8).any() and not (m == 10).any()
        assert (m == 7).any() and (m == 12).any()


@numba_only
@pytest.mark.parametrize("size", [(128, 416), (16, 32)])
def test_numba_ray_cast_from_tilted_cameras_in_streets(size):
    """Streets with moving cars, seen from cameras turned, tilted and rolled (boxes at every yaw to the rays):
    t, primitive and rays bit for bit numpy's."""
    import numpy as np
    from kornia.geometry.conversions import axis_angle_to_rotation_matrix

    from selfsup_geo.data.synthetic.camera import kitti_intrinsics
    from selfsup_geo.data.synthetic.world import SyntheticWorld

    H, W = size
    K = kitti_intrinsics(H, W)
    rng = np.random.default_rng(3)
    for street in range(3):
        world = SyntheticWorld.for_frames((9, 0, street), [0, -1], moving_cars=0.5).at(-1)
        for _ in range(4):
            turn = np.eye(4)
            angles = torch.tensor(rng.uniform(-0.4, 0.4, 3), dtype=torch.float64)
            turn[:3, :3] = axis_angle_to_rotation_matrix(angles[None]).numpy()[0]
            turn[:3, 3] = rng.uniform(-1.0, 1.0, 3)
            reference, fast = _cast_both(world.primitives, turn @ world.camera_pose(-1), K, H, W)
            _assert_bitwise(reference[1:], fast[1:], ("dirs", "t", "primitive"))


@numba_only
@pytest.mark.parametrize("material", ["road", "pavement", "facade0", "facade1", "facade2"])
@pytest.mark.parametrize("shared", ["one-primitive", "per-hit-primitives", "one-row"])
def test_numba_shaders_equal_numpys_bit_for_bit(material, shared):
    """The road, pavement and facade shaders (noise requests, then the kernel) give numpy's albedo to the last bit,
    for hits spread over the pixel footprints of near and far surfaces, every face, and the parameters of real
    streets (one primitive for all hits, as the road in a view; a primitive per hit; one parameter row for all, as
    ``render.render`` hands them over)."""
    import numpy as np

    from selfsup_geo.data.synthetic import materials
    from selfsup_geo.data.synthetic.hits import Hits, Params
    from selfsup_geo.data.synthetic.scene import FACADE, PAVEMENT, ROAD
    from selfsup_geo.data.synthetic.shading import shade_groups
    from selfsup_geo.data.synthetic.world import SyntheticWorld

    if material.startswith("facade"):
        style, code = int(material[-1]), FACADE
        shader = materials.FACADE_GENERATORS[style]
    else:
        code = ROAD if material == "road" else PAVEMENT
        shader = materials.SHADER_GENERATORS[code]
    tables = []
    for street in range(6):
        prims = SyntheticWorld((4, 0, street)).primitives
        rows = prims.params[prims.material == code]
        if material.startswith("facade"):
            rows = rows[rows[:, 7] == style]
        tables.append(rows)
    table = np.concatenate(tables)
    assert len(table) > 0
    rng = np.random.default_rng(hash(material) % 2**32)
    n = 20_000
    pts = np.ascontiguousarray(rng.uniform(-20, 20, (3, n)).astype(np.float32)).T
    uv = np.ascontiguousarray(np.stack([rng.uniform(-30, 30, n), rng.uniform(-1, 25, n)]).astype(np.float32)).T
    fp = np.exp(rng.uniform(np.log(1e-4), np.log(2.0), n)).astype(np.float32)
    face = rng.integers(0, 6, n)
    if shared == "one-row":
        params = Params.from_rows(table[:1])
    else:
        prim = np.zeros(n, np.int64) if shared == "one-primitive" else rng.integers(0, len(table), n)
        params = Params(np.ascontiguousarray(table.T), prim)
    out = {}
    for backend in ("torch", "numba"):
        with kernels.use_backend(backend):
            out[backend] = shade_groups([(shader, Hits(pts, face, uv, fp, params))])[0][0]
    assert out["numba"].dtype == out["torch"].dtype == np.float32
    assert out["numba"].shape == (3, n)
    assert np.ascontiguousarray(out["numba"]).tobytes() == np.ascontiguousarray(out["torch"]).tobytes()


def test_params_indices_per_hit():
    """What a compiled shader indexes the parameter table with: one index per hit, a shared row broadcast, and a
    clear error for a count that is neither."""
    import numpy as np

    from selfsup_geo.data.synthetic.hits import Params

    table = np.arange(26, dtype=np.float32).reshape(13, 2)
    assert Params(table, np.array([1, 0, 1])).indices(3).tolist() == [1, 0, 1]
    assert Params.from_rows(table.T[:1]).indices(4).tolist() == [0, 0, 0, 0]
    with pytest.raises(ValueError, match="2 primitive indices for 5 hits"):
        Params(table, np.array([1, 0])).indices(5)


@numba_only
def test_numba_renderer_in_dataloader_workers_equals_numpy_in_process():
    """Samples rendered with the kernels in two DataLoader worker processes (forked after this process has run
    them) are the numpy path's, tensor for tensor, moving cars included."""
    from torch.utils.data import DataLoader

    from selfsup_geo.data.synthetic.dataset import SyntheticStreetDataset

    ds = SyntheticStreetDataset("train", 4, 32, 96, moving_cars=0.5)
    with kernels.use_backend("torch"):
        reference = [ds[i] for i in range(4)]
    with kernels.use_backend("numba"):
        ds[0]  # the kernels loaded here first, as the trainer's validation would before the workers start
        samples = list(DataLoader(ds, batch_size=None, num_workers=2))
    for expected, sample in zip(reference, samples):
        assert expected.keys() == sample.keys()
        for key, value in expected.items():
            if torch.is_tensor(value):
                assert torch.equal(value, sample[key]), key


@numba_only
def test_numba_ray_cast_culls_as_numpy_where_a_bounding_box_is_thinner_than_its_cylinder():
    """Where a bounding box is thinner than its primitive (the scene's cylinders had half sizes (r, h, 0) until
    2026-12-25), a pole can be hit nearer than its box's nearest corner: numpy's culling (the rectangle shrunk to the
    pixels that could still see the primitive) keeps such a hit at the bottom of street (0, 0, 8) at 160x608, and
    the kernel must cull the same way (pixel by pixel it lost four pixels there)."""
    from selfsup_geo.data.synthetic import SyntheticWorld, kitti_intrinsics
    from selfsup_geo.data.synthetic.raycast import CYLINDER, Primitives, _screen_rects

    H, W = 160, 608
    K = kitti_intrinsics(H, W)
    world = SyntheticWorld.for_frames((0, 0, 8), [0, -1])
    p = world.primitives
    half = p.half.copy()
    half[p.kind == CYLINDER, 2] = 0.0  # the old, too thin boxes
    prims = Primitives(p.kind, p.center, half, p.yaw, p.material, p.params)
    T = world.camera_pose(0)
    reference, fast = _cast_both(prims, T, K, H, W)
    _assert_bitwise(reference[1:], fast[1:], ("dirs", "t", "primitive"))
    t, m = reference[2], reference[3]
    zmin = _screen_rects(prims, T, K, H, W)[1]
    inside_box = t[159, 425] >= 0.99 * zmin[m[159, 425]]
    assert prims.kind[m[159, 425]] == CYLINDER and not inside_box  # the case this test is about
