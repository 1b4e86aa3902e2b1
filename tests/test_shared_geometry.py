"""The speed-ups of the loss must not change what it computes: geometry shared between terms, the component-wise
mean-cross-product normals, the depthwise Sobel and the pooled pyramid, each against the plain computation."""

from __future__ import annotations

import gc
import weakref

import pytest
import torch
import torch.nn.functional as F
from kornia.filters import spatial_gradient

from selfsup_geo.geometry import backproject, normals_from_depth, project_to_source, stereo_transform
from selfsup_geo.geometry.memo import memoized, shared_geometry
from selfsup_geo.lightning.module import _area_resize, _batch_at
from selfsup_geo.losses import CompositeLoss
from selfsup_geo.losses.base import gradient_magnitude_weight, image_gradients

FULL = {
    "photometric": {"weight": 1.0, "intensity_scale": 255.0},
    "depth_normal": {"weight": 13.0},
    "normal_direction": {"weight": 1.0},
    "normal_smoothness": {"weight": 0.7},
    "depth_temporal": {"weight": 1.0},
    "normal_temporal": {"weight": 0.01},
}


def _K(B, dtype=torch.float64):
    return torch.tensor([[60.0, 0.0, 15.5], [0.0, 55.0, 11.0], [0.0, 0.0, 1.0]], dtype=dtype).repeat(B, 1, 1)


def _smooth(shape, lo, hi, generator, dtype=torch.float64):
    coarse = torch.rand(shape[0], shape[1], 4, 5, generator=generator, dtype=dtype)
    return lo + (hi - lo) * F.interpolate(coarse, size=shape[-2:], mode="bicubic", align_corners=True).clamp(0, 1)


def _inputs(B=2, H=24, W=32, dtype=torch.float64):
    g = torch.Generator().manual_seed(0)
    pose = torch.eye(4, dtype=dtype).repeat(B, 1, 1)
    pose[:, 2, 3] = -0.3
    pose[:, 0, 3] = 0.05
    out = {
        "image": torch.rand(B, 3, H, W, generator=g, dtype=dtype),
        "image_stereo": torch.rand(B, 3, H, W, generator=g, dtype=dtype),
        "image_prev": torch.rand(B, 3, H, W, generator=g, dtype=dtype),
        "K": _K(B, dtype),
        "T_stereo": stereo_transform(0.5, B, dtype=dtype),
        "inv_depth": _smooth((B, 1, H, W), 0.05, 0.3, g, dtype),
        "inv_depth_prev": _smooth((B, 1, H, W), 0.05, 0.3, g, dtype),
        "normals": F.normalize(torch.randn(B, 3, H, W, generator=g, dtype=dtype) + torch.tensor(
            [0.0, 0.0, -2.0], dtype=dtype).view(1, 3, 1, 1), dim=1),
        "normals_prev": F.normalize(torch.randn(B, 3, H, W, generator=g, dtype=dtype) + torch.tensor(
            [0.0, 0.0, -2.0], dtype=dtype).view(1, 3, 1, 1), dim=1),
        "T_t_to_prev": pose,
    }
    for k in ("inv_depth", "inv_depth_prev", "normals", "normals_prev", "T_t_to_prev"):
        out[k].requires_grad_(True)
    return out


def _loss_and_grads(inputs, enabled):
    loss = CompositeLoss(FULL)
    with shared_geometry(enabled=enabled):
        out = loss(inputs)
    leaves = [inputs[k] for k in ("inv_depth", "inv_depth_prev", "normals", "normals_prev", "T_t_to_prev")]
    return out, torch.autograd.grad(out.total, leaves)


def test_sharing_changes_neither_the_terms_nor_their_gradients():
    inputs = _inputs()
    shared, shared_grads = _loss_and_grads(inputs, enabled=True)
    alone, alone_grads = _loss_and_grads(inputs, enabled=False)
    for name in FULL:
        assert shared.raw[name].item() > 0
        torch.testing.assert_close(shared.raw[name], alone.raw[name], rtol=1e-13, atol=0)
    for a, b in zip(shared_grads, alone_grads):
        assert a.abs().sum() > 0
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-13)


def test_a_scope_computes_each_distinct_call_once():
    calls = []

    @memoized
    def double(x, factor=2.0):
        calls.append(1)
        return x * factor

    x = torch.ones(3)
    with shared_geometry():
        first = double(x)
        assert double(x) is first and len(calls) == 1
        assert double(x, factor=3.0) is not first and len(calls) == 2  # other value of a plain argument
        assert double(torch.ones(3)) is not first  # equal values, another tensor
        x.add_(1)  # an in-place change makes it a new call
        assert torch.equal(double(x), torch.full((3,), 4.0))
        with torch.no_grad():
            double(x)  # grad mode is part of the call
        n = len(calls)
        with shared_geometry():  # nested: the outer cache
            double(x)
        assert len(calls) == n
    assert double(x) is not double(x)  # outside a scope: plain calls


def test_inference_mode_tensors_are_shared_too():
    with torch.inference_mode():
        inputs = {k: v.detach().clone() for k, v in _inputs().items()}
        loss = CompositeLoss(FULL)
        shared = loss(inputs)
        with shared_geometry(enabled=False):
            alone = loss(inputs)
        torch.testing.assert_close(shared.total, alone.total, rtol=1e-13, atol=0)


