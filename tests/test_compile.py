"""``CompositeLoss(compile=True)``: the loss under ``torch.compile`` computes what the eager loss computes, falls back
to eager with one warning when compiling fails; and the replicate-pad-free border handling of the normals (what
lets inductor compile their backward) gives the replicate pad's values and gradients."""

from __future__ import annotations

import copy
import pickle
import warnings

import pytest
import torch
import torch.nn.functional as F

from selfsup_geo.geometry import backproject, normals_from_depth, stereo_transform
from selfsup_geo.geometry.memo import memoized, shared_geometry
from selfsup_geo.geometry.normals import mean_cross_normals, neighbour_differences
from selfsup_geo.losses import CompositeLoss

FULL = {  # the six terms at the paper weights (conf/loss/full.yaml)
    "photometric": {"weight": 1.0, "intensity_scale": 255.0},
    "depth_normal": {"weight": 13.0},
    "normal_direction": {"weight": 1.0},
    "normal_smoothness": {"weight": 0.7},
    "depth_temporal": {"weight": 1.0},
    "normal_temporal": {"weight": 0.01},
}
GRAD_KEYS = ("inv_depth", "inv_depth_prev", "normals", "normals_prev", "T_t_to_prev")


# ---- the border differences: F.pad(mode="replicate") written without it --------------------------------------


def _cross(a, b):
    """``a x b`` of vectors given as their three component maps (B, H, W)."""
    ax, ay, az = a
    bx, by, bz = b
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


def _inv_norm(x, y, z, eps):
    """``1 / max(|(x, y, z)|, eps)`` of component maps."""
    return (x * x + y * y + z * z).clamp_min(eps * eps).rsqrt()


def _replicate_pad_differences(x):
    """The old formulation: differences of the replicate-padded map against its centre."""
    padded = F.pad(x, (1, 1, 1, 1), mode="replicate")
    centre = padded[:, :, 1:-1, 1:-1]
    return (padded[:, :, 1:-1, 2:] - centre, padded[:, :, 2:, 1:-1] - centre,
            padded[:, :, 1:-1, :-2] - centre, padded[:, :, :-2, 1:-1] - centre)


def _normals_replicate_pad(depth, K, eps=1e-8):
    """normals_from_depth as it was written with the replicate pad (commit f994eb5)."""
    points = backproject(depth, K)
    right, down, left, up = (d.unbind(1) for d in _replicate_pad_differences(points))
    sx = sy = sz = 0.0
    for a, b in ((right, down), (down, left), (left, up), (up, right)):
        nx, ny, nz = _cross(a, b)
        inv = _inv_norm(nx, ny, nz, eps)
        sx, sy, sz = sx + nx * inv, sy + ny * inv, sz + nz * inv
    X, Y, Z = points.unbind(1)
    scale = _inv_norm(sx, sy, sz, eps)
    scale = torch.where(sx * X + sy * Y + sz * Z > 0, -scale, scale)
    return torch.stack([sx * scale, sy * scale, sz * scale], 1)


