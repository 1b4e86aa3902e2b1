"""The loss's written-out gradients against autograd's record of the same maths (float64 gradchecks), and maps
made only when read."""

from __future__ import annotations

import pytest
import torch

from selfsup_geo.losses import CompositeLoss, TermOutput
from selfsup_geo.losses.base import channel_l1, forward_difference_l1, forward_differences


def _away_from_kinks(shape, seed):
    """Values whose pairwise differences are bounded away from 0 (|.| is not differentiable there)."""
    g = torch.Generator().manual_seed(seed)
    return torch.randn(shape, generator=g, dtype=torch.float64)


@pytest.mark.parametrize("needs", [(True, False), (False, True), (True, True)])
@pytest.mark.parametrize("scale", [1.0, 1.0 / 3, 1.02])
def test_channel_l1_value_and_gradient(needs, scale):
    a = _away_from_kinks((2, 3, 5, 7), 0).requires_grad_(needs[0])
    b = _away_from_kinks((2, 3, 5, 7), 1).requires_grad_(needs[1])
    out = channel_l1(a, b, scale)
    torch.testing.assert_close(out, scale * (a - b).abs().sum(1, keepdim=True), rtol=0, atol=1e-14)
    assert out.shape == (2, 1, 5, 7)
    inputs = tuple(x for x in (a, b) if x.requires_grad)
    assert torch.autograd.gradcheck(lambda *xs: channel_l1(*(xs if len(xs) == 2 else
                                                               ((xs[0], b) if needs[0] else (a, xs[0]))), scale),
                                    inputs)


def test_channel_l1_passes_no_gradient_where_the_maps_agree():
    a = torch.zeros(1, 3, 2, 2, dtype=torch.float64, requires_grad=True)
    b = torch.zeros(1, 3, 2, 2, dtype=torch.float64, requires_grad=True)
    channel_l1(a, b).sum().backward()
    assert not a.grad.abs().sum() and not b.grad.abs().sum()  # sign(0) = 0, as autograd's abs


@pytest.mark.parametrize("channels", [1, 3])
def test_forward_difference_l1_value_and_gradient(channels):
    x = _away_from_kinks((2, channels, 5, 6), 2).requires_grad_()
    right, below = forward_difference_l1(x)
    dx, dy = forward_differences(x)
    torch.testing.assert_close(right, dx.abs().sum(1, keepdim=True))
    torch.testing.assert_close(below, dy.abs().sum(1, keepdim=True))
    assert right.shape == (2, 1, 5, 5) and below.shape == (2, 1, 4, 6)
    assert torch.autograd.gradcheck(lambda t: forward_difference_l1(t), (x,))
    # only one of the two used: the other's gradient is None inside, and the result still right
    g = torch.autograd.grad(forward_difference_l1(x)[1].sum(), x)[0]
    torch.testing.assert_close(g, torch.autograd.grad(dy.abs().sum(), x)[0])


def test_maps_are_made_only_when_read_and_once():
    made = []

    def make():
        made.append(1)
        return torch.ones(1, 1, 2, 2)

    out = TermOutput(torch.tensor(1.0), make)
    assert not made
    assert out.map is out.map and len(made) == 1
    assert TermOutput(torch.tensor(1.0)).map is None
    assert torch.equal(TermOutput(torch.tensor(1.0), torch.zeros(1)).map, torch.zeros(1))


def test_composite_loss_makes_no_map_until_one_is_read(monkeypatch):
    import selfsup_geo.losses.smoothness as smoothness

    calls = []
    real = smoothness.pad_to_full
    monkeypatch.setattr(smoothness, "pad_to_full", lambda *a: calls.append(1) or real(*a))
    loss = CompositeLoss({"normal_smoothness": {"weight": 1.0}})
    normals = torch.nn.functional.normalize(torch.randn(1, 3, 6, 8), dim=1).requires_grad_()
    out = loss({"normals": normals, "image": torch.rand(1, 3, 6, 8)})
    out.total.backward()
    assert not calls and list(out.maps) == ["normal_smoothness"]
    assert out.maps["normal_smoothness"].shape == (1, 1, 6, 8) and len(calls) == 1
    out.maps["normal_smoothness"]
    assert len(calls) == 1


