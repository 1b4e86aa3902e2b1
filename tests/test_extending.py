"""Adding a prior the two documented ways (docs/extending.md): a loss term plus one YAML file, or a subclass."""

import math
from pathlib import Path

import torch
from user_prior.second_order import SecondOrderSmoothness, second_order_smoothness

from selfsup_geo.config import compose
from selfsup_geo.train import train

USER_CONF = Path(__file__).parent / "user_prior" / "conf"


def test_second_order_prior_is_zero_on_slanted_planes():
    v, u = torch.meshgrid(torch.arange(16.0), torch.arange(24.0), indexing="ij")
    plane = (0.1 + 0.01 * u + 0.02 * v)[None, None]
    image = torch.rand(1, 3, 16, 24)
    assert second_order_smoothness(plane, image) < 1e-6
    assert second_order_smoothness(plane + 0.01 * torch.rand_like(plane), image) > 1e-4


def test_new_loss_term_plus_one_yaml_file(tiny_overrides):
    cfg = compose([f"hydra.searchpath=[file://{USER_CONF}]", "loss=second_order", "debug=fast_dev_run",
                   *tiny_overrides])
    metrics = train(cfg)
    assert math.isfinite(metrics["train/loss_second_order"]) and metrics["train/loss_second_order"] > 0
    assert {k for k in metrics if k.startswith("train/loss_")} == {"train/loss_photometric",
                                                                       "train/loss_second_order"}
    assert SecondOrderSmoothness.term_name == "second_order_smoothness"


def test_subclass_adds_a_prior(tiny_overrides):
    cfg = compose(["model._target_=user_prior.second_order.SecondOrderModule", "+model.second_order_weight=2.0",
                   "loss=baseline", "debug=fast_dev_run", *tiny_overrides])
    metrics = train(cfg)
    assert metrics["train/loss_second_order"] > 0
    parts = sum(v for k, v in metrics.items() if k.startswith("train/loss_"))
    assert math.isclose(metrics["train/loss"], parts, rel_tol=1e-5)
