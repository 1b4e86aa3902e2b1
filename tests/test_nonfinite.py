"""The non-finite guard (skip or stop, naming the term), and finite losses and gradients of the whole composite and
module for degenerate inputs (the per-term cases are in test_losses.py)."""

import json
import logging
import math
from pathlib import Path

import lightning as L
import pytest
import torch
from hydra.utils import instantiate
from lightning.pytorch.callbacks import Callback
from torch.utils.data import DataLoader, TensorDataset

from selfsup_geo.config import compose
from selfsup_geo.geometry import pose_vec_to_mat
from selfsup_geo.lightning import SelfSupGeoModule
from selfsup_geo.lightning.reliability import NonFiniteError, NonFiniteGuard
from selfsup_geo.losses import CompositeOutput
from selfsup_geo.train import train

pytestmark = pytest.mark.usefixtures("one_thread")


class ProbeModule(SelfSupGeoModule):
    """The module with one extra loss term, ``probe``: 0 with a zero gradient, except at the chosen optimiser
    steps (``trainer.global_step`` values), where its value is NaN (``nan_steps``) or its value is 0 but its
    gradient is infinite (``bad_grad_steps``: d sqrt(u)/du at u = 0)."""

    def __init__(self, *args, nan_steps=(), bad_grad_steps=(), **kwargs):
        super().__init__(*args, **kwargs)
        self.nan_steps, self.bad_grad_steps = set(nan_steps), set(bad_grad_steps)

    def extra_losses(self, inputs):
        x = inputs["inv_depth"]
        step = self.trainer.global_step if self._trainer is not None and self.training else -1
        if step in self.nan_steps:
            return {"probe": x.mean() * float("nan")}
        if step in self.bad_grad_steps:
            return {"probe": torch.sqrt(x - x.detach()).mean()}
        return {"probe": 0.0 * x.mean()}


class Poison(Callback):
    """Fill the batch's images with NaN at one step (before the forward pass)."""

    def __init__(self, step):
        self.step = step

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_step == self.step:
            for key in ("image", "image_stereo", "image_prev"):  # every image the loss reads
                batch[key].fill_(float("nan"))


class RecordSteps(Callback):
    """Per optimiser step: did the weights, the Adam moments and the buffers change?"""

    def __init__(self):
        self.changed, self.adam_changed, self.buffers_changed, self.before = {}, {}, {}, {}

    @staticmethod
    def _adam(trainer):
        return [s["exp_avg"].clone() for s in trainer.optimizers[0].state.values()]

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        self.step = trainer.global_step
        self.params = [p.detach().clone() for p in pl_module.parameters()]
        self.buffers = [b.detach().clone() for b in pl_module.buffers() if b.is_floating_point()]
        self.adam = self._adam(trainer)
        self.before[self.step] = {k: v.clone() for k, v in pl_module.state_dict().items()}

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        params = list(pl_module.parameters())
        self.changed[self.step] = any(not torch.equal(a, b) for a, b in zip(self.params, params))
        adam = self._adam(trainer)
        self.adam_changed[self.step] = len(adam) != len(self.adam) or any(
            not torch.equal(a, b) for a, b in zip(self.adam, adam))
        buffers = [b for b in pl_module.buffers() if b.is_floating_point()]
        self.buffers_changed[self.step] = any(not torch.equal(a, b) for a, b in zip(self.buffers, buffers))
        self.buffers_finite = all(torch.isfinite(b).all() for b in buffers)


def _config(out, max_steps, *extra):
    return compose([
        f"paths.output_dir={out}", "data.height=32", "data.width=96", "data.batch_size=1", "data.num_train=4",
        "data.num_val=1", "data.num_workers=0", "model.loss_scales=1", "callbacks.progress_bar=null",
        "callbacks.model_summary=null", "callbacks.model_checkpoint=null", "logger=none", "test=false",
        "validate_untrained=false", "trainer.val_check_interval=1000", "trainer.num_sanity_val_steps=0",
        "+trainer.enable_progress_bar=false", f"trainer.max_steps={max_steps}",
        "model._target_=test_nonfinite.ProbeModule", *extra])


def test_skip_leaves_weights_and_optimiser_state_of_the_bad_step_untouched(tmp_path, caplog):
    recorder = RecordSteps()
    with caplog.at_level(logging.WARNING, logger="selfsup_geo"):
        metrics = train(_config(tmp_path, 4, "+model.nan_steps=[2]"), extra_callbacks=[recorder])
    assert recorder.changed == {0: True, 1: True, 2: False, 3: True}
    assert recorder.adam_changed == {0: True, 1: True, 2: False, 3: True}
    assert metrics["train/nonfinite_skipped"] == 1 and metrics["train/global_step"] == 4
    assert "step 3 " in caplog.text and "non-finite loss term(s) 'probe'" in caplog.text
    assert "photometric=" in caplog.text  # the finite terms' values are listed too


