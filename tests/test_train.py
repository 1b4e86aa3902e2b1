"""The trainer end to end: configs compose, every loss runs, sweeps, overfitting, resuming, DDP, bf16."""

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from selfsup_geo.config import compose
from selfsup_geo.data import finish_images
from selfsup_geo.train import train

REPO = Path(__file__).resolve().parents[1]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["HYDRA_FULL_ERROR"] = "0"
    return env


def _run(args, cwd, timeout=600):
    return subprocess.run([sys.executable, "-m", "selfsup_geo.train", *args], check=False, cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("loss", ["full", "stereo_normal", "baseline", "supervised", "true_normals",
                                  "photometric_only"])
def test_fast_dev_run_for_each_loss(loss, tiny_overrides):
    cfg = compose([f"loss={loss}", "debug=fast_dev_run", *tiny_overrides])
    metrics = train(cfg)
    assert math.isfinite(metrics["train/loss"])
    expected_terms = set(cfg.loss.terms)
    assert {k.removeprefix("train/loss_") for k in metrics if k.startswith("train/loss_")} == expected_terms
    assert math.isfinite(metrics["val/abs_rel"])


@pytest.mark.parametrize("loss, has_truth", [("full", False), ("supervised", True)])
def test_training_batches_carry_the_truth_at_t_only_for_a_loss_that_reads_it(loss, has_truth, tiny_overrides):
    """data.train_ground_truth=auto: the paper's terms train without depth_gt / normals_gt in the batch, the
    supervised bound with them; validation has them either way."""
    import lightning as L

    seen = {}

    class Keys(L.Callback):
        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
            seen.setdefault("train", set(batch))

        def on_validation_batch_start(self, trainer, pl_module, batch, batch_idx, dataloader_idx=0):
            seen.setdefault("val", set(batch))

    cfg = compose([f"loss={loss}", "debug=fast_dev_run", *tiny_overrides])
    assert cfg.data.train_ground_truth == "auto"
    train(cfg, extra_callbacks=[Keys()])
    assert ({"depth_gt", "normals_gt"} <= seen["train"]) is has_truth
    assert {"depth_gt", "normals_gt"} <= seen["val"]
    assert "image_stereo" in seen["train"] and "K" in seen["train"]


def test_main_job_writes_its_run_directory(tiny_overrides, tmp_path):
    cfg = compose(["trainer.max_steps=4", "trainer.val_check_interval=2", "callbacks.last_checkpoint.every_n_train_steps=2",
                   *tiny_overrides])
    metrics = train(cfg)
    for name in ("config_resolved.yaml", "metrics.yaml", "checkpoints/last.ckpt", "csv/metrics.csv"):
        assert (tmp_path / name).is_file(), name
    assert list((tmp_path / "checkpoints").glob("best-*.ckpt"))
    assert list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))
    assert "test/abs_rel" in metrics and math.isfinite(metrics["test/abs_rel"])
    assert not any(k.startswith("test/loss") for k in metrics)  # data.test_loss=false: the scored view only
    assert math.isfinite(metrics["untrained/abs_rel"])  # the untrained net, validated before training
    ckpt = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=False)
    assert ckpt["selfsup_geo_config"]["model"]["depth_net"]["encoder"] == "resnet18_small"


def test_multirun_sweep_gives_one_directory_per_job(tmp_path):
    out = _run(["-m", "loss=full,baseline", "debug=fast_dev_run", f"hydra.sweep.dir={tmp_path}",
                "data.height=64", "data.width=192", "data.batch_size=1", "data.num_train=2", "data.num_val=1",
                "callbacks.progress_bar=null", "callbacks.model_summary=null"], cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    jobs = sorted(p.name for p in tmp_path.iterdir() if p.is_dir())
    assert len(jobs) == 2 and any("loss=full" in j for j in jobs) and any("loss=baseline" in j for j in jobs)
    for job in jobs:
        assert (tmp_path / job / "config_resolved.yaml").is_file()


def test_unknown_group_option_lists_the_options(tmp_path):
    out = _run(["loss=fulll"], cwd=tmp_path, timeout=120)
    assert out.returncode != 0
    assert "loss/fulll" in out.stderr and "baseline" in out.stderr and "stereo_normal" in out.stderr


def test_missing_required_key_is_named(tmp_path):
    out = _run(["model.depth_net=???", "debug=fast_dev_run"], cwd=tmp_path, timeout=120)
    assert out.returncode != 0
    assert "model.depth_net" in out.stderr and "Traceback" not in out.stderr


def test_overfitting_one_batch_drives_photometric_loss_and_depth_error_down(tiny_overrides):
    # The full loss with L_N's target detached and L_DN at 1.5: in the shipped (Depth-VO-Feat) units the paper's
    # weights stop depth learning at this size (docs/benchmarks.md, benchmarks/overfit_one_batch.py); this is the
    # measured weighting under which the six terms train, which is what this test is about.
    cfg = compose(["debug=overfit", "trainer.max_steps=80", "trainer.val_check_interval=80",
                   "trainer.log_every_n_steps=1", "model/scheduler=none", "loss=full", "test=false",
                   "loss.terms.normal_direction.detach_target=true", "loss.terms.depth_normal.weight=1.5",
                   "data.batch_size=2", "seed=0", *tiny_overrides])
    from hydra.utils import instantiate

    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    batch = finish_images(next(iter(datamodule.train_dataloader())))
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))

    def evaluate():
        model.eval()
        with torch.no_grad():
            out = model.compute_loss(batch, model.predict_geometry(batch))
            metrics = model.geometry_metrics(batch)
        model.train()
        return out.raw["photometric"].item(), metrics["abs_rel"]

    photo0, abs_rel0 = evaluate()
    optimizer = model.configure_optimizers()
    for _ in range(80):  # 64x192: photometric 0.48x, abs_rel 0.22x of the start by step 80 (0.45x, 0.17x at 150)
        optimizer.zero_grad()
        model.compute_loss(batch, model.predict_geometry(batch)).total.backward()
        optimizer.step()
    photo1, abs_rel1 = evaluate()
    assert photo1 < 0.6 * photo0, (photo0, photo1)
    assert abs_rel1 < 0.6 * abs_rel0, (abs_rel0, abs_rel1)


