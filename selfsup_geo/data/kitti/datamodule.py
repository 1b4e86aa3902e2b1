"""``KittiDataModule``: KITTI raw training (eigen_zhou), validation with velodyne depth, and the Eigen test split."""

from __future__ import annotations

from pathlib import Path

from ..loading import SplitDataModule
from .raw import KittiRawDataset, collate_skip_bad


def _split_path(split_dir: Path, split: str | Path) -> Path:
    split = Path(split)
    return split if split.is_absolute() else split_dir / split


class KittiDataModule(SplitDataModule):
    """KITTI raw splits in monodepth2's format (docs/kitti.md).

    Args:
        root: raw-data root (``data.root``): the date folders, each with its calibration and drives.
        train_split, val_split, test_split: split files, relative to ``split_dir`` unless absolute; test_split None
            tests on the validation split (conf/data/kitti_eigen.yaml sets the Eigen test split).
        height, width: network input size (the paper: 160x608).
        augment, flip: photometric jitter and mirror augmentation of the training split.
        on_bad_file: "error" or "skip" (every split); skipped samples are counted in the batch key ``skipped``.
            The training split replaces a skipped sample by the next line that loads (``on_bad_file="replace"``), so
            its batches keep their size: under DDP a rank with an empty batch would skip a step the others take.
        split_dir: folder of the split files; None = ``root/splits`` (monodepth2's ``splits/`` copied there).
        seed: order of the shuffled training split.
        num_workers: > 0 uses persistent workers; pin_memory None = whether CUDA is available.
        prev_stereo: training and validation samples also have ``image_prev_stereo``, the other camera at t-1 (read
            by no term of the paper; conf/data/kitti_eigen.yaml: false).

    Training samples have both stereo pairs (the second without its other camera unless ``prev_stereo``);
    validation samples too, plus ``depth_gt`` (so the module's losses and
    depth metrics run on them); test samples only ``image``, ``K``, ``T_stereo`` and ``depth_gt``.
    """

    collate_fn = staticmethod(collate_skip_bad)

    def __init__(
        self,
        root: str | Path,
        train_split: str | Path = "eigen_zhou/train_files.txt",
        val_split: str | Path = "eigen_zhou/val_files.txt",
        test_split: str | Path | None = None,
        height: int = 160,
        width: int = 608,
        batch_size: int = 8,
        num_workers: int = 4,
        augment: bool = True,
        flip: bool = True,
        on_bad_file: str = "error",
        split_dir: str | Path | None = None,
        seed: int = 0,
        pin_memory: bool | None = None,
        prev_stereo: bool = True,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        root = Path(root)
        split_dir = root / "splits" if split_dir is None else Path(split_dir)
        self._init_loading(batch_size, num_workers, seed, pin_memory)
        common = {"height": height, "width": width, "on_bad_file": on_bad_file, "prev_stereo": prev_stereo}
        # Built eagerly (nothing is decoded until indexed) so a bad root, split or calibration fails here.
        train_common = {**common, "on_bad_file": "replace" if on_bad_file == "skip" else on_bad_file}
        self.train_set = KittiRawDataset(root, _split_path(split_dir, train_split), augment=augment, flip=flip,
                                         **train_common)  # fmt: skip
        self.val_set = KittiRawDataset(root, _split_path(split_dir, val_split), load_depth_gt=True, **common)
        self.test_set = (
            self.val_set if test_split is None else
            KittiRawDataset(root, _split_path(split_dir, test_split), with_stereo=False, with_prev=False,
                            load_depth_gt=True, **common)
        )  # fmt: skip
