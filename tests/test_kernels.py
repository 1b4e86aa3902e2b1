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
