"""SelfSupGeoModule pieces that the end-to-end runs do not pin down: the loss pyramid, initial depth, units."""

import pytest
import torch
from _analytic import plane_sequence

from selfsup_geo.geometry import inv_depth_to_depth
from selfsup_geo.lightning import SelfSupGeoModule
from selfsup_geo.lightning.module import _batch_at, _pyramid
from selfsup_geo.losses import CompositeLoss, PhotometricLoss
from selfsup_geo.models import DepthNet, NormalNet, PoseNet


def _module(loss_terms, loss_scales=1, normal_net=True):
    return SelfSupGeoModule(DepthNet("resnet18_small", init_inv_depth=0.05), PoseNet(),
                            CompositeLoss(loss_terms), normal_net=NormalNet("resnet18_small") if normal_net else None,
                            loss_scales=loss_scales)


def test_untrained_depth_starts_at_init_inv_depth():
    net = DepthNet("resnet18_small", min_inv_depth=0.01, max_inv_depth=2.0, init_inv_depth=0.05).eval()
    with torch.no_grad():
        for conv in net.decoder.output_convs:
            conv.weight.zero_()  # leaves the bias alone: the output is the initial inverse depth itself
        inv = net(torch.rand(2, 3, 64, 96))
    assert torch.allclose(inv, torch.full_like(inv, 0.05), atol=1e-6)
    with pytest.raises(ValueError, match="init_inv_depth"):
        DepthNet("resnet18_small", init_inv_depth=1.5)


def test_batch_at_a_coarser_level_keeps_the_geometry_exact():
    s = {k: v.float() for k, v in plane_sequence(64, 192).items()}
    coarse = _batch_at(s, (16, 48))
    assert coarse["image"].shape == (1, 3, 16, 48) and coarse["image_stereo"].shape == (1, 3, 16, 48)
    # The true inverse depth, downsampled, still explains the downsampled stereo pair.
    inv = torch.nn.functional.interpolate(s["inv_depth"], size=(16, 48), mode="area")
    term = PhotometricLoss(temporal=False)
    good = term(image=coarse["image"], inv_depth=inv, K=coarse["K"], image_stereo=coarse["image_stereo"],
                T_stereo=s["T_stereo"]).loss
    bad = term(image=coarse["image"], inv_depth=inv, K=s["K"], image_stereo=coarse["image_stereo"],
               T_stereo=s["T_stereo"]).loss  # full-resolution intrinsics at the coarse level
    assert good < 0.02 and bad > 2 * good


def test_pyramid_uses_the_nets_own_scales_or_downsamples_the_finest():
    fine = torch.rand(2, 1, 64, 96)
    levels = _pyramid(fine, (64, 96), 3)
    assert [x.shape[-2:] for x in levels] == [(64, 96), (32, 48), (16, 24)]
    own = [fine, torch.rand(2, 1, 32, 48)]
    assert _pyramid(own, (64, 96), 2)[1] is own[1]
    normals = torch.nn.functional.normalize(torch.randn(1, 3, 64, 96), dim=1)
    coarse = _pyramid(normals, (64, 96), 2, renormalise=True)[1]
    assert torch.allclose(coarse.norm(dim=1), torch.ones(1, 32, 48), atol=1e-5)


def test_loss_scales_average_the_levels_and_skip_unused_nets():
    s = {k: v.float() for k, v in plane_sequence(64, 192).items()}
    batch = {k: s[k] for k in ("image", "image_stereo", "image_prev", "K", "T_stereo")}
    model = _module({"photometric": {"weight": 1.0, "temporal": False}}, loss_scales=3, normal_net=False)
    preds = model.predict_geometry(batch)
    assert set(preds) == {"inv_depth"} and len(preds["inv_depth"]) == 3  # no t-1 frames, no pose, no normals
    out = model.compute_loss(batch, preds)
    per_level = [model.loss(_batch_at(batch, x.shape[-2:]) | {"inv_depth": x}).total for x in preds["inv_depth"]]
    assert torch.allclose(out.total, torch.stack(per_level).mean())


def test_a_loss_that_needs_normals_needs_a_normal_net():
    with pytest.raises(ValueError, match="no normal_net"):
        _module({"normal_smoothness": {"weight": 1.0}}, normal_net=False)


def test_intensity_scale_multiplies_the_photometric_error():
    s = plane_sequence(32, 96)
    args = {"image": s["image"], "inv_depth": s["inv_depth"] * 1.3, "K": s["K"], "image_stereo": s["image_stereo"],
            "T_stereo": s["T_stereo"]}
    one = PhotometricLoss(temporal=False)(**args).loss
    grey = PhotometricLoss(temporal=False, intensity_scale=255.0)(**args).loss
    assert torch.allclose(grey, 255.0 * one)
    lineage = PhotometricLoss(temporal=False, intensity_scale=1.02, channel_reduction="sum")(**args).loss
    assert torch.allclose(lineage, 3 * 1.02 * one)  # Caffe's AbsLoss counts the three channels
    with pytest.raises(ValueError, match="channel_reduction"):
        PhotometricLoss(channel_reduction="max")


