"""Exact resume: the data order continues where it stopped, RNG states travel, and an interrupted run ends with
bit-identical weights to an uninterrupted one (see docs/reliability.md)."""

import json
import logging
import random
from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from torch.utils.data import DataLoader, DistributedSampler, TensorDataset, WeightedRandomSampler

from selfsup_geo.config import compose
from selfsup_geo.lightning.reliability import (
    AtomicCheckpointIO,
    ResumableDataLoader,
    ResumableSampler,
    RNGStateCheckpoint,
    make_resumable,
    resume_training_data_exactly,
)
from selfsup_geo.train import train

pytestmark = pytest.mark.usefixtures("one_thread")


# ---- the data order, through Lightning's own fit loop, with a model that only records its batches ------------


class RecordBatches(L.LightningModule):
    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(1, 1)
        self.seen: list[list[int]] = []

    def training_step(self, batch, batch_idx):
        self.seen.append(batch[0].flatten().tolist())
        return self.lin(batch[0].float()).sum()

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


class IndexData(L.LightningDataModule):
    """10 samples (their own index) in shuffled batches of 3: 4 batches per epoch, the last one short."""

    def __init__(self, resumable: bool, num_workers: int = 0):
        super().__init__()
        self.resumable, self.num_workers = resumable, num_workers

    def train_dataloader(self):
        loader = DataLoader(TensorDataset(torch.arange(10)[:, None]), batch_size=3, shuffle=True,
                            generator=torch.Generator().manual_seed(0), num_workers=self.num_workers,
                            persistent_workers=self.num_workers > 0)
        return make_resumable(loader) if self.resumable else loader


def _fit(folder, max_steps, resumable, ckpt_path=None, num_workers=0):
    model = RecordBatches()
    trainer = L.Trainer(max_steps=max_steps, max_epochs=-1, logger=False, enable_progress_bar=False,
                        enable_model_summary=False, plugins=[AtomicCheckpointIO()],
                        callbacks=[ModelCheckpoint(dirpath=folder, every_n_train_steps=1, save_top_k=0,
                                                   save_last=True)])
    trainer.fit(model, datamodule=IndexData(resumable, num_workers), ckpt_path=ckpt_path)
    return model.seen


@pytest.mark.parametrize("stop_at", [2, 4, 6], ids=["mid-epoch-0", "end-of-epoch-0", "mid-epoch-1"])
def test_resumed_run_sees_the_batches_of_an_uninterrupted_one(tmp_path, stop_at):
    uninterrupted = _fit(tmp_path / "a", 10, resumable=True)
    first = _fit(tmp_path / "b", stop_at, resumable=True)
    rest = _fit(tmp_path / "b", 10, resumable=True, ckpt_path=tmp_path / "b" / "last.ckpt")
    assert first + rest == uninterrupted
    # every sample once per epoch, and epochs in different orders
    epochs = [[i for batch in uninterrupted[e:e + 4] for i in batch] for e in (0, 4)]
    assert sorted(epochs[0]) == list(range(10)) == sorted(epochs[1])
    assert uninterrupted[:4] != uninterrupted[4:8]


def test_a_plain_dataloader_replays_the_epoch_start_on_resume(tmp_path):
    """The control: Lightning 2.6 alone restarts a plain DataLoader's epoch from a fresh iterator (so the batches
    after a mid-epoch resume repeat the epoch's first ones, and the epoch ends early)."""
    uninterrupted = _fit(tmp_path / "a", 10, resumable=False)
    first = _fit(tmp_path / "b", 6, resumable=False)
    rest = _fit(tmp_path / "b", 10, resumable=False, ckpt_path=tmp_path / "b" / "last.ckpt")
    assert first + rest != uninterrupted
    assert rest[0] == uninterrupted[0]  # epoch 0's first batch again, where epoch 1's third was due