def _depth_and_K(B=2, H=12, W=20, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(B, 1, 3, 4, generator=g, dtype=dtype)
    depth = 2 + 6 * F.interpolate(coarse, size=(H, W), mode="bicubic", align_corners=True)
    K = torch.tensor([[30.0, 0.0, (W - 1) / 2], [0.0, 28.0, (H - 1) / 2], [0.0, 0.0, 1.0]], dtype=dtype)
    return depth, K.repeat(B, 1, 1), torch.randn(B, 3, H, W, generator=g, dtype=dtype)


@pytest.mark.parametrize("shape", [(2, 3, 7, 11), (1, 3, 1, 5), (1, 3, 4, 1), (1, 1, 1, 1)])
def test_neighbour_differences_are_the_replicate_pad_ones(shape):
    g = torch.Generator().manual_seed(1)
    x = torch.randn(shape, generator=g, dtype=torch.float64, requires_grad=True)
    upstream = [torch.randn(shape, generator=g, dtype=torch.float64) for _ in range(4)]
    new, old = neighbour_differences(x), _replicate_pad_differences(x)
    grads = []
    for diffs in (new, old):
        assert all(d.shape == x.shape for d in diffs)
        grads.append(torch.autograd.grad(sum((d * u).sum() for d, u in zip(diffs, upstream)), x)[0])
    for a, b in zip(new, old):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-12)
    torch.testing.assert_close(grads[0], grads[1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("eps", [1e-3, 1e-2])
def test_normals_same_values_and_gradients_as_replicate_pad(eps):
    """float64, 1e-12. With an eps this large the old formulation's gradient is clean (see the next test)."""
    depth, K, upstream = _depth_and_K()
    depth.requires_grad_(True)
    new, old = normals_from_depth(depth, K, eps), _normals_replicate_pad(depth, K, eps)
    torch.testing.assert_close(new, old, rtol=0, atol=1e-12)
    g_new, = torch.autograd.grad((new * upstream).sum(), depth)
    g_old, = torch.autograd.grad((old * upstream).sum(), depth)
    torch.testing.assert_close(g_new, g_old, rtol=0, atol=1e-12)


def test_normals_default_eps_gradient_is_the_exact_one():
    """At the default eps (1e-8) the values are still identical; the old gradient at the border pixels carries
    the rounding of +-g / -g, |g| ~ 1/eps, which cancels to 1e-8 in float64 and to the gradient's own size in
    float32. The new one is the old one's exact value: the clean (eps = 1e-3) gradient, in both precisions."""
    depth, K, upstream = _depth_and_K()
    points = backproject(depth, K)
    right, down, left, up = (d.unbind(1) for d in neighbour_differences(points))
    for a, b in ((right, down), (down, left), (left, up), (up, right)):
        n = torch.stack(_cross(a, b)).norm(dim=0)
        assert bool(((n == 0) | (n > 1e-3)).all())  # so eps = 1e-3 changes only the exact zeros
    depth = depth.requires_grad_(True)
    clean, = torch.autograd.grad((_normals_replicate_pad(depth, K, 1e-3) * upstream).sum(), depth)
    new = normals_from_depth(depth, K)
    torch.testing.assert_close(new, _normals_replicate_pad(depth, K), rtol=0, atol=1e-12)
    g_new, = torch.autograd.grad((new * upstream).sum(), depth)
    g_old, = torch.autograd.grad((_normals_replicate_pad(depth, K) * upstream).sum(), depth)
    torch.testing.assert_close(g_new, clean, rtol=0, atol=1e-12)
    torch.testing.assert_close(g_old[..., 2:-2, 2:-2], clean[..., 2:-2, 2:-2], rtol=0, atol=1e-12)  # away from borders
    assert (g_old - clean).abs().max() < 1e-6 * clean.abs().max()

    d32, K32, u32 = depth.detach().float().requires_grad_(True), K.float(), upstream.float()
    g32_new, = torch.autograd.grad((normals_from_depth(d32, K32) * u32).sum(), d32)
    g32_old, = torch.autograd.grad((_normals_replicate_pad(d32, K32) * u32).sum(), d32)
    err_new = (g32_new.double() - clean).abs().max().item()
    err_old = (g32_old.double() - clean).abs().max().item()
    assert err_new < 1e-4 * clean.abs().max().item()
    assert err_old > 100 * err_new  # the float32 noise of the old border gradients, gone


@pytest.mark.parametrize("shape", [(2, 7, 9), (1, 1, 6), (1, 5, 1), (2, 2, 2)])
def test_written_out_gradient_is_autograds_on_rough_depth(shape):
    """The mean-cross-product normals' hand-written backward against autograd through the same formulation
    (``_normals_replicate_pad``, eps 1e-3 so its border gradients are clean), float64, on a depth rough enough that
    pixels turn to face the camera and pairs of differences nearly vanish; plus torch's gradcheck."""
    B, H, W = shape
    g = torch.Generator().manual_seed(7)
    depth = (3 + 2 * torch.rand(B, 1, H, W, generator=g, dtype=torch.float64)).requires_grad_(True)
    K = torch.tensor([[4.0, 0.0, W / 2], [0.0, 4.0, H / 2], [0.0, 0.0, 1.0]], dtype=torch.float64).repeat(B, 1, 1)
    upstream = torch.randn(B, 3, H, W, generator=g, dtype=torch.float64)
    new, old = normals_from_depth(depth, K, 1e-3), _normals_replicate_pad(depth, K, 1e-3)
    torch.testing.assert_close(new, old, rtol=0, atol=1e-12)
    g_new, = torch.autograd.grad((new * upstream).sum(), depth)
    g_old, = torch.autograd.grad((old * upstream).sum(), depth)
    torch.testing.assert_close(g_new, g_old, rtol=0, atol=1e-10)
    assert torch.autograd.gradcheck(lambda d: normals_from_depth(d, K, 1e-3), (depth,))


def test_mean_cross_normals_of_points_and_second_order_refused():
    depth, K, upstream = _depth_and_K(B=1, H=6, W=9)
    points = backproject(depth, K).requires_grad_(True)
    assert torch.autograd.gradcheck(mean_cross_normals, (points,))
    upstream.requires_grad_(True)
    g_points, = torch.autograd.grad((mean_cross_normals(points) * upstream).sum(), points, create_graph=True)
    with pytest.raises(RuntimeError, match="twice"):  # the backward is written out once, not differentiable again
        g_points.sum().backward()


@pytest.mark.slow
def test_neighbour_differences_compile_on_a_channels_last_map(one_thread):
    """The replicate pad's compiled backward failed on such a map ("expected size 3==3, stride 1==832": the
    ATen kernel's gradient is channels-last, its meta kernel says contiguous); the differences compile."""

    def f(x):
        right, down, left, up = neighbour_differences(x.permute(0, 3, 1, 2))  # a channels-last (B, 3, H, W) view
        return (torch.linalg.cross(right, down, dim=1) ** 2).sum() + (left * up).sum()

    x = torch.randn(2, 6, 10, 3, dtype=torch.float64, requires_grad=True)
    compiled, = torch.autograd.grad(torch.compile(f, dynamic=False)(x), x)
    eager, = torch.autograd.grad(f(x), x)
    torch.testing.assert_close(compiled, eager, rtol=1e-12, atol=1e-12)


# ---- memo: traced functions bypass the cache --------------------------------------------------------------------


def test_memoized_functions_do_not_cache_while_compiling(monkeypatch):
    calls = []

    @memoized
    def f(x):
        calls.append(1)
        return x * 2

    x = torch.ones(3)
    with shared_geometry():
        f(x), f(x)
        assert len(calls) == 1
        monkeypatch.setattr(torch.compiler, "is_compiling", lambda: True)
        f(x), f(x)
        assert len(calls) == 3


# ---- CompositeLoss(compile=True) ----------------------------------------------------------------------------------


def _loss_inputs(B=1, H=32, W=96, dtype=torch.float32, seed=0):
    g = torch.Generator().manual_seed(seed)

    def smooth(channels, lo, hi):
        coarse = torch.rand(B, channels, 4, 6, generator=g, dtype=dtype)
        return lo + (hi - lo) * F.interpolate(coarse, size=(H, W), mode="bicubic", align_corners=True).clamp(0, 1)

    def normals():
        n = torch.randn(B, 3, H, W, generator=g, dtype=dtype) + torch.tensor([0.0, 0.0, -2.0], dtype=dtype).view(
            1, 3, 1, 1)
        return F.normalize(n, dim=1)

    pose = torch.eye(4, dtype=dtype).repeat(B, 1, 1)
    pose[:, 2, 3], pose[:, 0, 3] = -0.3, 0.05
    K = torch.tensor([[0.58 * W, 0.0, (W - 1) / 2], [0.0, 1.9 * H, (H - 1) / 2], [0.0, 0.0, 1.0]], dtype=dtype)
    out = {
        "image": smooth(3, 0, 1), "image_stereo": smooth(3, 0, 1), "image_prev": smooth(3, 0, 1),
        "K": K.repeat(B, 1, 1), "T_stereo": stereo_transform(0.54, B, dtype=dtype),
        "inv_depth": smooth(1, 0.05, 0.3), "inv_depth_prev": smooth(1, 0.05, 0.3),
        "normals": normals(), "normals_prev": normals(), "T_t_to_prev": pose,
    }
    for k in GRAD_KEYS:
        out[k].requires_grad_(True)
    return out


def _total_and_grads(loss, inputs):
    out = loss(inputs)
    grads = torch.autograd.grad(out.total, [inputs[k] for k in GRAD_KEYS])
    return out, dict(zip(GRAD_KEYS, grads))


@pytest.mark.slow
def test_compiled_loss_matches_eager(one_thread):
    """The whole `full` loss compiled (inductor, CPU; about 1-3 minutes of compiling on 2 busy cores)."""
    inputs = _loss_inputs()
    compiled = CompositeLoss(FULL, compile=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a fallback to eager would warn: fail instead
        out_c, grads_c = _total_and_grads(compiled, inputs)
        out_c2, grads_c2 = _total_and_grads(compiled, inputs)  # the second call: no trial, the same graph
    assert not compiled._compile_failed and compiled._compiled is not None
    out_e, grads_e = _total_and_grads(CompositeLoss(FULL), inputs)
    for out, grads in ((out_c, grads_c), (out_c2, grads_c2)):
        torch.testing.assert_close(out.total, out_e.total, rtol=1e-5, atol=0)
        for name in FULL:
            torch.testing.assert_close(out.raw[name], out_e.raw[name], rtol=1e-5, atol=1e-7)
            torch.testing.assert_close(out.maps[name], out_e.maps[name], rtol=1e-4, atol=1e-4)
        for k in GRAD_KEYS:
            # float32 rounding of fused against unfused sums: up to 1.2e-5 of the largest gradient at one border
            # pixel of inv_depth on an AMD EPYC (2026-12-18), below 1e-5 on the Intel VMs; a pixel counted by one
            # side and not the other (a validity flip) would differ by the size of the gradient itself.
            scale = grads_e[k].abs().max().item()
            torch.testing.assert_close(grads[k], grads_e[k], rtol=1e-5, atol=5e-5 * scale, msg=k)


def _eager_reference(inputs):
    return _total_and_grads(CompositeLoss(FULL), inputs)


def test_compile_failure_falls_back_to_eager_with_one_warning(monkeypatch):
    def broken_compile(*args, **kwargs):
        raise RuntimeError("no compiler here\nsecond line")

    monkeypatch.setattr(torch, "compile", broken_compile)
    inputs = _loss_inputs(H=16, W=24)
    loss = CompositeLoss(FULL, compile=True)
    with pytest.warns(RuntimeWarning, match=r"torch.compile of the loss failed .*RuntimeError: no compiler here\)"):
        out, grads = _total_and_grads(loss, inputs)
    assert loss._compile_failed and loss._compiled is None
    ref, ref_grads = _eager_reference(inputs)
    torch.testing.assert_close(out.total, ref.total, rtol=0, atol=0)
    for k in GRAD_KEYS:
        torch.testing.assert_close(grads[k], ref_grads[k], rtol=0, atol=0)


def test_failing_compiled_call_falls_back_to_eager_with_one_warning(monkeypatch):
    """torch.compile returns, the first call of the compiled function raises (as a backend failure does; the
    backward's is caught too, by the trial run at the first call): one warning, the eager result, eager after."""
    made = []

    def compile_that_fails_later(fn, **kwargs):
        made.append(kwargs)

        def compiled(*args):
            raise RuntimeError("backend failed: expected size 3==3, stride 1==832")

        return compiled

    monkeypatch.setattr(torch, "compile", compile_that_fails_later)
    inputs = _loss_inputs(H=16, W=24)
    loss = CompositeLoss(FULL, compile=True)
    with pytest.warns(RuntimeWarning, match=r"failed at input size 16x24 \(RuntimeError: backend failed") as record:
        out, grads = _total_and_grads(loss, inputs)
    assert len(record) == 1 and made == [{"dynamic": False}]
    assert loss._compile_failed
    ref, ref_grads = _eager_reference(inputs)
    torch.testing.assert_close(out.total, ref.total, rtol=0, atol=0)
    for k in GRAD_KEYS:
        torch.testing.assert_close(grads[k], ref_grads[k], rtol=0, atol=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again, _ = _total_and_grads(loss, inputs)  # eager from now on, no second warning
    torch.testing.assert_close(again.total, ref.total, rtol=0, atol=0)


def test_compiled_backward_failure_is_caught_at_the_first_call(monkeypatch):
    """The forward compiles, its backward raises (inductor compiles the backward at its first use)."""

    class FailingBackward(torch.autograd.Function):
        @staticmethod
        def forward(ctx, x):
            return x.clone()

        @staticmethod
        def backward(ctx, grad):
            raise RuntimeError("replication_pad2d_backward: expected size 3==3, stride 1==832")

    def compile_with_broken_backward(fn, **kwargs):
        def compiled(inputs):
            total, *rest = fn(inputs)
            return (FailingBackward.apply(total), *rest)

        return compiled

    monkeypatch.setattr(torch, "compile", compile_with_broken_backward)
    inputs = _loss_inputs(H=16, W=24)
    loss = CompositeLoss(FULL, compile=True)
    with pytest.warns(RuntimeWarning, match="replication_pad2d_backward"):
        out, grads = _total_and_grads(loss, inputs)
    ref, ref_grads = _eager_reference(inputs)
    torch.testing.assert_close(out.total, ref.total, rtol=0, atol=0)
    for k in GRAD_KEYS:
        torch.testing.assert_close(grads[k], ref_grads[k], rtol=0, atol=0)
    assert all(inputs[k].grad is None for k in GRAD_KEYS)  # the trial ran on copies


def test_input_errors_raise_as_without_compile(monkeypatch):
    monkeypatch.setattr(torch, "compile", lambda fn, **kwargs: fn)
    inputs = _loss_inputs(H=16, W=24)
    del inputs["image_prev"]
    loss = CompositeLoss(FULL, compile=True)
    with pytest.raises(KeyError, match="image_prev"):
        loss(inputs)
    bad = _loss_inputs(H=16, W=24)
    bad["normals"] = bad["normals"][:, :2]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="normals"):
            loss(bad)  # the eager rerun raises the input's own error; no "compile failed" warning
    assert not loss._compile_failed


def test_compile_is_off_by_default_and_unused_without_gradients(monkeypatch):
    def no_compile(*args, **kwargs):
        raise AssertionError("torch.compile must not be called")

    monkeypatch.setattr(torch, "compile", no_compile)
    inputs = _loss_inputs(H=16, W=24)
    CompositeLoss(FULL)(inputs).total.backward()
    loss = CompositeLoss(FULL, compile=True)
    with torch.no_grad():
        loss(inputs)
    with torch.inference_mode():
        loss(inputs)
    assert loss._compiled is None and not loss._compile_failed


def test_compiled_loss_copies_and_pickles(monkeypatch):
    monkeypatch.setattr(torch, "compile", lambda fn, **kwargs: fn)
    loss = CompositeLoss(FULL, compile=True)
    loss(_loss_inputs(H=16, W=24))
    assert loss._compiled is not None and loss._compile_checked
    for clone in (copy.deepcopy(loss), pickle.loads(pickle.dumps(loss))):
        assert clone.use_compile and clone._compiled is None and not clone._compile_checked
    assert "compile=True" in repr(loss)


def test_compile_from_the_config(tmp_path):
    from hydra.utils import instantiate

    from selfsup_geo.config import compose

    assert not instantiate(compose([f"paths.output_dir={tmp_path}"]).loss).use_compile
    loss = instantiate(compose([f"paths.output_dir={tmp_path}", "+loss.compile=true"]).loss)
    assert loss.use_compile and set(loss.terms) == set(FULL)
