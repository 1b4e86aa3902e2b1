"""VisualizationCallback: a picture of what the nets predict, every N training steps and at validation.

One block of lines per image: the image, predicted depth, NormalNet's normals, normals computed from the
predicted depth, ground-truth depth and normals when the batch has them, and the per-pixel map of every loss
term that makes one (``pl_module.compute_loss(...).maps``). The grid goes to TensorBoard
(``<stage>/visualization``) and to ``<trainer.default_root_dir>/visualizations/<stage>_step<step>.png``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.loggers import TensorBoardLogger
from lightning.pytorch.utilities import rank_zero_only, rank_zero_warn

from ..data.images import finish_images
from ..geometry import normals_from_depth
from ..visualize import colorize, colorize_depth, image_to_uint8, normals_to_rgb, save_png, titled_grid

__all__ = ["VisualizationCallback", "render_panels"]

_LOSS_INPUT_KEYS = ("image_prev", "image_stereo")  # without these a batch cannot be scored by the loss


class VisualizationCallback(L.Callback):
    """Log a grid of predictions, ground truth and loss maps (rank zero only, no gradients, a few images).

    Args:
        every_n_steps: during training, after every ``every_n_steps``-th optimiser step; 0 turns it off.
        num_images: rows of the grid (the first images of the batch).
        at_validation: also for the first batch of every validation run (never the sanity check).
        dirpath: folder of the PNGs; None is ``<trainer.default_root_dir>/visualizations``.
        cmap: colour map of depth (loss maps use viridis).
        columns: panels per line of the grid; an image's panels wrap onto several lines (None: one line).

    The nets run in eval mode for the picture (BatchNorm running statistics, as at inference) and are put
    back in the mode they were in.
    """

    def __init__(
        self,
        every_n_steps: int = 500,
        num_images: int = 2,
        at_validation: bool = True,
        dirpath: str | None = None,
        cmap: str = "magma",
        columns: int | None = 4,
    ):
        super().__init__()
        if isinstance(every_n_steps, bool) or not isinstance(every_n_steps, int) or every_n_steps < 0:
            raise ValueError(f"every_n_steps must be an integer >= 0 (0 = never), got {every_n_steps!r}")
        if isinstance(num_images, bool) or not isinstance(num_images, int) or num_images < 1:
            raise ValueError(f"num_images must be a positive integer, got {num_images!r}")
        self.every_n_steps, self.num_images, self.at_validation = every_n_steps, num_images, at_validation
        self.dirpath, self.cmap, self.columns = dirpath, cmap, columns
        self.last_titles: list[str] = []  # column titles of the last grid written (what tests and users read)
        self.last_path: Path | None = None
        self._last_train_step = 0

    def on_train_batch_end(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        outputs: Any,
        batch: Mapping[str, torch.Tensor],
        batch_idx: int,
    ) -> None:
        step = trainer.global_step  # already counts the optimiser step of this batch
        # With gradient accumulation several batches end on one step: draw the first only.
        if self.every_n_steps and step % self.every_n_steps == 0 and step > self._last_train_step:
            self._last_train_step = step
            self._log(trainer, pl_module, batch, "train")

    def on_validation_batch_end(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        outputs: Any,
        batch: Mapping[str, torch.Tensor],
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        if self.at_validation and batch_idx == 0 and dataloader_idx == 0 and not trainer.sanity_checking:
            self._log(trainer, pl_module, batch, "val")

    @rank_zero_only
    def _log(
        self, trainer: L.Trainer, pl_module: L.LightningModule, batch: Mapping[str, torch.Tensor], stage: str
    ) -> None:
        batch = finish_images(batch)  # a no-op unless the batch came through a bare DataLoader with 8-bit images
        n = min(self.num_images, batch["image"].shape[0])
        small = {
            k: v[:n] if torch.is_tensor(v) and v.ndim > 0 and v.shape[0] == batch["image"].shape[0] else v
            for k, v in batch.items()
        }
        was_training = pl_module.training
        pl_module.eval()
        try:
            with torch.no_grad():
                titles, rows = render_panels(pl_module, small, self.cmap)
            grid = titled_grid(rows, titles, self.columns)
        except Exception as err:  # noqa: BLE001 - a picture is never worth a training run
            rank_zero_warn(f"VisualizationCallback: no {stage} grid at step {trainer.global_step} "
                           f"({type(err).__name__}: {err}); training goes on")
            return
        finally:
            pl_module.train(was_training)
        step = trainer.global_step
        for logger in trainer.loggers:
            if isinstance(logger, TensorBoardLogger):
                logger.experiment.add_image(f"{stage}/visualization", grid, step, dataformats="HWC")
        root = Path(self.dirpath) if self.dirpath else Path(trainer.default_root_dir) / "visualizations"
        self.last_path = save_png(root / f"{stage}_step{step:07d}.png", grid)
        self.last_titles = titles


def render_panels(
    pl_module: L.LightningModule, batch: Mapping[str, torch.Tensor], cmap: str = "magma"
) -> tuple[list[str], list[list[np.ndarray]]]:
    """The grid's column titles and, per image, its tiles ((H, W, 3) uint8 RGB each).

    Depth panels of one row share a display range (that of the ground truth where there is one, else of the
    prediction), so prediction and ground truth compare by colour; each loss map is scaled to [0, its 99th
    percentile] over the shown images.
    """
    pred = pl_module(batch["image"])
    depth = pred["depth"].float()
    columns: dict[str, torch.Tensor] = {"image": batch["image"], "depth": depth}
    if "normals" in pred:
        columns["normals"] = pred["normals"]
    if "K" in batch:
        columns["normals_from_depth"] = normals_from_depth(depth, batch["K"].to(depth))
    for key in ("depth_gt", "normals_gt"):
        if key in batch:  # nearest: ground truth may be sparse (LiDAR) and must not be blended with "unknown"
            columns[key] = _resize_to(batch[key].float(), depth.shape[-2:])
    if all(k in batch for k in _LOSS_INPUT_KEYS):
        maps = pl_module.compute_loss(batch, pl_module.predict_geometry(batch)).maps
        for name, value in maps.items():
            columns[f"loss_{name}"] = _resize_to(value.float(), depth.shape[-2:])
    arrays = {k: v.detach().float().cpu().numpy() for k, v in columns.items()}
    loss_range = {k: float(np.percentile(v, 99)) for k, v in arrays.items() if k.startswith("loss_")}
    rows = []
    for b in range(depth.shape[0]):
        reference = arrays["depth_gt"][b, 0] if "depth_gt" in arrays else arrays["depth"][b, 0]
        _, depth_range = colorize_depth(reference, cmap=cmap)
        row = []
        for key, value in arrays.items():
            if key == "image":
                row.append(image_to_uint8(value[b]))
            elif key in ("depth", "depth_gt"):
                row.append(colorize_depth(value[b, 0], *depth_range, cmap=cmap)[0])
            elif key.startswith("normals"):
                row.append(normals_to_rgb(value[b]))
            else:
                row.append(colorize(value[b, 0], 0.0, max(loss_range[key], 1e-12), "viridis"))
        rows.append(row)
    return list(arrays), rows


def _resize_to(x: torch.Tensor, size) -> torch.Tensor:
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return torch.nn.functional.interpolate(x, size=tuple(size), mode="nearest")