def test_forward_gives_metric_depth():
    model = _module({"photometric": {"weight": 1.0}}).eval()
    with torch.no_grad():
        out = model(torch.rand(1, 3, 64, 96))
    assert torch.allclose(out["depth"], inv_depth_to_depth(out["inv_depth"]))
    assert out["normals"].shape == (1, 3, 64, 96)


def test_validation_reuses_the_training_predictions_for_the_metrics():
    s = {k: v.float() for k, v in plane_sequence(64, 96).items()}
    batch = {k: s[k] for k in ("image", "image_stereo", "image_prev", "K", "T_stereo")}
    batch["depth_gt"] = inv_depth_to_depth(s["inv_depth"])
    batch["normals_gt"] = s["normals"]
    model = _module({"photometric": {"weight": 1.0}, "depth_normal": {"weight": 1.0},
                     "normal_direction": {"weight": 1.0}}, loss_scales=2).eval()
    with torch.no_grad():
        predictions = model.predict_geometry(batch)
        reused = model.geometry_metrics(batch, predictions)
        direct = model.geometry_metrics(batch)
    assert set(reused) == set(direct) and "normals_net_mean" in reused and "abs_rel" in reused
    for key in direct:
        assert reused[key] == pytest.approx(direct[key], rel=1e-4, abs=1e-4), key
    calls = []
    model.depth_net.register_forward_hook(lambda *args: calls.append(1))
    model.log_dict = lambda *args, **kwargs: None  # no trainer attached
    with torch.no_grad():
        model._evaluate(batch, "val")
    assert len(calls) == 1  # one DepthNet pass for both the loss and the metrics


FULL_TERMS = {"photometric": {"weight": 1.0}, "depth_normal": {"weight": 0.5}, "normal_direction": {"weight": 1.0},
              "depth_temporal": {"weight": 1.0}, "normal_temporal": {"weight": 0.01}}


def test_channels_last_nets_compute_what_nchw_nets_compute():
    """The same weights in either layout: the same predictions, loss and gradients (float64, where only the
    summation order differs), the nets' weights NHWC-strided, what they hand on NCHW-contiguous; in float32 the same
    predictions and loss to oneDNN's rounding; checkpoints that load across layouts."""
    s = {k: v.double() for k, v in plane_sequence(64, 192).items()}
    batch = {k: s[k] for k in ("image", "image_stereo", "image_prev", "K", "T_stereo")}
    torch.manual_seed(0)
    nchw = _module(FULL_TERMS, loss_scales=2)
    with torch.no_grad():  # a motion off the pixel grid: at the untrained identity pose every warp lands on whole
        # pixels, where bilinear sampling has a kink and the pose gradient follows the sign of rounding errors
        nchw.pose_net.out.bias.copy_(torch.tensor([0.031, -0.017, 0.43, 0.2, -0.3, 0.1]))
    nhwc = SelfSupGeoModule(DepthNet("resnet18_small", init_inv_depth=0.05), PoseNet(), CompositeLoss(FULL_TERMS),
                            normal_net=NormalNet("resnet18_small"), loss_scales=2, channels_last=True)
    nhwc.load_state_dict(nchw.state_dict())
    weights = [p for p in nhwc.parameters() if p.dim() == 4]
    assert all(p.is_contiguous(memory_format=torch.channels_last) for p in weights)
    assert sum(not p.is_contiguous() for p in weights) > 10  # (a 1x1 kernel is both)
    float32 = [m(batch["image"].float())["depth"] for m in (nchw, nhwc)]
    torch.testing.assert_close(float32[0], float32[1], rtol=1e-4, atol=1e-5)
    outs = []
    for model in (nchw.double(), nhwc.double()):
        model.loss_in_float32 = False
        preds = model.predict_geometry(batch)
        assert all(x.is_contiguous() for v in preds.values() for x in (v if isinstance(v, list) else [v]))
        loss = model.compute_loss(batch, preds).total
        outs.append((preds, loss, torch.autograd.grad(loss, list(model.parameters()), allow_unused=True)))
    (p0, l0, g0), (p1, l1, g1) = outs
    for k in p0:
        for a, b in zip(p0[k] if isinstance(p0[k], list) else [p0[k]], p1[k] if isinstance(p1[k], list) else [p1[k]]):
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(l0, l1, rtol=1e-10, atol=0)
    assert sum(a is not None for a in g0) > 100
    for a, b in zip(g0, g1):
        if a is not None:
            torch.testing.assert_close(a, b, rtol=1e-7, atol=1e-9 * float(a.abs().max()) + 1e-15)
    nchw.load_state_dict(nhwc.state_dict())  # and back
    with pytest.raises(TypeError, match="channels_last must be true or false, got 'yes'"):
        SelfSupGeoModule(DepthNet("resnet18_small"), PoseNet(), CompositeLoss({"photometric": {"weight": 1.0}}),
                         channels_last="yes")
