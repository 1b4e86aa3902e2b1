"""Exact resume: a run resumed mid-epoch sees exactly the batches, and draws exactly the random numbers, that an
uninterrupted run would have (docs/reliability.md).

- :class:`ResumableSampler` / :class:`ResumableDataLoader` / :func:`make_resumable` /
  :func:`resume_training_data_exactly`: the training loader's place in the epoch travels in checkpoints.
- :class:`RNGStateCheckpoint`: the torch, numpy and python RNG states travel in checkpoints.
"""

from __future__ import annotations

import logging
import random
from collections.abc import Iterator, Mapping
from functools import partial
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, DistributedSampler, IterableDataset, RandomSampler, SequentialSampler

log = logging.getLogger(__name__)

__all__ = [
    "RNGStateCheckpoint",
    "ResumableDataLoader",
    "ResumableSampler",
    "make_resumable",
    "resume_training_data_exactly",
]


class ResumableSampler(DistributedSampler):
    """An epoch's order as a pure function of ``(seed, epoch)``, sharded over ``num_replicas`` ranks, that can start
    part-way into an epoch.

    The order is DistributedSampler's (``randperm`` seeded with ``seed + epoch``). Lightning calls ``set_epoch`` at
    each epoch start and leaves a DistributedSampler in place under DDP, so an uninterrupted run and a resumed one
    draw the same order for the same epoch, whatever happened in the epochs before. ``start``: how many of this
    rank's indices the next pass skips (then it is reset to 0); :class:`ResumableDataLoader` sets it on resume.
    """

    def __init__(self, dataset, shuffle: bool = True, seed: int = 0, num_replicas: int = 1, rank: int = 0,
                 drop_last: bool = False) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle, seed=int(seed) % 2**62,
                         drop_last=drop_last)
        self.start = 0

    def __iter__(self) -> Iterator[int]:
        indices = list(super().__iter__())
        start, self.start = self.start, 0
        return iter(indices[start:])