def test_resume_with_a_persistent_worker(tmp_path):
    uninterrupted = _fit(tmp_path / "a", 7, resumable=True, num_workers=1)
    first = _fit(tmp_path / "b", 5, resumable=True, num_workers=1)
    rest = _fit(tmp_path / "b", 7, resumable=True, ckpt_path=tmp_path / "b" / "last.ckpt", num_workers=1)
    assert first + rest == uninterrupted


class PlainIndexData(L.LightningDataModule):
    """10 indices, shuffled, batches of 2: a plain loader, made resumable by ``resume_training_data_exactly``."""

    def train_dataloader(self):
        return DataLoader(TensorDataset(torch.arange(10)[:, None]), batch_size=2, shuffle=True,
                          generator=torch.Generator().manual_seed(0))


class DumpSeen(L.Callback):
    """Write each rank's batches to ``<prefix>.rank<r>.json`` (the ranks are other processes)."""

    def __init__(self, prefix):
        self.prefix = prefix

    def on_train_end(self, trainer, pl_module):
        Path(f"{self.prefix}.rank{trainer.global_rank}.json").write_text(json.dumps(pl_module.seen))


def test_under_ddp_each_rank_resumes_its_own_shard(tmp_path):
    """Two ddp_spawn processes: rank r sees DistributedSampler's shard r of each epoch (5 indices, 3 batches),
    and a run stopped after step 4 (epoch 1, batch 1) and resumed continues both shards where they stopped."""

    def fit(max_steps, tag, ckpt_path=None):
        datamodule = PlainIndexData()
        resume_training_data_exactly(datamodule)
        trainer = L.Trainer(strategy="ddp_spawn", accelerator="cpu", devices=2, max_steps=max_steps, max_epochs=-1,
                            logger=False, enable_progress_bar=False, enable_model_summary=False,
                            plugins=[AtomicCheckpointIO()],
                            callbacks=[ModelCheckpoint(dirpath=tmp_path, every_n_train_steps=1, save_top_k=0,
                                                       save_last=True), DumpSeen(tmp_path / tag)])
        trainer.fit(RecordBatches(), datamodule=datamodule, ckpt_path=ckpt_path)
        return [json.loads((tmp_path / f"{tag}.rank{r}.json").read_text()) for r in (0, 1)]

    first = fit(4, "first")
    rest = fit(6, "rest", ckpt_path=tmp_path / "last.ckpt")
    for rank in (0, 1):
        expected = []  # the reference: torch's own DistributedSampler, epoch by epoch
        for epoch in (0, 1):
            sampler = DistributedSampler(range(10), num_replicas=2, rank=rank, shuffle=True, seed=0)
            sampler.set_epoch(epoch)
            indices = list(sampler)
            expected += [indices[i:i + 2] for i in range(0, 5, 2)]
        assert first[rank] + rest[rank] == expected, rank


# ---- the loader and sampler on their own ------------------------------------------------------------------------


def test_sampler_shards_cover_the_epoch_and_start_skips_only_once():
    data = list(range(11))
    shards = [list(ResumableSampler(data, seed=3, num_replicas=2, rank=r)) for r in (0, 1)]
    assert len(shards[0]) == len(shards[1]) == 6  # padded to equal length, as DistributedSampler does
    assert set(shards[0]) | set(shards[1]) == set(data)
    sampler = ResumableSampler(data, seed=3)
    sampler.set_epoch(1)
    full = list(sampler)
    sampler.start = 4
    assert list(sampler) == full[4:]
    assert list(sampler) == full  # the skip was for one pass
    sampler.set_epoch(2)
    assert list(sampler) != full and sorted(sampler) == data


