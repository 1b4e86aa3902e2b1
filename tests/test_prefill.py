"""Filling the render cache before a stage reads it (data/prefill.py, SplitDataModule.prefill_cache): the indices a
loader will hand out, foreseen exactly and without disturbing it; fills that store what a fresh render gives and
skip what is there; a trainer's fit, validate and test that then read every sample from the cache."""

import lightning as L
import pytest
import torch
from omegaconf import OmegaConf
from test_render_cache import ROOT, assert_same
from torch.utils.data import BatchSampler, DataLoader, Dataset, RandomSampler

from selfsup_geo.data import SyntheticDataModule, SyntheticStreetDataset
from selfsup_geo.data.prefill import fill_cache, upcoming_indices
from selfsup_geo.lightning.reliability import ResumableSampler
from selfsup_geo.lightning.reliability.resume import make_resumable

H, W = 32, 96


class Indices(Dataset):
    def __init__(self, n: int) -> None:
        self.n = n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> int:
        return i


def handed_out(loader: DataLoader, num_batches: int) -> list[int]:
    out = []
    for k, batch in enumerate(loader):
        if k == num_batches:
            break
        out += [int(i) for i in batch]
    return out


@pytest.mark.parametrize("num_workers", [0, 2])
@pytest.mark.parametrize("drop_last", [False, True])
def test_upcoming_indices_of_a_shuffled_loader_with_its_own_generator(num_workers, drop_last):
    def loader():
        return DataLoader(Indices(23), batch_size=4, shuffle=True, generator=torch.Generator().manual_seed(7),
                          num_workers=num_workers, drop_last=drop_last)

    full = 5 if drop_last else 6
    for num_batches in (0, 2, full, 100):
        probe = loader()
        state = probe.generator.get_state()
        foreseen = upcoming_indices(probe, num_batches)
        assert torch.equal(probe.generator.get_state(), state)  # the loader's own generator is untouched
        assert foreseen == handed_out(probe, num_batches)  # ... and hands out exactly what was foreseen
        assert foreseen == handed_out(loader(), num_batches)
    assert len(upcoming_indices(loader(), 100)) == (20 if drop_last else 23)


def test_upcoming_indices_of_a_resumable_sampler_keep_its_epoch_and_resume_position():
    for replicas, rank in ((1, 0), (2, 1)):
        sampler = ResumableSampler(Indices(30), shuffle=True, seed=3, num_replicas=replicas, rank=rank)
        loader = DataLoader(Indices(30), batch_size=3, sampler=sampler)
        sampler.set_epoch(4)
        sampler.start = 6  # a resume two batches into epoch 4
        foreseen = upcoming_indices(loader, 3)
        assert (sampler.epoch, sampler.start) == (4, 6)
        assert len(foreseen) == 9
        assert foreseen == handed_out(loader, 3)
        sampler.set_epoch(5)
        assert upcoming_indices(loader, 2) != foreseen[:6]  # the order follows the epoch


def test_upcoming_indices_of_the_training_loader_made_resumable():
    dm = SyntheticDataModule(height=H, width=W, batch_size=2, num_train=10, num_workers=0)
    loader = make_resumable(dm.train_dataloader(), seed=0)
    assert isinstance(loader.sampler, ResumableSampler)
    foreseen = upcoming_indices(loader, 3)
    assert len(foreseen) == 6
    images = torch.cat([batch["image"] for _, batch in zip(range(3), loader)])
    assert torch.equal(images, torch.stack([dm.train_set[i]["image"] for i in foreseen]))


def test_upcoming_indices_of_sequential_and_unforeseeable_orders():
    assert upcoming_indices(DataLoader(Indices(7), batch_size=3), 2) == list(range(6))
    assert upcoming_indices(DataLoader(Indices(7), batch_size=3, shuffle=True), 2) is None  # torch's global RNG
    batches = BatchSampler(RandomSampler(Indices(7)), batch_size=3, drop_last=False)
    assert upcoming_indices(DataLoader(Indices(7), batch_sampler=batches), 2) is None
    with pytest.raises(ValueError, match="num_batches"):
        upcoming_indices(DataLoader(Indices(7), batch_size=3), -1)


