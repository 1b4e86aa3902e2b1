"""The command line shared by the scripts that score trained checkpoints on the synthetic test split's first
images (normal_teachers.py, depth_bias.py, plane_winners.py): which images, at which size, and the datamodule."""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from selfsup_geo.data import SyntheticDataModule


def add_arguments(parser: argparse.ArgumentParser, images: int) -> None:
    """``runs``, ``--size``, ``--images`` (default ``images``), ``--num-test`` and ``--csv``."""
    parser.add_argument("runs", nargs="+", help="checkpoints or run directories (their checkpoints/last.ckpt)")
    parser.add_argument("--size", default="64x208", help="HxW of the test images (the runs' training size)")
    parser.add_argument("--images", type=int, default=images)
    parser.add_argument("--num-test", type=int, default=200, help="size of the test split the images come from")
    parser.add_argument("--csv", type=Path)


def test_datamodule(args: argparse.Namespace) -> tuple[SyntheticDataModule, int, int]:
    """One torch thread; the test split at ``--size`` in batches of 8, rendered here (no cache); and (H, W)."""
    torch.set_num_threads(1)
    height, width = (int(x) for x in args.size.split("x"))
    datamodule = SyntheticDataModule(height=height, width=width, batch_size=8, num_workers=0,
                                     num_test=args.num_test, cache_dir=None)
    datamodule.setup("test")
    return datamodule, height, width


def checkpoint_of(path: str | Path) -> Path:
    """A run directory's ``checkpoints/last.ckpt``, or the path itself when it is a file."""
    path = Path(path)
    return path / "checkpoints" / "last.ckpt" if path.is_dir() else path


def scored_batches(module, datamodule, images: int, min_depth: float = 0.1, max_depth: float = 80.0):
    """The test batches up to ``images`` images (whole batches), each as ``(batch, pred, depth, valid, masks)``:
    the module's full-resolution predictions, its depth clamped as the evaluation clamps it, the pixels with
    ground truth, and the region masks of ``selfsup_geo.eval.regions`` (with ``all``)."""
    from selfsup_geo.eval.regions import region_masks

    seen = 0
    with torch.no_grad():
        for batch in datamodule.test_dataloader():
            if seen >= images:
                return
            pred = module._full_resolution(batch["image"], module.predict_geometry(batch))
            depth = pred["depth"].float().clamp(min_depth, max_depth)
            gt = batch["depth_gt"].float()
            valid = (gt > min_depth) & (gt < max_depth)
            masks = {"all": valid, **region_masks(batch["image"], batch["normals_gt"], valid, depth_gt=gt)}
            yield batch, pred, depth, valid, masks
            seen += batch["image"].shape[0]
