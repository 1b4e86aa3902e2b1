"""Evaluation callbacks: the paper's depth and normal protocols on a held-out set during training.

``DepthProtocolCallback`` runs the Eigen protocol (full-resolution ground truth, Garg crop, 80 m cap, metric) and
``NormalProtocolCallback`` the normal protocol (NormalNet and normals from depth, angular errors) on a dataset of
evaluation items (``selfsup_geo.eval.datasets``: KITTI Eigen val / test, KITTI stereo 2015, or the synthetic
world's validation split), and log ``val/<prefix><metric>`` through ``pl_module.log`` so that ModelCheckpoint
and schedulers can monitor them.

When: at the end of every ``every_n_validations``-th validation run (default training is step-based, with
``val_check_interval``), or, with ``every_n_epochs``, at the first validation that ends in an epoch e with
(e + 1) % every_n_epochs == 0. Never during the sanity check.

DDP: the items are sharded over the ranks (rank r takes items r, r + world, ...); each rank scores its share,
the per-image results are all-gathered (``torch.distributed.all_gather_object``) and every rank computes the
same totals, so every rank logs the same value.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import lightning as L
import numpy as np
import torch
from hydra.utils import instantiate
from torch.utils.data import Dataset

from ..eval.depth_protocol import DepthEvaluator
from ..eval.normal_protocol import NormalEvaluator
from ..eval.scoring import add_depth, add_normals, has_trained_normal_net, model_outputs

__all__ = ["DepthProtocolCallback", "NormalProtocolCallback"]

log = logging.getLogger(__name__)


def _gather(obj: Any) -> list[Any]:
    """Every rank's ``obj`` (in rank order) when torch.distributed runs, else ``[obj]``."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        out: list[Any] = [None] * torch.distributed.get_world_size()
        torch.distributed.all_gather_object(out, obj)
        return out
    return [obj]


def _positive_or_none(name: str, value) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer or null, got {value!r}")
    return value


class _ProtocolCallback(L.Callback):
    """Scheduling, the dataset, sharding and logging shared by the protocol callbacks."""

    default_prefix = ""

    def __init__(self, dataset: Dataset | Mapping, every_n_validations: int | None = 1,
                 every_n_epochs: int | None = None, prefix: str | None = None, max_images: int | None = None,
                 batch_size: int = 1, required: bool = True) -> None:
        super().__init__()
        self.every_n_validations = _positive_or_none("every_n_validations", every_n_validations)
        self.every_n_epochs = _positive_or_none("every_n_epochs", every_n_epochs)
        if self.every_n_validations is None and self.every_n_epochs is None:
            raise ValueError("set every_n_validations or every_n_epochs (both are null: the callback would never run)")
        self.max_images = _positive_or_none("max_images", max_images)
        self.batch_size = _positive_or_none("batch_size", batch_size) or 1
        self.prefix = self.default_prefix if prefix is None else str(prefix)
        self.required = bool(required)
        self._dataset_config = dataset
        self.dataset: Dataset | None = dataset if isinstance(dataset, Dataset) else None
        self._validations = 0
        self._last_epoch_run = -1
        self.runs = 0  # evaluations done (what tests and users can check)
        self.last_metrics: dict[str, float] = {}

    # -- building the dataset lazily lets an optional one (required=false) be missing without stopping training
    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if self.dataset is not None or self._dataset_config is None:
            return
        try:
            self.dataset = instantiate(self._dataset_config)
        except Exception as err:  # reported with its cause; fatal unless the callback is optional
            cause = getattr(err, "__cause__", None) or err
            if self.required:
                raise ValueError(f"{type(self).__name__}: cannot build its dataset: {cause}") from err
            log.warning("%s disabled: cannot build its dataset (%s: %s)", type(self).__name__,
                        type(cause).__name__, cause)
            self._dataset_config = None

    def _due(self, trainer: L.Trainer) -> bool:
        if self.every_n_validations is not None and self._validations % self.every_n_validations == 0:
            return True
        epoch = trainer.current_epoch
        return (self.every_n_epochs is not None and (epoch + 1) % self.every_n_epochs == 0
                and epoch != self._last_epoch_run)

    def _indices(self, trainer: L.Trainer) -> list[int]:
        n = len(self.dataset)
        chosen = range(n) if self.max_images is None or self.max_images >= n else \
            np.unique(np.linspace(0, n - 1, self.max_images).round().astype(int)).tolist()  # spread over the set
        return list(chosen)[trainer.global_rank::trainer.world_size]

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or self.dataset is None:
            return
        self._validations += 1
        if not self._due(trainer):
            return
        self._last_epoch_run = trainer.current_epoch
        self.runs += 1
        was_training = pl_module.training
        pl_module.eval()
        try:
            metrics = self.evaluate(trainer, pl_module, self._indices(trainer))
        finally:
            pl_module.train(was_training)
        self.last_metrics = {f"val/{self.prefix}{k}": float(v) for k, v in metrics.items()}
        for name, value in self.last_metrics.items():
            # Every rank holds the same totals; sync_dist averages identical values (and keeps Lightning quiet).
            pl_module.log(name, value, on_step=False, on_epoch=True, sync_dist=True, batch_size=1)

    def _outputs(self, trainer: L.Trainer, pl_module: L.LightningModule, indices: list[int]):
        """(output, item) pairs of this rank's share, images run ``batch_size`` at a time."""
        for start in range(0, len(indices), self.batch_size):
            items = [self.dataset[i] for i in indices[start:start + self.batch_size]]
            images = torch.stack([torch.as_tensor(item["image"]) for item in items])
            # The precision plugin's context (autocast under mixed precision); a fresh one per batch (single use).
            context = trainer.precision_plugin.forward_context()
            yield from zip(model_outputs(pl_module, images, context), items)

    def evaluate(self, trainer: L.Trainer, pl_module: L.LightningModule, indices: list[int]) -> dict[str, float]:
        raise NotImplementedError


