"""SelfSupGeoModule: DepthNet, NormalNet and PoseNet trained jointly with a CompositeLoss.

One training sample is two consecutive stereo pairs; the reference is the left image at t. The module
predicts inverse depth and normals for t and t-1 and the pose T_{t->t-1}, and hands the batch plus the
predictions to the loss. Subclasses add a prior by overriding :meth:`extra_losses` (or predictions by
overriding :meth:`predict_geometry`); see docs/extending.md.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from contextlib import nullcontext
from typing import Any

import lightning as L
import torch
from torch import nn

from ..data.images import finish_images
from ..geometry import inv_depth_to_depth
from ..geometry.memo import shared_geometry
from ..losses import CompositeLoss, CompositeOutput
from .batch_metrics import batch_geometry_metrics
from .layout import nets_to_channels_last, run_channels_last
from .pyramid import _area_resize, _batch_at, _finest, _level_size, _pyramid, _require  # noqa: F401 - importable here

__all__ = ["SelfSupGeoModule"]

_NEEDS_NORMALS = {"normals", "normals_prev"}
_NEEDS_PREV = {"inv_depth_prev", "normals_prev"}


class SelfSupGeoModule(L.LightningModule):
    """The paper's three nets and loss in one LightningModule.

    Args:
        depth_net: image (B, 3, H, W) -> inverse depth (B, 1, H, W), or a list over scales.
        pose_net: ``(image_t, image_prev) -> (T_t_to_prev (B, 4, 4), vec (B, 6))``.
        loss: the CompositeLoss (terms and weights).
        normal_net: image -> unit normals (B, 3, H, W) (or a list over scales); None for depth-only priors.
        optimizer: partial taking the parameters (paper: Adam(lr=1e-3, betas=(0.9, 0.999), eps=1e-8)).
        scheduler: partial taking the optimizer, or None.
        scheduler_interval: ``"step"`` or ``"epoch"``; scheduler_monitor: metric for ReduceLROnPlateau.
        min_depth, max_depth: evaluation range in metres (KITTI's Eigen protocol: 1e-3 and 80).
        loss_in_float32: under mixed precision, cast predictions to float32 and run the loss outside autocast.
        loss_scales: levels of the image pyramid the loss is evaluated at (Garg et al., Depth-VO-Feat): level s
            uses images area-downsampled by 2**s, intrinsics to match, and the net's prediction at that scale if
            it makes one, else its finest prediction area-downsampled. Coarse levels see matches many pixels
            away, which a bilinear warp at full resolution cannot; the cost is about 4/3 of one level.
        channels_last: store the nets' weights NHWC-strided and run them on NHWC inputs (:meth:`run_net`): the same
            values, a CPU training step in 0.56-0.77x the time with the small nets (docs/benchmarks.md).
    """

    def __init__(
        self,
        depth_net: nn.Module,
        pose_net: nn.Module,
        loss: CompositeLoss,
        normal_net: nn.Module | None = None,
        optimizer: Callable[..., torch.optim.Optimizer] | None = None,
        scheduler: Callable[..., Any] | None = None,
        scheduler_interval: str = "step",
        scheduler_monitor: str = "val/loss",
        min_depth: float = 1e-3,
        max_depth: float = 80.0,
        loss_in_float32: bool = True,
        loss_scales: int = 1,
        channels_last: bool = False,
    ):
        super().__init__()
        if isinstance(loss_scales, bool) or not isinstance(loss_scales, int) or not 1 <= loss_scales <= 6:
            raise ValueError(f"loss_scales must be an integer in [1, 6], got {loss_scales!r}")
        self.loss_scales = loss_scales
        self.depth_net, self.normal_net, self.pose_net, self.loss = depth_net, normal_net, pose_net, loss
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        if scheduler_interval not in ("step", "epoch"):
            raise ValueError(f"scheduler_interval must be 'step' or 'epoch', got {scheduler_interval!r}")
        self.scheduler_interval, self.scheduler_monitor = scheduler_interval, scheduler_monitor
        self.min_depth, self.max_depth = float(min_depth), float(max_depth)
        self.loss_in_float32 = loss_in_float32
        if not isinstance(channels_last, bool):
            raise TypeError(f"channels_last must be true or false, got {channels_last!r}")
        self.channels_last = channels_last
        if channels_last:
            nets_to_channels_last(depth_net, normal_net, pose_net)
        needed = loss.required_inputs
        if needed & _NEEDS_NORMALS and normal_net is None:
            raise ValueError(f"the loss uses {sorted(needed & _NEEDS_NORMALS)} but the model has no normal_net")
        self.uses_normals = bool(needed & _NEEDS_NORMALS)
        self.uses_prev_geometry = bool(needed & _NEEDS_PREV)
        self.uses_pose = "T_t_to_prev" in needed
        self.save_hyperparameters(ignore=["depth_net", "pose_net", "loss", "normal_net", "optimizer", "scheduler"])
        self.run_config: dict | None = None  # set by the trainer entry point, stored in checkpoints

    # ---- inference -------------------------------------------------------------------------------------------

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        """Single-view prediction at full resolution.

        Args:
            image: (B, 3, H, W) in [0, 1].

        Returns:
            ``inv_depth`` (B, 1, H, W), ``depth`` (B, 1, H, W) in metres, and ``normals`` (B, 3, H, W) when the
            model has a NormalNet.
        """
        inv_depth = _finest(self.run_net(self.depth_net, image))
        out = {"inv_depth": inv_depth, "depth": inv_depth_to_depth(inv_depth)}
        if self.normal_net is not None:
            out["normals"] = _finest(self.run_net(self.normal_net, image))
        return out

    def run_net(self, net: nn.Module, *images: torch.Tensor) -> Any:
        """``net(*images)``; with ``channels_last``, on NHWC-strided inputs, and its maps returned NCHW-contiguous,
        the layout the loss's per-component maths runs fastest on."""
        return run_channels_last(net, *images) if self.channels_last else net(*images)

    @property
    def training_inputs(self) -> set[str] | None:
        """The batch keys (and prediction names) the training step reads: the loss's inputs; None (anything) where
        a subclass overrides a method that could read more (``extra_losses``, ``compute_loss``, ``training_step``)
        without overriding this. A datamodule leaves out what is not read (``train_ground_truth: auto``)."""
        cls = type(self)
        if cls.training_inputs is SelfSupGeoModule.training_inputs and any(
                getattr(cls, name) is not getattr(SelfSupGeoModule, name)
                for name in ("extra_losses", "compute_loss", "training_step")):
            return None
        return set(self.loss.required_inputs)

    # ---- extension points ------------------------------------------------------------------------------------

    def predict_geometry(self, batch: Mapping[str, torch.Tensor]) -> dict[str, list[torch.Tensor] | torch.Tensor]:
        """Run the nets on a training batch.

        Returns:
            ``inv_depth`` and (when the loss uses them) ``normals``, ``inv_depth_prev``, ``normals_prev``: lists
            over the ``loss_scales`` pyramid levels, finest first; ``T_t_to_prev`` (B, 4, 4).
        """
        image = batch["image"]
        B = image.shape[0]
        frames = torch.cat([image, _require(batch, "image_prev")]) if self.uses_prev_geometry else image
        out: dict[str, Any] = {}
        size = image.shape[-2:]
        inv = _pyramid(self.run_net(self.depth_net, frames), size, self.loss_scales)
        out["inv_depth"] = [x[:B] for x in inv]
        if self.uses_prev_geometry:
            out["inv_depth_prev"] = [x[B:] for x in inv]
        if self.uses_normals:
            normals = _pyramid(self.run_net(self.normal_net, frames), size, self.loss_scales, renormalise=True)
            out["normals"] = [x[:B] for x in normals]
            if self.uses_prev_geometry:
                out["normals_prev"] = [x[B:] for x in normals]
        if self.uses_pose:
            out["T_t_to_prev"], _ = self.run_net(self.pose_net, image, _require(batch, "image_prev"))
        return out

    def extra_losses(self, inputs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Hook for subclasses: more weighted loss terms, added to the total and logged as ``loss_<name>``.

        Args:
            inputs: the batch and the predictions at one scale (the keys the CompositeLoss sees).
        """
        return {}

    def compute_loss(self, batch: Mapping[str, torch.Tensor], predictions: Mapping[str, Any]) -> CompositeOutput:
        """The loss at every predicted scale (averaged), plus :meth:`extra_losses`."""
        n_scales = len(predictions["inv_depth"])
        totals, weighted, raw, maps = [], {}, {}, {}
        autocast_off = torch.autocast(self.device.type, enabled=False) if self.loss_in_float32 else nullcontext()
        level = batch
        for s in range(n_scales):
            level = _batch_at(level, predictions["inv_depth"][s].shape[-2:], full=batch)
            inputs = dict(level)
            for k, v in predictions.items():
                inputs[k] = v[s] if isinstance(v, list) else v
            with autocast_off, shared_geometry():  # the prior of a subclass shares the loss terms' geometry
                if self.loss_in_float32:
                    inputs = {k: v.float() if torch.is_tensor(v) and v.is_floating_point() else v
                              for k, v in inputs.items()}
                out = self.loss(inputs)
                extra = self.extra_losses(inputs)
            total = out.total + sum(extra.values()) if extra else out.total
            totals.append(total)
            for k, v in {**out.weighted, **extra}.items():
                weighted[k] = weighted.get(k, 0) + v / n_scales
            for k, v in {**out.raw, **extra}.items():
                raw[k] = raw.get(k, 0) + v / n_scales
            if s == 0:
                maps = out.maps
        return CompositeOutput(torch.stack(totals).mean(), weighted, raw, maps)

    # ---- training and validation -----------------------------------------------------------------------------

    def training_step(self, batch: Mapping[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        """The loss of one batch (8-bit images a datamodule has not finished, from a bare DataLoader, made float
        first). Its detached terms stay in ``self.last_train_output`` (a CompositeOutput without maps) for callbacks
        that inspect the step: the non-finite guard names the term that went bad from it. A batch key ``skipped``
        (samples dropped for a bad file, KITTI's ``on_bad_file="skip"``) is added up and logged as
        ``train/skipped_samples``, the count since the run (or resume) started, summed over ranks.
        """
        batch = finish_images(batch)
        out = self.compute_loss(batch, self.predict_geometry(batch))
        self.last_train_output = CompositeOutput(
            out.total.detach(), {k: v.detach() for k, v in out.weighted.items()},
            {k: v.detach() for k, v in out.raw.items()})
        B = batch["image"].shape[0]
        self.log_dict(out.log_dict("train"), on_step=True, on_epoch=False, batch_size=B)
        if "skipped" in batch:
            self.skipped_samples = getattr(self, "skipped_samples", 0) + int(batch["skipped"])
            self.log("train/skipped_samples", float(self.skipped_samples), on_step=True, on_epoch=False,
                     batch_size=B, sync_dist=True, reduce_fx="sum")
        return out.total

    def validation_step(self, batch: Mapping[str, torch.Tensor], batch_idx: int) -> None:
        self._evaluate(batch, "val")

    def test_step(self, batch: Mapping[str, torch.Tensor], batch_idx: int) -> None:
        self._evaluate(batch, "test")

    def _evaluate(self, batch: Mapping[str, torch.Tensor] | None, prefix: str) -> None:
        if batch is None:  # every sample of the batch was a bad file, skipped (KITTI's on_bad_file="skip")
            return
        B = batch["image"].shape[0]
        predictions = None
        if all(k in batch for k in ("image_prev", "image_stereo")):
            predictions = self.predict_geometry(batch)
            out = self.compute_loss(batch, predictions)
            self.log_dict(out.log_dict(prefix), on_epoch=True, batch_size=B, sync_dist=True)
        if "depth_gt" in batch:
            metrics = {f"{prefix}/{k}": v for k, v in self.geometry_metrics(batch, predictions).items()}
            self.log_dict(metrics, on_epoch=True, batch_size=B, sync_dist=True)

    def geometry_metrics(self, batch: Mapping[str, torch.Tensor], predictions: Mapping[str, Any] | None = None,
                         by_region: bool = False) -> dict[str, float]:
        """Depth metrics (metric scale, no median scaling: stereo fixes the scale) and normal angular errors
        of NormalNet (``normals_net_*``) and of normals computed from the predicted depth
        (``normals_from_depth_*``), per image and averaged over the batch.

        Args:
            batch: with ``image`` and ``depth_gt`` (``normals_gt`` for the normal errors).
            predictions: :meth:`predict_geometry` of this batch, when the caller has it: its finest level is what
                ``self(image)`` would give, so the nets do not run a second time.
            by_region: also ``<region>_abs_rel``, ``<region>_a1``, ``<region>_<normals>_mean`` and
                ``<region>_fraction`` for the regions of :func:`selfsup_geo.eval.regions.region_masks`
                (low-texture / textured, tilted / fronto-parallel; needs ``normals_gt``), and moving / static
                where the batch has ``moving_mask``.
        """
        pred = self._full_resolution(batch["image"], predictions)
        normals_net = pred["normals"] if self.normal_net is not None and self.uses_normals else None
        return batch_geometry_metrics(batch, pred["depth"], normals_net, self.min_depth, self.max_depth, by_region)

    def _full_resolution(self, image: torch.Tensor, predictions: Mapping[str, Any] | None) -> dict[str, torch.Tensor]:
        """``self(image)``, taken from ``predictions`` where they hold it at the image's size."""
        def finest(key):
            levels = (predictions or {}).get(key)
            ok = isinstance(levels, (list, tuple)) and levels and levels[0].shape[-2:] == image.shape[-2:]
            return levels[0] if ok else None

        inv, normals = finest("inv_depth"), finest("normals")
        needs_normals = self.normal_net is not None and self.uses_normals
        if inv is None or (needs_normals and normals is None):
            return self(image)
        out = {"inv_depth": inv, "depth": inv_depth_to_depth(inv)}
        if needs_normals:
            out["normals"] = normals
        return out

    # ---- optimisation ----------------------------------------------------------------------------------------

    def configure_optimizers(self):
        factory = self.optimizer_factory or (lambda p: torch.optim.Adam(p, lr=1e-3, betas=(0.9, 0.999), eps=1e-8))
        optimizer = factory(self.parameters())
        if self.scheduler_factory is None:
            return optimizer
        scheduler = {"scheduler": self.scheduler_factory(optimizer), "interval": self.scheduler_interval}
        if isinstance(scheduler["scheduler"], torch.optim.lr_scheduler.ReduceLROnPlateau):
            scheduler["monitor"] = self.scheduler_monitor
        return {"optimizer": optimizer, "lr_scheduler": scheduler}

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        if self.run_config is not None:
            checkpoint["selfsup_geo_config"] = self.run_config
