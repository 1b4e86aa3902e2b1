"""packed_collate (selfsup_geo/data/collate.py): default_collate's batch, in one buffer per dtype."""

from __future__ import annotations

import pytest
import torch
from torch.utils.data import DataLoader, Dataset, default_collate

from selfsup_geo.data import SyntheticStreetDataset
from selfsup_geo.data.collate import packed_collate


class Samples(Dataset):
    def __init__(self, samples):
        self.samples = samples

    def __len__(self):
        return len(self.samples)

    def __getitem__(self, i):
        return self.samples[i]


def _samples():
    ds = SyntheticStreetDataset("train", 3, 24, 80, augment=True, deliver_8bit=True, moving_cars=1.0)
    return [ds[i] for i in range(3)]


def assert_same(a, b):
    assert list(a) == list(b)
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape and torch.equal(a[k], b[k]), k


@pytest.mark.parametrize("workers", [0, 1])
def test_same_batch_as_default_collate_one_buffer_per_dtype(workers):
    samples = _samples()
    batch = next(iter(DataLoader(Samples(samples), batch_size=3, num_workers=workers, collate_fn=packed_collate)))
    assert_same(default_collate(samples), batch)
    storages = {}
    for value in batch.values():
        storages.setdefault(value.dtype, set()).add(value.untyped_storage().data_ptr())
    assert len(storages) == 4  # float32, uint8, bool, int64
    assert all(len(ptrs) == 1 for ptrs in storages.values()), storages
    # views are disjoint: writing one key leaves the others alone
    before = batch["depth_gt"].clone()
    batch["image"].zero_() if batch["image"].dtype == torch.float32 else batch["normals_gt"].zero_()
    assert torch.equal(batch["depth_gt"], before)


def test_other_samples_fall_back_to_default_collate():
    assert torch.equal(packed_collate([torch.ones(2), torch.zeros(2)]), torch.tensor([[1.0, 1.0], [0.0, 0.0]]))
    mixed = [{"a": torch.ones(2), "name": "x"}, {"a": torch.zeros(2), "name": "y"}]
    assert packed_collate(mixed)["name"] == ["x", "y"]
    with pytest.raises(RuntimeError):  # shapes differ: default_collate's own error
        packed_collate([{"a": torch.ones(2)}, {"a": torch.ones(3)}])