def test_resuming_continues_from_the_checkpoint_step(tiny_overrides, tmp_path):
    common = ["callbacks.last_checkpoint.every_n_train_steps=3", "trainer.val_check_interval=3",
              "test=false", "model.scheduler.milestones=[4]", *tiny_overrides]
    first = compose(["trainer.max_steps=3", *common])
    train(first)
    ckpt = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=False)
    assert ckpt["global_step"] == 3
    saved_adam_step = next(iter(ckpt["optimizer_states"][0]["state"].values()))["step"]

    from lightning.pytorch.callbacks import Callback

    class RecordStart(Callback):
        def on_train_start(self, trainer, pl_module):
            self.start_step = trainer.global_step
            opt = trainer.optimizers[0]
            self.adam_step = float(next(iter(opt.state.values()))["step"])  # a copy: Adam steps it in place
            self.sched_epoch = trainer.lr_scheduler_configs[0].scheduler.last_epoch

    recorder = RecordStart()
    second = compose(["trainer.max_steps=6", f"ckpt_path={tmp_path / 'checkpoints' / 'last.ckpt'}", *common])
    train(second, extra_callbacks=[recorder])
    assert recorder.start_step == 3
    assert float(recorder.adam_step) == float(saved_adam_step) == 3.0
    assert recorder.sched_epoch == 3
    final = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=False)
    assert final["global_step"] == 6
    assert final["lr_schedulers"][0]["last_epoch"] == 6
    assert final["optimizer_states"][0]["param_groups"][0]["lr"] == pytest.approx(1e-4)  # milestone at 4


def test_ddp_on_cpu_with_two_processes(tmp_path):
    out = _run(["trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2", "trainer.sync_batchnorm=false",
                "trainer.max_steps=2", "trainer.val_check_interval=2", "test=false",
                f"hydra.run.dir={tmp_path}", "data.height=64", "data.width=192", "data.batch_size=1",
                "data.num_train=4", "data.num_val=2", "data.num_workers=0",
                "callbacks.progress_bar=null", "callbacks.model_summary=null"], cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    text = out.stdout + out.stderr
    assert "Starting with 2 processes" in text and "distributed_backend=gloo" in text
    ckpt = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=False)
    assert ckpt["global_step"] == 2


def test_bf16_mixed_precision_on_cpu_gives_finite_losses(tiny_overrides):
    cfg = compose(["trainer.precision=bf16-mixed", "trainer.max_steps=3", "trainer.val_check_interval=3",
                   "test=false", *tiny_overrides])
    metrics = train(cfg)
    losses = {k: v for k, v in metrics.items() if "loss" in k}
    assert losses and all(math.isfinite(v) for v in losses.values()), losses


def test_experiment_configs_compose():
    paper = compose(["experiment=paper_kitti", "paths.output_dir=/tmp/unused"])
    assert (paper.data.height, paper.data.width) == (160, 608)
    assert paper.model.depth_net.encoder == "resnet50_1by2" and paper.model.depth_net.decoder == "skip_conv"
    assert paper.model.optimizer.lr == 1e-3 and list(paper.model.optimizer.betas) == [0.9, 0.999]
    assert paper.model.optimizer.eps == 1e-8 and paper.model.scheduler.factor == 0.1
    assert dict(paper.loss.terms.depth_normal)["weight"] == 13.0
    cpu = compose(["experiment=synthetic_cpu", "paths.output_dir=/tmp/unused"])
    assert cpu.trainer.accelerator == "cpu" and cpu.model.depth_net.encoder == "resnet18_small"