class ResumableDataLoader(DataLoader):
    """A DataLoader whose place in the epoch is saved in checkpoints and restored on resume.

    Lightning saves ``state_dict()`` of a stateful training loader in each checkpoint (``loops.fit_loop.
    state_dict.combined_loader``) and hands it to ``load_state_dict`` before iterating again. The state is the epoch
    and the number of batches handed out in it; on resume the sampler skips that many batches' worth of indices
    (nothing is loaded for them) and the epoch goes on with the next batch. Lightning fetches a sized loader's
    batches one at a time, so at a checkpoint the count equals the batches trained on in this epoch.
    Resumable with ``sampler=ResumableSampler(...)`` and a ``batch_size``; with another sampler (Lightning puts a
    SequentialSampler in for ``overfit_batches``) it is a plain DataLoader with an empty state.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._batches_done = 0  # batches handed out in the current epoch
        self._resume_at = 0  # batches the next pass starts after (set by load_state_dict)

    @property
    def resumable(self) -> bool:
        return isinstance(self.sampler, ResumableSampler) and self.batch_size is not None

    def __iter__(self):
        # A generator: nothing, not even the sampler's order, is computed before the first batch is asked for,
        # which is after Lightning's set_epoch for the epoch.
        self._batches_done, self._resume_at = self._resume_at, 0
        for batch in super().__iter__():
            self._batches_done += 1
            yield batch

    def state_dict(self) -> dict[str, int]:
        if not self.resumable:
            return {}
        return {"epoch": int(self.sampler.epoch), "batches": int(self._batches_done), "num_batches": len(self),
                "seed": int(self.sampler.seed)}

    def load_state_dict(self, state: Mapping[str, int]) -> None:
        if not state or not self.resumable:
            return
        batches, num_batches = int(state["batches"]), int(state.get("num_batches", len(self)))
        if num_batches != len(self):
            log.warning("the training set has changed since the checkpoint (%d batches per epoch then, %d now): "
                        "the resumed epoch starts from its first batch", num_batches, len(self))
            return
        if batches >= len(self):  # the epoch was complete: Lightning starts the next one from its beginning
            return
        self.sampler.set_epoch(int(state["epoch"]))  # Lightning sets the same epoch again at the epoch start
        self.sampler.start = batches * self.batch_size
        self._resume_at = batches


def _why_not_resumable(loader: Any) -> str | None:
    if type(loader) is not DataLoader:
        return f"it is a {type(loader).__name__}, not a plain torch DataLoader"
    if isinstance(loader.dataset, IterableDataset):
        return "its dataset is iterable-style"
    if loader.batch_size is None:
        return "it has a custom batch_sampler"
    sampler = loader.sampler
    if isinstance(sampler, RandomSampler):
        if sampler.replacement or sampler.num_samples != len(loader.dataset):
            return "its RandomSampler draws with replacement or a different number of samples"
        return None
    if isinstance(sampler, SequentialSampler):
        return None
    return f"it has a custom sampler ({type(sampler).__name__})"


def make_resumable(loader: Any, seed: int = 0, num_replicas: int = 1, rank: int = 0) -> Any:
    """The same loader as a :class:`ResumableDataLoader` (same dataset, batching, workers and collate function).

    A shuffled loader keeps its shuffling with the seed of its sampler's generator (else ``seed``); a loader that
    cannot be converted (custom sampler, iterable dataset, DataLoader subclass) is returned as it is, with a warning
    that a resume in the middle of an epoch will restart that epoch's order.
    """
    if isinstance(loader, ResumableDataLoader):
        return loader
    reason = _why_not_resumable(loader)
    if reason is not None:
        log.warning("the training DataLoader is kept as it is because %s: a run resumed in the middle of an epoch "
                    "will not continue that epoch's data order (give it a ResumableSampler to fix this)", reason)
        return loader
    shuffle = isinstance(loader.sampler, RandomSampler)
    if shuffle and loader.sampler.generator is not None:
        seed = loader.sampler.generator.initial_seed()
    sampler = ResumableSampler(loader.dataset, shuffle=shuffle, seed=seed, num_replicas=num_replicas, rank=rank)
    # A private generator for the workers' base seed, so that making an iterator never draws from torch's global
    # RNG (a resumed run makes its first one at another point of that stream than an uninterrupted run).
    generator = loader.generator if loader.generator is not None else torch.Generator().manual_seed(int(seed))
    return ResumableDataLoader(
        loader.dataset, batch_size=loader.batch_size, sampler=sampler, num_workers=loader.num_workers,
        collate_fn=loader.collate_fn, pin_memory=loader.pin_memory, drop_last=loader.drop_last,
        timeout=loader.timeout, worker_init_fn=loader.worker_init_fn,
        multiprocessing_context=loader.multiprocessing_context, generator=generator,
        prefetch_factor=loader.prefetch_factor, persistent_workers=loader.persistent_workers,
        pin_memory_device=loader.pin_memory_device, in_order=loader.in_order,
    )


def resume_training_data_exactly(datamodule: L.LightningDataModule, seed: int = 0) -> None:
    """Make ``datamodule.train_dataloader()`` return a :class:`ResumableDataLoader` (via :func:`make_resumable`).

    Works for any datamodule whose training loader is a plain DataLoader with a random or sequential sampler; the
    shards follow the trainer's world size and rank (DDP).
    """
    # A partial of a module-level function, not a closure: ddp_spawn pickles the datamodule.
    datamodule.train_dataloader = partial(_resumable_train_dataloader, datamodule, datamodule.train_dataloader, seed)


def _resumable_train_dataloader(datamodule: L.LightningDataModule, original, seed: int):
    trainer = datamodule.trainer
    replicas, rank = (trainer.world_size, trainer.global_rank) if trainer is not None else (1, 0)
    return make_resumable(original(), seed=seed, num_replicas=replicas, rank=rank)


class RNGStateCheckpoint(L.Callback):
    """Save torch (CPU and CUDA), numpy and python RNG states in checkpoints; restore them on resume.

    Lightning restores model, optimiser, scheduler and loop states but not the global RNGs, so without this a
    resumed run's random draws (dropout, random augmentation in the main process) differ from an uninterrupted
    run's. Stored as tensors and plain numbers, so a checkpoint still loads with ``weights_only=True``. Under DDP
    the checkpoint holds rank 0's states and every rank gets them back.
    """

    def state_dict(self) -> dict[str, Any]:
        name, keys, pos, has_gauss, cached = np.random.get_state()
        state = {
            "torch": torch.get_rng_state(),
            "python": random.getstate(),
            "numpy": {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
        }
        if torch.cuda.is_available():
            state["cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        torch.set_rng_state(state["torch"])
        version, internal, gauss_next = state["python"]
        random.setstate((version, tuple(internal), gauss_next))
        n = state["numpy"]
        np.random.set_state((n["name"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                             n["cached_gaussian"]))
        cuda = state.get("cuda")
        if cuda is not None and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(cuda)
