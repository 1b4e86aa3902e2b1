from pathlib import Path

import pytest
import torch
from _analytic import plane_sequence
from hydra.utils import instantiate
from omegaconf import OmegaConf

from selfsup_geo.losses import CompositeLoss, LossConfigError, LossTerm, TermOutput, available_terms
from selfsup_geo.losses import functional as LF

CONF = Path(__file__).resolve().parents[1] / "conf" / "loss"


@pytest.fixture(scope="module")
def inputs():
    s = plane_sequence()
    # A slightly wrong prediction so that no term is trivially zero.
    s["inv_depth"] = s["inv_depth"] * (1 + 0.03 * torch.randn_like(s["inv_depth"]))
    s["normals"] = torch.nn.functional.normalize(s["normals"] + 0.05 * torch.randn_like(s["normals"]), dim=1)
    return s


def load(name: str) -> CompositeLoss:
    return instantiate(OmegaConf.load(CONF / f"{name}.yaml"))


def test_full_config_has_the_papers_weights():
    loss = load("full")
    assert loss.weights == {"photometric": 1.0, "depth_normal": 13.0, "normal_direction": 1.0,
                            "normal_smoothness": 0.7, "depth_temporal": 1.0, "normal_temporal": 0.01}
    assert set(load("stereo_normal").weights) == {"photometric", "depth_normal", "normal_direction",
                                                  "normal_smoothness"}
    assert set(load("baseline").weights) == {"photometric", "inv_depth_smoothness"}


@pytest.mark.parametrize("name", ["full", "stereo_normal", "baseline"])
def test_total_is_the_weighted_sum_and_every_term_is_logged(name, inputs):
    loss = load(name)
    out = loss(inputs)
    assert torch.allclose(out.total, sum(loss.weights[k] * out.raw[k] for k in loss.weights))
    logged = out.log_dict("train")
    assert set(logged) == {"train/loss"} | {f"train/loss_{k}" for k in loss.weights}
    for k in loss.weights:
        assert out.raw[k] > 0, k
        assert out.maps[k].shape == (1, 1, 32, 96)


@pytest.mark.parametrize("name", sorted(p.stem for p in CONF.glob("*.yaml")))
def test_every_shipped_loss_config_builds_and_evaluates(name, inputs, tmp_path):
    from selfsup_geo.config import compose

    loss = instantiate(compose([f"loss={name}", f"paths.output_dir={tmp_path}"]).loss)  # with its defaults list
    available = {**inputs, "depth_gt": 1.0 / inputs["inv_depth"], "normals_gt": inputs["normals"]}
    missing = loss.required_inputs - set(available)
    assert not missing, f"conf/loss/{name}.yaml needs inputs no batch or prediction has: {sorted(missing)}"
    out = loss({k: available[k] for k in loss.required_inputs})
    assert torch.isfinite(out.total) and set(out.raw) == set(loss.weights)


def test_terms_match_their_functional_twins(inputs):
    out = load("full")(inputs)
    s = inputs
    assert torch.equal(out.raw["depth_normal"], LF.depth_normal_consistency(s["inv_depth"], s["normals"], s["K"],
                                                                            s["image"]))
    assert torch.equal(out.raw["normal_temporal"], LF.normal_temporal_consistency(
        s["normals"], s["normals_prev"], s["inv_depth"], s["T_t_to_prev"], s["K"]))


def test_gradients_reach_every_prediction(inputs):
    leaves = {k: inputs[k].clone().requires_grad_(True) for k in ("inv_depth", "normals", "inv_depth_prev",
                                                                  "normals_prev", "T_t_to_prev")}
    load("full")({**inputs, **leaves}).total.backward()
    for k, v in leaves.items():
        assert v.grad is not None and v.grad.abs().sum() > 0, k


def test_unknown_term_lists_the_available_ones():
    with pytest.raises(LossConfigError) as err:
        CompositeLoss({"photometric": {"weight": 1.0}, "depth_normals": {"weight": 13.0}})
    assert "depth_normals" in str(err.value)
    for name in available_terms():
        assert name in str(err.value)


def test_unknown_option_lists_the_options():
    with pytest.raises(LossConfigError, match=r"unknown option\(s\) \['gamma'\].*alpha, beta"):
        CompositeLoss({"depth_normal": {"weight": 13.0, "gamma": 2.0}})


@pytest.mark.parametrize("weight", [-1.0, "heavy", float("nan"), True])
def test_bad_weight_is_refused(weight):
    with pytest.raises(LossConfigError, match="weight must be a finite number >= 0"):
        CompositeLoss({"photometric": {"weight": weight}})


def test_missing_weight_and_missing_input_are_named(inputs):
    with pytest.raises(LossConfigError, match="'photometric' has no `weight`"):
        CompositeLoss({"photometric": {}})
    loss = CompositeLoss({"depth_temporal": {"weight": 1.0}})
    partial = {k: v for k, v in inputs.items() if k != "inv_depth_prev"}
    with pytest.raises(KeyError, match="inv_depth_prev"):
        loss(partial)


def test_same_class_twice_under_two_names_and_disabled_terms(inputs):
    loss = CompositeLoss({
        "photo_stereo": {"term": "photometric", "weight": 1.0, "temporal": False},
        "photo_temporal": {"term": "photometric", "weight": 0.5, "stereo": False},
        "normal_temporal": {"weight": 1.0, "enabled": False},
    })
    assert list(loss.weights) == ["photo_stereo", "photo_temporal"]
    out = loss(inputs)
    assert torch.allclose(out.total, out.raw["photo_stereo"] + 0.5 * out.raw["photo_temporal"])


class SecondOrderSmoothness(LossTerm):
    """A user's prior defined outside the package, reached through `_target_`."""

    def __init__(self, scale: float = 1.0):
        super().__init__()
        self.scale = scale

    def forward(self, *, inv_depth) -> TermOutput:
        d2 = inv_depth[..., 2:] - 2 * inv_depth[..., 1:-1] + inv_depth[..., :-2]
        return TermOutput(self.scale * d2.abs().mean())


def test_user_term_by_target_and_list_form(inputs):
    cfg = OmegaConf.create({
        "_target_": "selfsup_geo.losses.CompositeLoss",
        "_recursive_": False,
        "terms": [
            {"name": "photometric", "weight": 1.0},
            {"name": "second_order", "_target_": f"{__name__}.SecondOrderSmoothness", "weight": 2.0, "scale": 3.0},
        ],
    })
    loss = instantiate(cfg)
    out = loss(inputs)
    expected = SecondOrderSmoothness(3.0)(inv_depth=inputs["inv_depth"]).loss
    assert torch.allclose(out.raw["second_order"], expected)
    with pytest.raises(LossConfigError, match="cannot import"):
        CompositeLoss({"x": {"_target_": "no.such.Module", "weight": 1.0}})


def test_required_inputs_follow_the_terms_options():
    stereo_only = CompositeLoss({"photometric": {"weight": 1.0, "temporal": False}})
    assert stereo_only.required_inputs == {"image", "inv_depth", "K", "image_stereo", "T_stereo"}
    assert {"inv_depth_prev", "normals_prev", "T_t_to_prev"} <= load("full").required_inputs
    assert "normals" not in load("baseline").required_inputs
