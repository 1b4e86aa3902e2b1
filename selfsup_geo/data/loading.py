"""What every datamodule of the project shares: a shuffled training split and the DataLoaders of the splits."""

from __future__ import annotations

import logging
from collections.abc import Callable

import lightning as L
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from .checks import non_negative_int, positive_int, true_or_false
from .images import finish_images
from .prefill import FillReport, fill_cache, supports_prefill, upcoming_indices, usable_cpus

log = logging.getLogger(__name__)


class SplitDataModule(L.LightningDataModule):
    """Base of the datamodules: subclasses set ``train_set``, ``val_set`` and ``test_set`` and call
    :meth:`_init_loading`. The training split is shuffled with a generator seeded by ``seed`` (the same order in
    every run) and drops its last incomplete batch; ``num_workers`` > 0 uses persistent workers; ``pin_memory``
    None pins when CUDA is available. ``predict`` uses the test split.

    With ``prefill`` (set by :meth:`_init_loading`) and datasets that have a render cache, the trainer's
    ``fit`` / ``validate`` / ``test`` first render what that stage will read into the cache, in ``prefill_workers``
    processes, and the stage then reads it back (:meth:`prefill_cache`, ``data/prefill.py``).
    """

    train_set: Dataset
    val_set: Dataset
    test_set: Dataset
    collate_fn: Callable | None = None  # None: torch's default collation

    prefill: bool = False
    prefill_workers: int | None = None

    def _init_loading(self, batch_size: int, num_workers: int, seed: int, pin_memory: bool | None,
                      prefill: bool = False, prefill_workers: int | None = None) -> None:
        self.batch_size = positive_int("batch_size", batch_size)
        self.num_workers, self.seed = non_negative_int("num_workers", num_workers), int(seed)
        self.pin_memory = torch.cuda.is_available() if pin_memory is None else bool(pin_memory)
        self.prefill = true_or_false("prefill", prefill)
        self.prefill_workers = None if prefill_workers is None else \
            non_negative_int("prefill_workers", prefill_workers, " or null (one per usable CPU)")

    def setup(self, stage: str) -> None:
        """Lightning's hook at the start of every ``fit`` / ``validate`` / ``test``: the splits fitted to what the
        model reads (:meth:`adapt_to_model`, before ``fit``), then the cache fill, if asked for."""
        if self.trainer is None:
            return
        if stage == "fit":
            self.adapt_to_model(self.trainer.lightning_module)
        if self.prefill:
            self.prefill_cache(stage)

    def adapt_to_model(self, model: L.LightningModule) -> None:
        """Fit the training split to what ``model`` reads, before ``fit`` reads it: a subclass may leave out what the
        model never looks at (``SyntheticDataModule``: the truth at t). Here: nothing."""

    def prefill_cache(self, stage: str) -> dict[str, FillReport]:
        """Render into the render cache what ``stage`` of the attached trainer will read, before it reads it.

        - ``"fit"``: the validation samples, then the training samples of the run's next optimiser steps (times
          ``accumulate_grad_batches``, within the current epoch: after one epoch every sample is stored), in the
          order the training loader will hand them out (``upcoming_indices``; its whole shard where its sampler's
          order cannot be foreseen);
        - ``"validate"`` / ``"test"``: the validation / test samples (``limit_*_batches`` respected);
        - this rank's share under DDP (DistributedSampler's), each rank with its own processes.

        Skipped (an empty dict) for ``fast_dev_run``, other stages and datasets without a render cache. The
        processes: ``prefill_workers``, or the usable CPUs shared among this node's devices.
        """
        trainer = self.trainer
        if trainer is None:
            raise RuntimeError("prefill_cache needs a trainer: call it from a stage of Lightning's Trainer")
        if trainer.fast_dev_run:
            return {}
        plan = []
        if stage in ("fit", "validate") and trainer.limit_val_batches != 0:
            plan.append(("validation", self.val_set, self._eval_shard(self.val_set, trainer.limit_val_batches)))
        if stage == "fit":
            plan.append(("training", self.train_set, self._training_share(trainer)))
        if stage == "test" and trainer.limit_test_batches != 0:
            plan.append(("test", self.test_set, self._eval_shard(self.test_set, trainer.limit_test_batches)))
        plan = [(name, dataset, indices) for name, dataset, indices in plan if supports_prefill(dataset) and indices]
        if not plan:
            return {}
        processes = self.prefill_workers
        if processes is None:
            processes = max(1, usable_cpus() // max(1, int(getattr(trainer, "num_devices", 1) or 1)))
        return fill_cache(plan, processes)

    def _training_share(self, trainer) -> list[int]:
        """The training indices this rank reads in the run's next steps, within the current epoch."""
        loader = self.train_dataloader()
        per_epoch = len(loader)
        limit = trainer.limit_train_batches
        per_epoch = min(per_epoch, int(limit)) if isinstance(limit, int) else int(per_epoch * float(limit))
        batches = per_epoch
        if trainer.max_steps is not None and trainer.max_steps > 0:
            done = int(trainer.global_step)
            batches = min(per_epoch, max(0, trainer.max_steps - done) * int(trainer.accumulate_grad_batches))
        indices = upcoming_indices(loader, batches)
        if trainer.world_size > 1 and not isinstance(loader.sampler, DistributedSampler):
            indices = None  # Lightning puts its own DistributedSampler in: this loader's order is not the run's
        if indices is None:  # an order that cannot be foreseen: the whole shard, if the run reads an epoch's worth
            log.info("render cache: the training loader's order cannot be foreseen (%s); filling its whole share "
                     "only if the run reads an epoch", type(loader.sampler).__name__)
            indices = list(range(trainer.global_rank, len(loader.dataset), trainer.world_size))
            return indices if batches >= per_epoch else []
        return indices

    def _eval_shard(self, dataset: Dataset, limit: float) -> list[int]:
        """This rank's indices of an unshuffled split, as Lightning's DistributedSampler deals them, up to ``limit``
        batches (an int) or that fraction of them (a float)."""
        trainer = self.trainer
        indices = list(range(trainer.global_rank, len(dataset), trainer.world_size))
        batches = -(-len(indices) // self.batch_size)
        batches = min(batches, int(limit)) if isinstance(limit, int) else int(batches * float(limit))
        return indices[: batches * self.batch_size]

    def _loader(self, dataset: Dataset, shuffle: bool) -> DataLoader:
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=shuffle,
            generator=torch.Generator().manual_seed(self.seed) if shuffle else None,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            pin_memory=self.pin_memory,
            drop_last=shuffle and len(dataset) >= self.batch_size,
            collate_fn=self.collate_fn,
        )

    def on_after_batch_transfer(self, batch, dataloader_idx: int):
        """Images delivered as bytes (``transfer_8bit``) become the float images of the batch contract here, on the
        device, after Lightning's copy (:func:`~selfsup_geo.data.finish_images`; other batches pass unchanged)."""
        return finish_images(batch) if isinstance(batch, dict) else batch

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.test_set, shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader(self.test_set, shuffle=False)