class DepthProtocolCallback(_ProtocolCallback):
    """The Eigen depth protocol on ``dataset`` every N validations; logs ``val/<prefix>abs_rel`` ... ``a3``.

    Args:
        dataset: items with ``image`` (network input) and ``depth_gt`` at any size (e.g.
            ``selfsup_geo.eval.KittiDepthEvalDataset`` or ``selfsup_geo.data.SyntheticStreetDataset``), or its
            config (``_target_``; built at setup, so set ``_recursive_: false`` on the callback's config).
        every_n_validations / every_n_epochs: when to run (see the module doc).
        prefix: metric names are ``val/<prefix><metric>`` (default ``eigen_``).
        max_images: evaluate on this many items spread evenly over the dataset (None = all).
        min_depth, max_depth, crop, median_scaling: the protocol (Garg crop, 1e-3..80 m, metric by default).
        required: False turns the callback off with a warning when its dataset cannot be built.
    """

    default_prefix = "eigen_"

    def __init__(self, dataset, every_n_validations: int | None = 1, every_n_epochs: int | None = None,
                 prefix: str | None = None, max_images: int | None = None, batch_size: int = 1,
                 min_depth: float = 1e-3, max_depth: float = 80.0, crop: str | None = "garg",
                 median_scaling: bool = False, required: bool = True) -> None:
        super().__init__(dataset, every_n_validations, every_n_epochs, prefix, max_images, batch_size, required)
        self.protocol = {"min_depth": float(min_depth), "max_depth": float(max_depth), "crop": crop,
                         "median_scaling": bool(median_scaling)}
        DepthEvaluator(**self.protocol)  # validates the options now, not at the first validation

    def evaluate(self, trainer, pl_module, indices):
        local = DepthEvaluator(**self.protocol)
        for output, item in self._outputs(trainer, pl_module, indices):
            add_depth(local, output, item)
        merged = DepthEvaluator(**self.protocol)
        for per_image, ratios, skipped in _gather((local.per_image, local.ratios, local.skipped)):
            merged.per_image += per_image
            merged.ratios += ratios
            merged.skipped += skipped
        if not merged.per_image:
            log.warning("%s: no item had valid ground truth; nothing logged", type(self).__name__)
            return {}
        result = merged.result()
        return {k: v for k, v in result.items() if k not in ("n_images", "n_skipped")}


class NormalProtocolCallback(_ProtocolCallback):
    """The normal protocol on ``dataset`` every N validations; logs ``val/<prefix>normalnet_<metric>`` and
    ``val/<prefix>from_depth_<metric>`` (metrics mean, median, a11, a22, a30).

    Args:
        dataset: items with ``image`` and ``normals_gt`` (3, H, W), optionally ``normals_mask`` and ``K_gt``
            (e.g. ``selfsup_geo.eval.Stereo2015NormalDataset``, or ``SyntheticStreetDataset``: its mask is then
            the pixels with depth inside ``crop``, its K the image's), or its config (``_target_``).
        prefix: default ``normals_``. average: "pixels" (pooled, the default) or "images".
        crop: region scored when the items carry no ``normals_mask`` (their own mask already has the crop).
        Other arguments as DepthProtocolCallback.
    """

    default_prefix = "normals_"

    def __init__(self, dataset, every_n_validations: int | None = 1, every_n_epochs: int | None = None,
                 prefix: str | None = None, max_images: int | None = None, batch_size: int = 1,
                 average: str = "pixels", crop: str | None = None, required: bool = True) -> None:
        super().__init__(dataset, every_n_validations, every_n_epochs, prefix, max_images, batch_size, required)
        NormalEvaluator(average=average)
        self.average, self.crop = average, crop

    def evaluate(self, trainer, pl_module, indices):
        local = NormalEvaluator(average=self.average)
        use_net = has_trained_normal_net(pl_module)
        for output, item in self._outputs(trainer, pl_module, indices):
            add_normals(local, output, item, self.crop, use_net)
        merged = NormalEvaluator(average=self.average)
        for gt, pred, per_image in _gather((local.gt, local.pred, local.per_image)):
            for source in gt:
                merged.gt.setdefault(source, []).extend(gt[source])
                merged.pred.setdefault(source, []).extend(pred[source])
                merged.per_image.setdefault(source, []).extend(per_image[source])
        out = {}
        for source, metrics in merged.result().items():
            out.update({f"{source}_{k}": v for k, v in metrics.items() if k not in ("n_images", "n_pixels")})
        return out
