"""``SyntheticDataModule``: the train / val / test splits of ``SyntheticStreetDataset`` as a LightningDataModule."""

from __future__ import annotations

import os

from ..checks import positive_int, true_false_or_auto
from ..collate import packed_collate
from ..loading import SplitDataModule
from .dataset import SyntheticStreetDataset

GROUND_TRUTH_KEYS = frozenset({"depth_gt", "normals_gt"})


class SyntheticDataModule(SplitDataModule):
    """Train / val / test splits of the synthetic street world (the default ``data`` of training).

    The training split is shuffled with a generator seeded by ``seed`` and augmented if ``augment``; validation and
    test are neither. Other arguments are those of ``SyntheticStreetDataset``. ``num_workers`` > 0 uses persistent
    workers; ``pin_memory`` defaults to whether CUDA is available. ``cache_dir`` (None here: no files written)
    is the render cache of all three splits; ``conf/data/synthetic.yaml`` turns it on. ``transfer_8bit`` (False
    here, on in that config) delivers the training split's images as bytes with their colour map, finished into
    float images on the device by ``on_after_batch_transfer`` (``selfsup_geo.data.finish_images``, ``data/images.py``);
    validation and test always come as floats. ``prev_stereo`` (True here, False in that config: no loss term of
    the paper reads them) renders the right images of the previous frames, ``prev_ground_truth`` (likewise) delivers
    the depth and normals of the previous frames. ``test_loss`` (True here, False in that config) gives the test split
    every view the loss needs; False renders only the view the test metrics read (``reference_only``), and the test
    logs the metrics without ``test/loss*``. ``train_ground_truth`` delivers the depth and normals at t in the
    training split: True, False, or "auto" (the default): at the start of ``fit``, only if the attached model
    reads them (:meth:`adapt_to_model`), and always when the datamodule is used without a trainer. ``prefill``
    (False here, on in that config) renders what each of the trainer's stages will read into the cache first, in
    ``prefill_workers`` processes (None: one per usable CPU), with nothing else running
    (``SplitDataModule.prefill_cache``, ``data/prefill.py``); it needs ``cache_dir``. Batches are collated into one
    shared-memory buffer per dtype (``data/collate.py``).
    """

    collate_fn = staticmethod(packed_collate)

    def __init__(
        self,
        height: int = 128,
        width: int = 416,
        batch_size: int = 4,
        num_workers: int = 2,
        num_train: int = 2000,
        num_val: int = 64,
        num_test: int = 200,
        seed: int = 0,
        augment: bool = True,
        sensor_effects: bool = True,
        noise_std: float = 0.01,
        exposure_jitter: float = 0.05,
        frames_per_scene: int = 1,
        num_prev_frames: int = 1,
        pin_memory: bool | None = None,
        cache_dir: str | os.PathLike | None = None,
        moving_cars: float = 0.0,
        cache_codec: str = "raw",
        transfer_8bit: bool = False,
        plain_share: float = 0.0,
        prev_stereo: bool = True,
        prev_ground_truth: bool = True,
        test_loss: bool = True,
        prefill: bool = False,
        prefill_workers: int | None = None,
        train_ground_truth: bool | str = "auto",
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        for name, n in (("num_train", num_train), ("num_val", num_val), ("num_test", num_test)):
            positive_int(name, n)
        self._init_loading(batch_size, num_workers, seed, pin_memory, prefill, prefill_workers)
        common = {
            "height": height, "width": width, "seed": seed, "frames_per_scene": frames_per_scene,
            "num_prev_frames": num_prev_frames, "sensor_effects": sensor_effects, "noise_std": noise_std,
            "exposure_jitter": exposure_jitter, "cache_dir": cache_dir, "moving_cars": moving_cars,
            "cache_codec": cache_codec, "plain_share": plain_share,
            "prev_stereo": prev_stereo, "prev_ground_truth": prev_ground_truth,
        }  # fmt: skip
        self.train_ground_truth = true_false_or_auto("train_ground_truth", train_ground_truth)
        self._train_options = {"augment": augment, "deliver_8bit": transfer_8bit, **common}
        # Built eagerly (cheap: nothing is rendered until indexed) so bad arguments fail at construction.
        self.train_set = self._training_split(self.train_ground_truth is not False)
        self.val_set = SyntheticStreetDataset("val", num_val, **common)
        if not isinstance(test_loss, bool):
            raise ValueError(f"test_loss must be true or false, got {test_loss!r}")
        # Without the test loss the test split needs, and renders, the reference view only (what the metrics read).
        self.test_set = SyntheticStreetDataset("test", num_test, reference_only=not test_loss, **common)

    def adapt_to_model(self, model) -> None:
        """With ``train_ground_truth: auto``, leave the truth at t out of the training split unless ``model`` reads
        it: its ``training_inputs`` (the batch keys its training step may read; the loss's inputs for
        :class:`~selfsup_geo.lightning.SelfSupGeoModule`) name ``depth_gt`` or ``normals_gt``. A model without
        ``training_inputs`` gets the truth."""
        if self.train_ground_truth != "auto":
            return
        inputs = getattr(model, "training_inputs", None)
        wanted = inputs is None or bool(set(inputs) & GROUND_TRUTH_KEYS)
        if wanted != self.train_set.ground_truth:
            self.train_set = self._training_split(wanted)

    def _training_split(self, ground_truth: bool) -> SyntheticStreetDataset:
        return SyntheticStreetDataset("train", self.hparams.num_train, ground_truth=ground_truth,
                                      **self._train_options)
