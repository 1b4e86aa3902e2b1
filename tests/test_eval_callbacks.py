"""The protocol callbacks during training: when they run, that they compute the protocol, DDP, and their errors."""

import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from selfsup_geo.checkpoint import load_module
from selfsup_geo.config import compose
from selfsup_geo.data import SyntheticStreetDataset
from selfsup_geo.eval import DepthEvaluator, NormalEvaluator
from selfsup_geo.eval.scoring import add_depth, add_normals, model_outputs
from selfsup_geo.lightning import DepthProtocolCallback, NormalProtocolCallback
from selfsup_geo.train import train

REPO = Path(__file__).resolve().parents[1]
VAL = {"_target_": "selfsup_geo.data.SyntheticStreetDataset", "split": "val", "num_samples": 2, "height": 64,
       "width": 192}


def _direct(module, dataset):
    """The protocols computed here, outside any callback, on every item of ``dataset``."""
    depth, normals = DepthEvaluator(crop=None), NormalEvaluator()
    for i in range(len(dataset)):
        item = dataset[i]
        out = model_outputs(module, item["image"][None])[0]
        add_depth(depth, out, item)
        add_normals(normals, out, item, crop=None)
    return depth.result(), normals.result()


def test_callbacks_log_the_protocols_after_each_validation_but_not_the_sanity_check(tiny_overrides, tmp_path):
    depth_cb = DepthProtocolCallback(VAL, prefix="syn_", crop=None)  # a config: built at setup
    normal_cb = NormalProtocolCallback(SyntheticStreetDataset(**{k: v for k, v in VAL.items() if k != "_target_"}),
                                       prefix="syn_normals_", every_n_validations=2)
    cfg = compose([*tiny_overrides, "logger=none", "trainer.max_steps=2", "trainer.val_check_interval=1",
                   "trainer.num_sanity_val_steps=1", "test=false", "validate_untrained=false", "data.num_val=1",
                   "callbacks.model_checkpoint.monitor=val/syn_abs_rel"])
    metrics = train(cfg, extra_callbacks=[depth_cb, normal_cb])
    assert depth_cb.runs == 2 and normal_cb.runs == 1  # 2 validations (the sanity check excluded); every 2nd
    # What the callbacks logged at the last validation (after the last step) is the protocol on the final nets.
    module, _ = load_module(tmp_path / "checkpoints" / "last.ckpt")
    depth, normals = _direct(module, depth_cb.dataset)
    for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"):
        assert metrics[f"val/syn_{k}"] == pytest.approx(depth[k], rel=1e-4, abs=1e-6), k
    for source in ("normalnet", "from_depth"):
        for k in ("mean", "median", "a11", "a22", "a30"):
            key = f"val/syn_normals_{source}_{k}"
            assert metrics[key] == pytest.approx(normals[source][k], rel=1e-4, abs=1e-5), key
    assert list((tmp_path / "checkpoints").glob("best-*.ckpt"))  # ModelCheckpoint monitored val/syn_abs_rel


def test_items_run_under_the_precision_plugins_autocast_batch_after_batch(tmp_path):
    from hydra.utils import instantiate
    from lightning.pytorch.plugins.precision import MixedPrecision

    cfg = compose([f"paths.output_dir={tmp_path}"])
    module = instantiate(cfg.model, loss=instantiate(cfg.loss)).eval()
    cb = DepthProtocolCallback(SyntheticStreetDataset("val", 2, 32, 96), batch_size=1)

    class Trainer:  # the fields _outputs reads, with Lightning's real bf16 plugin (its context is single use)
        precision_plugin = MixedPrecision("bf16-mixed", "cpu")

    outputs = list(cb._outputs(Trainer(), module, [0, 1]))
    assert len(outputs) == 2 and all(out["depth"].dtype == torch.float32 for out, _ in outputs)


def test_every_n_epochs_and_bad_options():
    cb = DepthProtocolCallback(VAL, every_n_validations=None, every_n_epochs=2)

    class FakeTrainer:  # only the two fields the schedule reads
        current_epoch = 0

    trainer = FakeTrainer()
    assert not cb._due(trainer)
    trainer.current_epoch = 1
    assert cb._due(trainer)
    cb._last_epoch_run = 1  # ran in this epoch already: not again at its next validation
    assert not cb._due(trainer)
    with pytest.raises(ValueError, match="every_n_validations must be a positive integer"):
        DepthProtocolCallback(VAL, every_n_validations=0)
    with pytest.raises(ValueError, match="both are null"):
        DepthProtocolCallback(VAL, every_n_validations=None)
    with pytest.raises(ValueError, match="crop must be one of"):
        DepthProtocolCallback(VAL, crop="middle")


def test_a_missing_dataset_stops_training_unless_the_callback_is_optional(tmp_path, caplog):
    missing = {"_target_": "selfsup_geo.eval.Stereo2015NormalDataset", "root": str(tmp_path / "no_stereo"),
               "train_split": str(tmp_path / "train_files.txt"), "height": 64, "width": 192}
    with pytest.raises(ValueError, match=r"cannot build its dataset: .*no_stereo: KITTI stereo 2015 folder not found"):
        NormalProtocolCallback(missing).setup(None, None, "fit")
    optional = NormalProtocolCallback(missing, required=False)
    with caplog.at_level(logging.WARNING):
        optional.setup(None, None, "fit")
    assert optional.dataset is None and "NormalProtocolCallback disabled" in caplog.text


def test_ddp_shards_the_items_and_gathers_the_same_answer(tmp_path):
    """Two gloo processes score 2 and 1 of 3 items; the logged totals equal the protocol on all 3."""
    # One thread per process: two processes x 2 OpenMP threads on 2 cores make gloo's collectives 3x slower.
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""), OMP_NUM_THREADS="1")
    dataset = "{_target_:selfsup_geo.data.SyntheticStreetDataset,split:val,num_samples:3,height:64,width:192}"
    args = ["trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2", "trainer.sync_batchnorm=false",
            "trainer.max_steps=2", "trainer.val_check_interval=2", "trainer.num_sanity_val_steps=0", "test=false",
            "validate_untrained=false", f"hydra.run.dir={tmp_path}", "data.height=64", "data.width=192",
            "data.batch_size=1", "data.num_train=4", "data.num_val=2", "data.num_workers=0", "logger=none",
            "callbacks.progress_bar=null", "callbacks.model_summary=null", "callbacks.lr_monitor=null",
            (f"+callbacks.syn_depth={{_target_:selfsup_geo.lightning.DepthProtocolCallback,_recursive_:false,"
             f"prefix:syn_,crop:null,dataset:{dataset}}}")]
    out = subprocess.run([sys.executable, "-m", "selfsup_geo.train", *args], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "distributed_backend=gloo" in out.stdout + out.stderr
    logged = yaml.safe_load((tmp_path / "metrics.yaml").read_text())
    module, _ = load_module(tmp_path / "checkpoints" / "last.ckpt")
    depth, _ = _direct(module, SyntheticStreetDataset("val", 3, 64, 192))
    for k in ("abs_rel", "rmse", "a1"):
        assert logged[f"val/syn_{k}"] == pytest.approx(depth[k], rel=1e-4, abs=1e-6), k
    assert torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 2