def test_warp_shared_between_terms_is_one_tensor():
    inp = _inputs()
    depth = 1.0 / (inp["inv_depth"] + 1e-4)
    with shared_geometry():
        a = project_to_source(depth, inp["T_t_to_prev"], inp["K"])
        b = project_to_source(depth, inp["T_t_to_prev"], inp["K"])
        assert a[0] is b[0]
    with shared_geometry(enabled=False), shared_geometry():  # a scope inside a switched-off one shares nothing
        c = project_to_source(depth, inp["T_t_to_prev"], inp["K"])
        assert c[0] is not project_to_source(depth, inp["T_t_to_prev"], inp["K"])[0]
    torch.testing.assert_close(a[0], c[0], rtol=0, atol=0)


def test_leaving_the_scope_releases_the_tensors():
    x = torch.rand(2, 1, 8, 8) + 1
    with shared_geometry():
        points = backproject(x, _K(2, torch.float32))
        ref = weakref.ref(points)
        del points
        gc.collect()
        assert ref() is not None  # held by the scope
    gc.collect()
    assert ref() is None


def _reference_normals(depth, K):
    """The mean cross product written with torch.linalg.cross and F.normalize (how it reads in the paper)."""
    X = F.pad(backproject(depth, K), (1, 1, 1, 1), mode="replicate")
    c = X[:, :, 1:-1, 1:-1]
    r, d, l, u = X[:, :, 1:-1, 2:] - c, X[:, :, 2:, 1:-1] - c, X[:, :, 1:-1, :-2] - c, X[:, :, :-2, 1:-1] - c
    n = sum(F.normalize(torch.linalg.cross(a, b, dim=1), dim=1, eps=1e-8) for a, b in ((r, d), (d, l), (l, u), (u, r)))
    n = F.normalize(n, dim=1, eps=1e-8)
    return torch.where((n * c).sum(1, keepdim=True) > 0, -n, n)


def test_component_normals_match_the_cross_product_formulation():
    g = torch.Generator().manual_seed(1)
    depth = _smooth((2, 1, 20, 28), 2.0, 9.0, g).requires_grad_(True)
    K = _K(2)
    ours, ref = normals_from_depth(depth, K), _reference_normals(depth, K)
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-12)
    w = torch.randn(ours.shape, generator=g, dtype=ours.dtype)
    (g_ours,) = torch.autograd.grad((ours * w).sum(), depth)
    (g_ref,) = torch.autograd.grad((ref * w).sum(), depth)
    assert g_ref.abs().max() > 0
    torch.testing.assert_close(g_ours, g_ref, rtol=1e-7, atol=1e-8 * float(g_ref.abs().max()))


@pytest.mark.parametrize("channels", [1, 3, 4])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_image_gradients_are_kornias_sobel(channels, dtype):
    image = torch.rand(2, channels, 13, 17, generator=torch.Generator().manual_seed(channels), dtype=dtype)
    expected = spatial_gradient(image, mode="sobel", order=1, normalized=True)
    torch.testing.assert_close(image_gradients(image), expected, rtol=0, atol=1e-6 if dtype == torch.float32 else 1e-14)
    # Away from the border, the normalised Sobel of a ramp along u is its slope in x and 0 in y (x comes first).
    ramp = torch.arange(17, dtype=dtype).expand(1, channels, 13, 17) * 0.5
    grads = image_gradients(ramp)[..., 1:-1, 1:-1]
    torch.testing.assert_close(grads[:, :, 0], torch.full_like(grads[:, :, 0], 0.5))
    assert grads[:, :, 1].abs().max() == 0
    assert gradient_magnitude_weight(image).shape == (2, 1, 13, 17)


@pytest.mark.parametrize("size, target", [((32, 48), (16, 24)), ((32, 48), (8, 12)), ((31, 47), (16, 24)),
                                          ((32, 48), (32, 16)), ((32, 48), (8, 48)), ((32, 48), (32, 48))])
def test_area_resize_equals_area_interpolation(size, target):
    x = torch.rand(2, 3, *size, dtype=torch.float64, requires_grad=True)
    torch.testing.assert_close(_area_resize(x, target), F.interpolate(x, size=target, mode="area"), rtol=0, atol=1e-14)
    assert _area_resize(x, target).data_ptr() != x.data_ptr()  # a new tensor even at the same size
    # fast mode (a random direction's derivative, numeric against analytic): the full Jacobian of the identity
    # case alone is 9216 x 9216 and took 22 s
    assert torch.autograd.gradcheck(lambda t: _area_resize(t, target), (x,), fast_mode=True)


@pytest.mark.parametrize("size", [(32, 48), (30, 46)])
def test_chained_pyramid_matches_the_direct_one(size):
    H, W = size
    batch = {"image": torch.rand(1, 3, H, W, dtype=torch.float64), "K": _K(1)}
    level = batch
    for s in range(1, 4):
        target = (-(-H // 2**s), -(-W // 2**s))
        level = _batch_at(level, target, full=batch)
        direct = _batch_at(batch, target)
        torch.testing.assert_close(level["K"], direct["K"], rtol=0, atol=1e-12)
        assert level["image"].shape[-2:] == target
        if H % 2**s == 0 and W % 2**s == 0:  # exact halvings compose
            torch.testing.assert_close(level["image"], direct["image"], rtol=0, atol=1e-14)