@pytest.mark.parametrize("processes", [0, 2])
def test_fill_cache_stores_fresh_renders_and_skips_what_is_there(tmp_path, processes, monkeypatch):
    train = SyntheticStreetDataset("train", 6, H, W, cache_dir=tmp_path, augment=True)
    val = SyntheticStreetDataset("val", 3, H, W, cache_dir=tmp_path)
    train.fill_cache(4)  # already there before the fill
    reports = fill_cache([("training", train, [5, 1, 4, 1]), ("validation", val, range(3))], processes)
    assert (reports["training"].rendered, reports["training"].cached) == (2, 1)
    assert (reports["validation"].rendered, reports["validation"].cached) == (3, 0)
    assert train.missing_from_cache(range(6)) == [0, 2, 3]
    assert val.missing_from_cache(range(3)) == []
    fresh = SyntheticStreetDataset("train", 6, H, W, augment=True)
    fresh = {i: fresh[i] for i in (1, 4, 5)}
    monkeypatch.setattr(SyntheticStreetDataset, "render", lambda self, i: pytest.fail(f"rendered {i} again"))
    for i, sample in fresh.items():
        assert_same(train[i], sample)
    again = fill_cache([("training", train, [1, 4, 5])], processes)  # nothing left to render
    assert (again["training"].rendered, again["training"].cached, again["training"].processes) == (0, 3, 0)
    assert not list(tmp_path.rglob("*.tmp"))


def test_fill_cache_needs_a_cache(tmp_path):
    uncached = SyntheticStreetDataset("train", 2, H, W)
    with pytest.raises(ValueError, match="training: SyntheticStreetDataset has no render cache"):
        fill_cache([("training", uncached, [0])], 0)
    with pytest.raises(ValueError, match="fill_cache needs a render cache"):
        uncached.fill_cache(0)
    with pytest.raises(ValueError, match="processes"):
        fill_cache([], -1)
    with pytest.raises(IndexError, match="index 2 out of range"):
        SyntheticStreetDataset("train", 2, H, W, cache_dir=tmp_path).missing_from_cache([2])


class NoRendering(L.Callback):
    """While a stage's loop reads its splits, any render of them fails the test (num_workers=0: the loaders read
    in this process); rendering is allowed again between stages, where the next stage's fill happens."""

    @staticmethod
    def _forbid(*datasets):
        for ds in datasets:
            ds.render = lambda i, _ds=ds: pytest.fail(f"{_ds.split} sample {i} was rendered while the stage read it")

    @staticmethod
    def _allow(*datasets):
        for ds in datasets:
            ds.__dict__.pop("render", None)

    def on_train_start(self, trainer, pl_module):
        self._forbid(trainer.datamodule.train_set, trainer.datamodule.val_set)

    def on_fit_end(self, trainer, pl_module):
        self._allow(trainer.datamodule.train_set, trainer.datamodule.val_set)

    def on_test_start(self, trainer, pl_module):
        self._forbid(trainer.datamodule.test_set)

    def on_test_end(self, trainer, pl_module):
        self._allow(trainer.datamodule.test_set)


def tiny_module():
    from selfsup_geo.lightning import SelfSupGeoModule
    from selfsup_geo.losses import CompositeLoss
    from selfsup_geo.models import DepthNet, PoseNet

    return SelfSupGeoModule(DepthNet("resnet18_small"), PoseNet(), CompositeLoss({"photometric": {"weight": 1.0}}))


def test_a_trainer_reads_every_sample_of_fit_validate_and_test_from_the_filled_cache(tmp_path):
    dm = SyntheticDataModule(height=H, width=W, batch_size=2, num_train=12, num_val=3, num_test=3, num_workers=0,
                             cache_dir=tmp_path / "cache", prefill=True, prefill_workers=2)
    trainer = L.Trainer(accelerator="cpu", max_steps=2, val_check_interval=2, limit_val_batches=1,
                        num_sanity_val_steps=0, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, callbacks=[NoRendering()],
                        default_root_dir=tmp_path)
    model = tiny_module()
    trainer.fit(model, datamodule=dm)
    # Two steps of batch 2: four training samples; one validation batch of 2.
    assert len(list(dm.train_set.cache.directory.glob("*.zip"))) == 4
    assert dm.val_set.missing_from_cache(range(3)) == [2]
    trainer.test(model, datamodule=dm)
    assert dm.test_set.missing_from_cache(range(3)) == []


def test_prefill_options_are_checked_and_the_config_turns_it_on(tmp_path):
    with pytest.raises(ValueError, match="prefill must be true or false"):
        SyntheticDataModule(prefill="yes")
    with pytest.raises(ValueError, match="prefill_workers must be a non-negative integer"):
        SyntheticDataModule(prefill=True, prefill_workers=-1)
    cfg = OmegaConf.load(ROOT / "conf" / "data" / "synthetic.yaml")
    assert cfg.prefill is True and cfg.prefill_workers is None
    dm = SyntheticDataModule(height=H, width=W, num_workers=0, prefill=True)  # no cache: nothing to fill
    dm.trainer = L.Trainer(accelerator="cpu", max_steps=1, logger=False, enable_checkpointing=False)
    assert dm.prefill_cache("fit") == {}