def test_poisoned_batch_is_skipped_and_batchnorm_statistics_restored(tmp_path, caplog):
    recorder = RecordSteps()
    with caplog.at_level(logging.WARNING, logger="selfsup_geo"):
        metrics = train(_config(tmp_path, 3), extra_callbacks=[recorder, Poison(step=1)])
    assert recorder.changed == {0: True, 1: False, 2: True}
    assert recorder.buffers_changed[0] and not recorder.buffers_changed[1]  # BN statistics: put back
    assert recorder.buffers_finite
    assert metrics["train/nonfinite_skipped"] == 1
    assert "'photometric'" in caplog.text


def test_stop_saves_the_state_from_before_the_bad_step_and_names_the_term(tmp_path):
    recorder = RecordSteps()
    with pytest.raises(NonFiniteError) as err:
        train(_config(tmp_path, 5, "+model.nan_steps=[1]", "nonfinite.action=stop"), extra_callbacks=[recorder])
    message = str(err.value)
    ckpt = tmp_path / "checkpoints" / "nonfinite-step0000002.ckpt"
    assert "step 2 " in message and "'probe'" in message and str(ckpt) in message
    state = torch.load(ckpt, weights_only=False)
    assert state["global_step"] == 2
    for key, value in recorder.before[1].items():  # the weights when the bad step began
        assert torch.equal(state["state_dict"][key], value), key
    assert state["callbacks"]["NonFiniteGuard"]["skipped"] == 1


def test_a_bad_gradient_with_a_finite_loss_is_traced_to_its_term(tmp_path):
    with pytest.raises(NonFiniteError, match=r"finite loss but non-finite gradient of term\(s\) 'probe'"):
        train(_config(tmp_path, 3, "+model.bad_grad_steps=[0]", "nonfinite.action=stop"))


def test_too_many_skips_in_a_row_stop_the_run(tmp_path):
    with pytest.raises(NonFiniteError, match="2 non-finite steps in a row"):
        train(_config(tmp_path, 6, "+model.nan_steps=[1,2,3,4,5]", "nonfinite.max_consecutive_skips=2"))


def test_bad_guard_option_is_a_config_error(tmp_path):
    from selfsup_geo.train import ConfigError

    with pytest.raises(ConfigError, match=r"nonfinite.action must be 'skip', 'stop' or 'off', got 'ignore'"):
        train(_config(tmp_path, 1, "nonfinite.action=ignore"))


class TinyNaNOnRankOne(L.LightningModule):
    """A linear model whose loss is NaN on rank 1 only, at global step 1; records per step whether its weight
    changed and writes that to ``<folder>/rank<r>.json`` at the end."""

    def __init__(self, folder):
        super().__init__()
        self.lin, self.folder, self.changed = torch.nn.Linear(1, 1), str(folder), {}

    def training_step(self, batch, batch_idx):
        self.before = self.lin.weight.detach().clone()
        loss = self.lin(batch[0]).pow(2).mean()
        if self.global_step == 1 and self.global_rank == 1:
            loss = loss * float("nan")
        self.last_train_output = CompositeOutput(loss.detach(), {"tiny": loss.detach()}, {"tiny": loss.detach()})
        return loss

    def on_train_batch_end(self, outputs, batch, batch_idx):
        self.changed[self.global_step] = not torch.equal(self.before, self.lin.weight)

    def on_train_end(self):
        Path(self.folder, f"rank{self.global_rank}.json").write_text(
            json.dumps({"changed": self.changed, "weight": self.lin.weight.item()}))

    def configure_optimizers(self):
        return torch.optim.Adam(self.parameters(), lr=0.1)


def test_under_ddp_a_nan_on_one_rank_skips_the_step_on_every_rank(tmp_path):
    guard = NonFiniteGuard(action="skip")
    data = DataLoader(TensorDataset(torch.rand(8, 1)), batch_size=2)
    trainer = L.Trainer(strategy="ddp_spawn", accelerator="cpu", devices=2, max_steps=3, logger=False,
                        enable_progress_bar=False, enable_model_summary=False, enable_checkpointing=False,
                        callbacks=[guard])
    trainer.fit(TinyNaNOnRankOne(tmp_path), train_dataloaders=data)
    ranks = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)]
    for rank in ranks:  # steps counted after the step: the bad one (global_step 1 -> 2) left the weight alone
        assert rank["changed"] == {"1": True, "2": False, "3": True}
    assert ranks[0]["weight"] == ranks[1]["weight"]  # the ranks stayed in step


# ---- finite for degenerate inputs: the composite at several scales, and the module with its nets -------------


