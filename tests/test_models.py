"""Tests for selfsup_geo.models: shapes, ranges, architecture counts, PoseNet init, errors."""

from __future__ import annotations

import doctest

import pytest
import torch

import selfsup_geo.models.decoder
import selfsup_geo.models.depth_normal
import selfsup_geo.models.pose
import selfsup_geo.models.resnet
from selfsup_geo.models import (
    DECODERS,
    ENCODERS,
    Bottleneck,
    DepthNet,
    NormalNet,
    PoseNet,
    ResNetEncoder,
    build_encoder,
)

H, W = 64, 96


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture(scope="module")
def image():
    return torch.rand(2, 3, H, W, generator=torch.Generator().manual_seed(1))


# --- DepthNet / NormalNet ------------------------------------------------------------------------------


@pytest.mark.parametrize("encoder", sorted(ENCODERS))
@pytest.mark.parametrize("decoder", sorted(DECODERS))
def test_depth_shape_and_range(encoder, decoder, image):
    net = DepthNet(encoder, decoder, min_inv_depth=0.01, max_inv_depth=2.0)
    for mode in (net.train, net.eval):
        mode()
        inv_depth = net(image)
        assert inv_depth.shape == (2, 1, H, W)
        assert torch.isfinite(inv_depth).all()
        assert inv_depth.min() >= 0.01 and inv_depth.max() <= 2.0


@pytest.mark.parametrize("encoder", sorted(ENCODERS))
@pytest.mark.parametrize("decoder", sorted(DECODERS))
def test_normals_shape_and_unit_norm(encoder, decoder, image):
    net = NormalNet(encoder, decoder)
    for mode in (net.train, net.eval):
        mode()
        normals = net(image)
        assert normals.shape == (2, 3, H, W)
        torch.testing.assert_close(normals.norm(dim=1), torch.ones(2, H, W), atol=1e-5, rtol=0)


def test_normals_can_face_the_camera(image):
    # The 2*sigmoid-1 mapping must allow negative components; the z bias makes them face the camera at init.
    normals = NormalNet("resnet18_small").eval()(image)
    assert (normals < 0).any()
    assert (normals[:, 2] < 0).float().mean() > 0.9


@pytest.mark.parametrize("decoder", sorted(DECODERS))
@pytest.mark.parametrize("size", [(70, 99), (33, 47)])
def test_any_input_size(decoder, size):
    x = torch.rand(1, 3, *size)
    assert DepthNet("resnet18_small", decoder).eval()(x).shape == (1, 1, *size)
    assert NormalNet("resnet18_small", decoder).eval()(x).shape == (1, 3, *size)


