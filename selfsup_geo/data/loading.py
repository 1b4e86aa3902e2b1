"""What every datamodule of the project shares: a shuffled training split and the DataLoaders of the splits."""

from __future__ import annotations

from collections.abc import Callable

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from .images import finish_images


class SplitDataModule(L.LightningDataModule):
    """Base of the datamodules: subclasses set ``train_set``, ``val_set`` and ``test_set`` and call
    :meth:`_init_loading`. The training split is shuffled with a generator seeded by ``seed`` (the same order in
    every run) and drops its last incomplete batch; ``num_workers`` > 0 uses persistent workers; ``pin_memory``
    None pins when CUDA is available. ``predict`` uses the test split.
    """

    train_set: Dataset
    val_set: Dataset
    test_set: Dataset
    collate_fn: Callable | None = None  # None: torch's default collation

    def _init_loading(self, batch_size: int, num_workers: int, seed: int, pin_memory: bool | None) -> None:
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size <= 0:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        if isinstance(num_workers, bool) or not isinstance(num_workers, (int, np.integer)) or num_workers < 0:
            raise ValueError(f"num_workers must be a non-negative integer, got {num_workers!r}")
        self.batch_size, self.num_workers, self.seed = int(batch_size), int(num_workers), int(seed)
        self.pin_memory = torch.cuda.is_available() if pin_memory is None else bool(pin_memory)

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
