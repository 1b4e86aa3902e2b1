"""8-bit image transfer (selfsup_geo/data/images.py): bytes from the workers, the float images of the contract after
``finish_images``, bit for bit those of the float path."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from torch.utils.data import default_collate

from selfsup_geo.data import (
    COLOUR_MATRIX,
    COLOUR_OFFSET,
    SyntheticDataModule,
    SyntheticStreetDataset,
    finish_images,
)
from selfsup_geo.lightning.module import SelfSupGeoModule

SIZE = {"height": 24, "width": 80}


def pair(augment: bool, **kwargs):
    float_set = SyntheticStreetDataset("train", 4, augment=augment, **SIZE, **kwargs)
    byte_set = SyntheticStreetDataset("train", 4, augment=augment, deliver_8bit=True, **SIZE, **kwargs)
    return float_set, byte_set


def assert_same_batch(a, b):
    assert sorted(a) == sorted(b)
    for key in a:
        assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape, key
        assert torch.equal(a[key], b[key]), key


@pytest.mark.parametrize("augment", [False, True])
def test_finished_batch_equals_the_float_path(augment, tmp_path):
    float_set, byte_set = pair(augment, cache_dir=tmp_path, moving_cars=1.0)
    floats = default_collate([float_set[i] for i in range(3)])
    raw = default_collate([byte_set[i] for i in range(3)])
    images = [k for k in floats if k.startswith("image")]
    assert len(images) == 4
    for key in images:
        assert raw[key].dtype == torch.uint8 and raw[key].shape == floats[key].shape
    assert (COLOUR_MATRIX in raw) == augment and (COLOUR_OFFSET in raw) == augment
    assert_same_batch(floats, finish_images(raw))


def test_a_single_sample_is_finished_too():
    float_set, byte_set = pair(True)
    assert_same_batch(float_set[1], finish_images(byte_set[1]))


def test_augmentation_changes_the_images_and_differs_between_samples():
    _, byte_set = pair(True)
    batch = default_collate([byte_set[i] for i in range(2)])
    plain = finish_images({k: v for k, v in batch.items() if k not in (COLOUR_MATRIX, COLOUR_OFFSET)})
    jittered = finish_images(batch)
    assert not torch.allclose(plain["image"], jittered["image"])
    assert not torch.equal(batch[COLOUR_MATRIX][0], batch[COLOUR_MATRIX][1])
    assert jittered["image"].min() >= 0 and jittered["image"].max() <= 1


def test_float_batches_pass_unchanged():
    float_set, _ = pair(True)
    batch = default_collate([float_set[0]])
    assert finish_images(batch) is batch


def test_half_a_colour_map_or_one_without_images_is_an_error():
    _, byte_set = pair(True)
    batch = default_collate([byte_set[0]])
    with pytest.raises(ValueError, match="colour_offset"):
        finish_images({k: v for k, v in batch.items() if k != COLOUR_OFFSET})
    with pytest.raises(ValueError, match="no 8-bit image"):
        finish_images({COLOUR_MATRIX: batch[COLOUR_MATRIX], COLOUR_OFFSET: batch[COLOUR_OFFSET],
                       "image": batch["image"].float()})


def test_datamodule_sends_bytes_only_for_training():
    dm = SyntheticDataModule(**SIZE, batch_size=2, num_workers=0, num_train=2, num_val=2, num_test=2,
                             transfer_8bit=True)
    assert next(iter(dm.train_dataloader()))["image"].dtype == torch.uint8
    assert next(iter(dm.val_dataloader()))["image"].dtype == torch.float32
    assert next(iter(dm.test_dataloader()))["image"].dtype == torch.float32


def test_training_steps_see_float_images():
    """Through Lightning: the datamodule's on_after_batch_transfer finishes the batch before the callbacks and the
    step see it; with a bare DataLoader passed to fit, the step finishes it itself."""
    from hydra.utils import instantiate

    from selfsup_geo.config import compose

    cfg = compose(["paths.output_dir=/tmp/unused", "debug=fast_dev_run", "data.height=32", "data.width=96",
                   "data.batch_size=2", "data.num_workers=0", "data.cache_dir=null", "model=small"])
    assert cfg.data.transfer_8bit, "the training config delivers 8-bit images"
    at_callback, at_loss = [], []

    class Record(L.Callback):
        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
            at_callback.append((batch["image"].dtype, COLOUR_MATRIX in batch))

    for attach in (True, False):
        dm = instantiate(cfg.data)
        model: SelfSupGeoModule = instantiate(cfg.model, loss=instantiate(cfg.loss))
        compute_loss = model.compute_loss

        def recording(batch, predictions, compute_loss=compute_loss):
            at_loss.append((batch["image"].dtype, batch["image_prev"].dtype, COLOUR_MATRIX in batch))
            return compute_loss(batch, predictions)

        model.compute_loss = recording
        trainer = L.Trainer(fast_dev_run=1, accelerator="cpu", logger=False, enable_checkpointing=False,
                            enable_progress_bar=False, enable_model_summary=False, callbacks=[Record()])
        if attach:
            trainer.fit(model, datamodule=dm)
        else:
            dm.setup("fit")
            trainer.fit(model, train_dataloaders=dm.train_dataloader(), val_dataloaders=dm.val_dataloader())
    assert at_callback == [(torch.float32, False), (torch.uint8, True)]
    assert at_loss[0] == at_loss[-1] == (torch.float32, torch.float32, False)


def test_colour_map_is_the_affine_map_per_sample_and_clipped():
    from selfsup_geo.data import apply_colour_map

    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 3, 5, 7, generator=g)
    A = torch.eye(3).repeat(2, 1, 1) + 0.3 * torch.rand(2, 3, 3, generator=g)
    b = 0.2 * torch.rand(2, 3, generator=g) - 0.1
    got = apply_colour_map(x, A, b)
    want = (torch.einsum("bij,bjhw->bihw", A.double(), x.double()) + b.double()[..., None, None]).clamp(0, 1)
    assert got.dtype == torch.float32 and torch.allclose(got.double(), want, rtol=0, atol=3e-7)
    assert torch.equal(apply_colour_map(x[1], A[1], b[1]), got[1])  # no batch dimension: the same values