def test_loader_state_counts_handed_out_batches():
    loader = make_resumable(DataLoader(TensorDataset(torch.arange(7)), batch_size=2, shuffle=True))
    assert isinstance(loader, ResumableDataLoader) and len(loader) == 4
    it = iter(loader)
    batches = [next(it)[0].tolist() for _ in range(3)]
    assert loader.state_dict()["batches"] == 3
    other = make_resumable(DataLoader(TensorDataset(torch.arange(7)), batch_size=2, shuffle=True))
    other.load_state_dict(loader.state_dict())
    assert [b[0].tolist() for b in other] == [next(it)[0].tolist()]  # only the fourth batch is left
    assert other.state_dict()["batches"] == 4  # the position counts the skipped batches too
    assert len({i for b in batches for i in b}) == 6  # three full batches, no repeats


def test_loaders_that_cannot_be_made_resumable_are_kept_with_a_warning(caplog):
    data = TensorDataset(torch.arange(6))
    loader = DataLoader(data, batch_size=2, sampler=WeightedRandomSampler([1.0] * 6, 6))
    with caplog.at_level(logging.WARNING):
        assert make_resumable(loader) is loader
    assert "WeightedRandomSampler" in caplog.text and "will not continue" in caplog.text


def test_rng_states_round_trip_through_a_weights_only_checkpoint(tmp_path):
    callback = RNGStateCheckpoint()
    torch.save({"rng": callback.state_dict()}, tmp_path / "rng.pt")
    expected = (torch.rand(3), np.random.rand(3), random.random())
    torch.rand(5), np.random.rand(5), random.random()  # move every stream on
    callback.load_state_dict(torch.load(tmp_path / "rng.pt", weights_only=True)["rng"])
    again = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(expected[0], again[0]) and np.array_equal(expected[1], again[1])
    assert expected[2] == again[2]


# ---- the whole trainer: interrupted + resumed == uninterrupted, bit for bit ------------------------------------


def _tiny(out, max_steps, *extra):
    return compose([
        f"paths.output_dir={out}", "data.height=32", "data.width=96", "data.batch_size=1", "data.num_train=3",
        "data.num_val=1", "data.num_workers=0", "model.loss_scales=1", "callbacks.progress_bar=null",
        "callbacks.model_summary=null", "callbacks.model_checkpoint=null", "logger=none", "test=false",
        "validate_untrained=false", "trainer.val_check_interval=1000", "trainer.num_sanity_val_steps=0",
        "trainer.deterministic=true", "seed=7", "checkpoint_every_n_steps=4", f"trainer.max_steps={max_steps}",
        *extra])


def test_interrupted_and_resumed_training_ends_with_identical_weights(tmp_path):
    """3 batches per epoch; the interruption is after step 4, in the middle of epoch 1."""
    train(_tiny(tmp_path / "whole", 5))
    train(_tiny(tmp_path / "parts", 4))
    interrupted = torch.load(tmp_path / "parts" / "checkpoints" / "last.ckpt", weights_only=False)
    assert interrupted["global_step"] == 4
    assert interrupted["loops"]["fit_loop"]["state_dict"]["combined_loader"] == [
        {"epoch": 1, "batches": 1, "num_batches": 3, "seed": 0}]
    train(_tiny(tmp_path / "parts", 5, "ckpt_path=last"))
    a = torch.load(tmp_path / "whole" / "checkpoints" / "last.ckpt", weights_only=False)
    b = torch.load(tmp_path / "parts" / "checkpoints" / "last.ckpt", weights_only=False)
    assert a["global_step"] == b["global_step"] == 5
    assert a["state_dict"].keys() == b["state_dict"].keys()
    for key in a["state_dict"]:
        assert torch.equal(a["state_dict"][key], b["state_dict"][key]), key
    # the weights moved after the interruption (so equality is not trivially step 4's)
    assert any(not torch.equal(a["state_dict"][k], interrupted["state_dict"][k]) for k in a["state_dict"])
    adam_a, adam_b = a["optimizer_states"][0]["state"], b["optimizer_states"][0]["state"]
    for i in adam_a:
        assert torch.equal(adam_a[i]["exp_avg"], adam_b[i]["exp_avg"]) and adam_a[i]["step"] == adam_b[i]["step"]
    assert a["lr_schedulers"] == b["lr_schedulers"]