@pytest.fixture(scope="module")
def module_and_batch():
    cfg = compose(["paths.output_dir=/unused", "data.height=32", "data.width=96", "data.batch_size=2",
                   "data.num_workers=0", "model.loss_scales=3"])
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))
    datamodule = instantiate(cfg.data)
    batch = next(iter(datamodule.val_dataloader()))
    return model, batch


def _predictions(batch, inv_depth, pose_vec, normals=None):
    B, _, H, W = batch["image"].shape
    inv = torch.full((B, 1, H, W), float(inv_depth))
    n = torch.tensor([0.0, 0.0, -1.0])[None, :, None, None].expand(B, 3, H, W) if normals is None else normals
    leaves = {"inv_depth": inv.clone(), "inv_depth_prev": inv.clone(), "normals": n.clone(),
              "normals_prev": n.clone(), "pose_vec": torch.tensor([pose_vec] * B)}
    leaves = {k: v.requires_grad_(True) for k, v in leaves.items()}
    return leaves


CASES = {
    # name: (batch change, inverse depth, pose [t, omega])
    "no_texture": ({"image": 0.5, "image_stereo": 0.5, "image_prev": 0.5}, 0.1,
                   [0.0, 0.0, -0.5, 0.0, 0.0, 0.0]),
    "all_invalid": ({"T_stereo_baseline": 1e5}, 0.1, [0.0, 0.0, -1e4, 0.0, 0.0, 0.0]),
    "extreme_pose": ({}, 1e3, [50.0, -80.0, 30.0, 0.0, 0.0, math.pi]),
    "zero_inverse_depth": ({}, 0.0, [0.0, 0.0, -0.5, 0.0, 0.0, 0.0]),
    "black_images": ({"image": 0.0, "image_stereo": 0.0, "image_prev": 0.0}, 1.0,
                     [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
}


def _degenerate_batch(batch, change):
    batch = {k: v.clone() for k, v in batch.items()}
    for key, value in change.items():
        if key == "T_stereo_baseline":
            batch["T_stereo"][:, 0, 3] = -value
        else:
            batch[key].fill_(value)
    return batch


@pytest.mark.parametrize("case", CASES)
def test_full_composite_at_three_scales_is_finite_with_finite_gradients(module_and_batch, case):
    model, batch = module_and_batch
    change, inv_depth, pose = CASES[case]
    batch = _degenerate_batch(batch, change)
    leaves = _predictions(batch, inv_depth, pose)
    predictions = {"inv_depth": [leaves["inv_depth"]], "inv_depth_prev": [leaves["inv_depth_prev"]],
                   "normals": [leaves["normals"]], "normals_prev": [leaves["normals_prev"]],
                   "T_t_to_prev": pose_vec_to_mat(leaves["pose_vec"])}
    # the pyramid levels below the finest, as the module makes them from a single-scale net
    from selfsup_geo.lightning.module import _pyramid

    size = batch["image"].shape[-2:]
    for key in ("inv_depth", "inv_depth_prev"):
        predictions[key] = _pyramid(predictions[key][0], size, 3)
    for key in ("normals", "normals_prev"):
        predictions[key] = _pyramid(predictions[key][0], size, 3, renormalise=True)
    out = model.compute_loss(batch, predictions)
    assert set(out.raw) == set(model.loss.terms)
    assert torch.isfinite(out.total), {k: float(v) for k, v in out.raw.items()}
    if case == "all_invalid":  # the case is what it says: no pixel warps into view, so the warp terms are 0
        assert out.raw["photometric"] == out.raw["depth_temporal"] == out.raw["normal_temporal"] == 0
    out.total.backward()
    for key, leaf in leaves.items():
        assert leaf.grad is not None and torch.isfinite(leaf.grad).all(), key


@pytest.mark.parametrize("case", ["no_texture", "all_invalid", "black_images"])
def test_module_training_step_is_finite_with_finite_parameter_gradients(module_and_batch, case):
    model, batch = module_and_batch
    batch = _degenerate_batch(batch, CASES[case][0])
    model.zero_grad()
    loss = model.training_step(batch, 0)
    assert torch.isfinite(loss)
    assert all(torch.isfinite(v) for v in model.last_train_output.raw.values())
    loss.backward()
    for name, p in model.named_parameters():
        if p.grad is not None:
            assert torch.isfinite(p.grad).all(), name


def test_metrics_of_an_all_sky_batch_are_empty_not_nan(module_and_batch):
    model, batch = module_and_batch
    batch = dict(batch, depth_gt=torch.zeros_like(batch["depth_gt"]))
    with torch.no_grad():
        metrics = model.eval().geometry_metrics(batch)
    model.train()
    assert metrics == {}  # no valid pixel: nothing to average, rather than NaN in the logs