@pytest.mark.parametrize("needs", [(True, True), (True, False), (False, True)])
def test_plane_residuals_gradient_matches_autograd_of_the_formula(needs):
    from selfsup_geo.geometry import INV_DEPTH_EPS, pixel_rays
    from selfsup_geo.losses.depth_normal import _PlaneResiduals

    g = torch.Generator().manual_seed(3)
    B, H, W = 2, 5, 6
    K = torch.tensor([[[40.0, 0.0, 3.0], [0.0, 42.0, 2.5], [0.0, 0.0, 1.0]]], dtype=torch.float64).repeat(B, 1, 1)
    rays = pixel_rays(K, H, W)
    inv = (torch.rand(B, 1, H, W, generator=g, dtype=torch.float64) + 0.1).requires_grad_(needs[0])
    normals = torch.nn.functional.normalize(torch.randn(B, 3, H, W, generator=g, dtype=torch.float64), dim=1)
    normals.requires_grad_(needs[1])

    def formula(i, n):  # the residuals as the paper writes them, recorded op by op
        c_pp = (n * rays).sum(1, keepdim=True)
        c_r = (n[..., :, :-1] * rays[..., :, 1:]).sum(1, keepdim=True)
        c_b = (n[..., :-1, :] * rays[..., 1:, :]).sum(1, keepdim=True)
        return ((i[..., :, :-1] * c_r - i[..., :, 1:] * c_pp[..., :, :-1]).abs(),
                (i[..., :-1, :] * c_b - i[..., 1:, :] * c_pp[..., :-1, :]).abs())

    ours = _PlaneResiduals.apply(inv, normals, rays)
    for a, b in zip(ours, formula(inv, normals), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-15)
    inputs = tuple(x for x in (inv, normals) if x.requires_grad)

    def run(*xs):
        it = iter(xs)
        return _PlaneResiduals.apply(next(it) if needs[0] else inv, next(it) if needs[1] else normals, rays)
    assert torch.autograd.gradcheck(run, inputs)
    # and the public function (+1e-4 on the inverse depth) against the formula
    from selfsup_geo.losses.depth_normal import depth_normal_residuals
    for a, b in zip(depth_normal_residuals(inv, normals, K), formula(inv + INV_DEPTH_EPS, normals), strict=True):
        torch.testing.assert_close(a, b)


@pytest.mark.parametrize("needs", [(True, False), (False, True), (True, True)])
def test_channel_squared_l2_value_and_gradient(needs):
    from selfsup_geo.losses.base import channel_squared_l2

    a = _away_from_kinks((2, 3, 4, 5), 4).requires_grad_(needs[0])
    b = _away_from_kinks((2, 3, 4, 5), 5).requires_grad_(needs[1])
    torch.testing.assert_close(channel_squared_l2(a, b, 0.5), 0.5 * (a - b).pow(2).sum(1, keepdim=True))

    def run(*xs):
        it = iter(xs)
        return channel_squared_l2(next(it) if needs[0] else a, next(it) if needs[1] else b, 0.5)
    assert torch.autograd.gradcheck(run, tuple(x for x in (a, b) if x.requires_grad))


def test_masked_mean_value_gradient_and_empty_mask():
    from selfsup_geo.losses import masked_mean

    values = _away_from_kinks((2, 1, 4, 5), 6).requires_grad_()
    mask = _away_from_kinks((2, 1, 4, 5), 7) > 0
    torch.testing.assert_close(masked_mean(values, mask), values[mask].mean())
    assert torch.autograd.gradcheck(lambda v: masked_mean(v, mask), (values,))
    empty = masked_mean(values, torch.zeros_like(mask))
    assert empty.item() == 0.0
    empty.backward()
    assert not values.grad.abs().sum()
    # a mask broadcast over the channels takes autograd's path, the same value
    wide = _away_from_kinks((2, 3, 4, 5), 8).requires_grad_()
    torch.testing.assert_close(masked_mean(wide, mask), (wide * mask).sum() / mask.sum())