@pytest.mark.parametrize("decoder", sorted(DECODERS))
def test_multiscale_shapes_in_requested_order(decoder, image):
    depth = DepthNet("resnet18_small", decoder, scales=(0, 1, 2, 3), max_inv_depth=1.5)(image)
    assert [tuple(d.shape) for d in depth] == [(2, 1, H // 2**s, W // 2**s) for s in range(4)]
    assert all(d.min() >= 0 and d.max() <= 1.5 for d in depth)
    normals = NormalNet("resnet18_small", decoder, scales=[3, 0])(image)  # lists work (configs)
    assert [tuple(n.shape) for n in normals] == [(2, 3, H // 8, W // 8), (2, 3, H, W)]
    for n in normals:
        torch.testing.assert_close(n.norm(dim=1), torch.ones_like(n[:, 0]), atol=1e-5, rtol=0)


def test_multiscale_odd_size():
    out = DepthNet("resnet18_small", "skip_conv", scales=(0, 1, 2, 3))(torch.rand(1, 3, 70, 99))
    assert [tuple(d.shape[-2:]) for d in out] == [(70, 99), (35, 50), (18, 25), (9, 13)]


@pytest.mark.parametrize("decoder", sorted(DECODERS))
def test_backward_reaches_every_parameter(decoder, image):
    net = DepthNet("resnet18_small", decoder, scales=(0, 1))
    loss = sum(d.mean() for d in net(image))
    loss.backward()
    missing = [name for name, p in net.named_parameters() if p.grad is None]
    assert not missing


def test_hydra_instantiate():
    from hydra.utils import instantiate

    net = instantiate(
        {
            "_target_": "selfsup_geo.models.DepthNet",
            "encoder": "resnet18_small",
            "scales": [0, 2],
            "decoder_channels": [32, 16, 16, 16, 8],
            "max_inv_depth": 2.0,
        }
    )
    out = net(torch.rand(1, 3, H, W))
    assert [tuple(d.shape) for d in out] == [(1, 1, H, W), (1, 1, H // 4, W // 4)]


# --- encoders ------------------------------------------------------------------------------------------


def test_resnet50_1by2_architecture(image):
    enc = build_encoder("resnet50_1by2")
    assert enc.out_channels == [64, 128, 256, 512, 1024]
    assert enc.stem[0].out_channels == 64 and enc.stem[0].kernel_size == (7, 7)
    blocks = [[m for m in stage if isinstance(m, Bottleneck)] for stage in enc.stages]
    assert [len(b) for b in blocks] == [3, 4, 6, 3]
    assert sum(isinstance(m, Bottleneck) for m in enc.modules()) == 16
    assert [b[0].conv2.out_channels for b in blocks] == [32, 64, 128, 256]  # bottleneck widths
    features = enc(image)
    assert [tuple(f.shape[1:]) for f in features] == [
        (c, H // s, W // s) for c, s in zip(enc.out_channels, (2, 4, 8, 16, 32))
    ]


def test_param_counts_match_resnet_references():
    # The generic trunk at full width must reproduce torchvision's counts (fc excluded): this pins the
    # block layout; ResNet50-1by2 is then about a quarter of ResNet50 (the stem keeps 64 channels).
    full50 = n_params(ResNetEncoder("bottleneck", (3, 4, 6, 3), (64, 128, 256, 512), 64))
    full18 = n_params(ResNetEncoder("basic", (2, 2, 2, 2), (64, 128, 256, 512), 64))
    assert full50 == 23_508_032
    assert full18 == 11_176_512
    half50 = n_params(build_encoder("resnet50_1by2"))
    assert half50 == 5_902_528
    assert 0.24 < half50 / full50 < 0.27
    assert n_params(build_encoder("resnet18_small")) < 1_000_000


def test_width_mult_and_zero_init_residual():
    enc = build_encoder("resnet18_small", width_mult=2.0)
    assert enc.out_channels == [32, 32, 64, 128, 256]
    last_bns = [m.last_bn.weight for m in enc.modules() if hasattr(m, "last_bn")]
    assert len(last_bns) == 8 and all(bool((w == 0).all()) for w in last_bns)


# --- PoseNet -------------------------------------------------------------------------------------------


def test_posenet_identity_at_init(image):
    T, vec = PoseNet()(image, torch.rand_like(image))
    assert T.shape == (2, 4, 4) and vec.shape == (2, 6)
    assert torch.equal(T, torch.eye(4).expand(2, 4, 4))
    assert torch.equal(vec, torch.zeros(2, 6))


def test_posenet_any_size_and_output_scale():
    net = PoseNet(translation_scale=2.0, rotation_scale=0.05, batch_norm=True)
    torch.nn.init.ones_(net.out.bias)
    _, vec = net(torch.rand(3, 3, 50, 70), torch.rand(3, 3, 50, 70))
    torch.testing.assert_close(vec, torch.tensor([2.0, 2.0, 2.0, 0.05, 0.05, 0.05]).expand(3, 6))


def test_posenet_gradients_flow_after_zero_init(image):
    net = PoseNet()
    prev = torch.rand_like(image)

    def loss_fn():
        T, _ = net(image, prev)
        return (T[:, :3, 3] - torch.tensor([0.1, 0.0, 1.0])).square().sum() + T[:, 0, 1].sum()

    loss_fn().backward()
    assert net.out.weight.grad.abs().sum() > 0 and net.out.bias.grad.abs().sum() > 0
    # Rotation outputs get gradient too (through the axis-angle at exactly zero).
    assert net.out.bias.grad[3:].abs().sum() > 0
    torch.optim.SGD(net.parameters(), lr=0.1).step()  # breaks the zero init
    net.zero_grad()
    loss_fn().backward()
    dead = [n for n, p in net.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert not dead


# --- errors --------------------------------------------------------------------------------------------


def test_bad_names_list_the_options():
    with pytest.raises(ValueError, match="resnet18_small.*resnet50_1by2"):
        DepthNet(encoder="resnet101")
    with pytest.raises(ValueError, match="bilinear.*skip_conv"):
        NormalNet(decoder="deconv")
    with pytest.raises(ValueError, match="scales"):
        DepthNet("resnet18_small", scales=(0, 5))
    with pytest.raises(ValueError, match="min_inv_depth"):
        DepthNet("resnet18_small", min_inv_depth=1.0, max_inv_depth=0.5)
    with pytest.raises(ValueError, match="decoder_channels"):
        DepthNet("resnet18_small", "bilinear", decoder_channels=(8, 8, 8, 8, 8))


@pytest.mark.parametrize(
    "x",
    [
        torch.rand(3, H, W),
        torch.rand(1, 4, H, W),
        torch.rand(1, 1, H, W),
        torch.ones(1, 3, H, W, dtype=torch.uint8),
    ],
)
def test_bad_inputs_raise(x):
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        DepthNet("resnet18_small")(x)
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        PoseNet()(x, x)


def test_posenet_mismatched_frames():
    with pytest.raises(ValueError, match="same shape"):
        PoseNet()(torch.rand(1, 3, H, W), torch.rand(1, 3, H, W + 32))


@pytest.mark.parametrize(
    "module",
    [
        selfsup_geo.models.resnet,
        selfsup_geo.models.decoder,
        selfsup_geo.models.depth_normal,
        selfsup_geo.models.pose,
    ],
)
def test_docstring_examples(module):
    result = doctest.testmod(module, extraglobs={"torch": torch})
    assert result.failed == 0


@pytest.mark.parametrize("channels_last", [False, True])
def test_cat_channels_is_torch_cat_with_gradients_in_each_inputs_layout(channels_last):
    from selfsup_geo.models.common import cat_channels

    fmt = torch.channels_last if channels_last else torch.contiguous_format
    a = torch.randn(2, 3, 5, 7, dtype=torch.float64).contiguous(memory_format=fmt).requires_grad_()
    b = torch.randn(2, 4, 5, 7, dtype=torch.float64).contiguous(memory_format=fmt).requires_grad_()
    out = cat_channels([a, b])
    assert torch.equal(out, torch.cat([a, b], 1))
    assert torch.autograd.gradcheck(lambda x, y: cat_channels([x, y]), (a, b))
    grad = torch.randn(2, 7, 5, 7, dtype=torch.float64).contiguous(memory_format=fmt)
    out.backward(grad)
    assert torch.equal(a.grad, grad[:, :3]) and torch.equal(b.grad, grad[:, 3:])
    assert a.grad.is_contiguous(memory_format=fmt) and b.grad.is_contiguous(memory_format=fmt)
