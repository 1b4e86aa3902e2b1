"""``KittiDataModule``: KITTI raw training (eigen_zhou), validation with velodyne depth, and the Eigen test split."""

from __future__ import annotations

from pathlib import Path

from ..checks import true_false_or_auto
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
        train_ground_truth: training samples also have ``depth_gt``, the velodyne depth of frame t: True, False, or
            "auto" (default): at the start of ``fit``, only if the attached model reads it (:meth:`adapt_to_model`;
            ``loss=supervised``'s depth term does, the paper's terms do not); without a trainer, not.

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
        train_ground_truth: bool | str = "auto",
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        root = Path(root)
        split_dir = root / "splits" if split_dir is None else Path(split_dir)
        self._init_loading(batch_size, num_workers, seed, pin_memory)
        common = {"height": height, "width": width, "on_bad_file": on_bad_file, "prev_stereo": prev_stereo}
        # Built eagerly (nothing is decoded until indexed) so a bad root, split or calibration fails here.
        self.train_ground_truth = true_false_or_auto("train_ground_truth", train_ground_truth)
        self._train_args = (root, _split_path(split_dir, train_split))
        self._train_options = {**common, "augment": augment, "flip": flip,
                               "on_bad_file": "replace" if on_bad_file == "skip" else on_bad_file}
        self.train_set = self._training_split(self.train_ground_truth is True)
        self.val_set = KittiRawDataset(root, _split_path(split_dir, val_split), load_depth_gt=True, **common)
        self.test_set = (
            self.val_set if test_split is None else
            KittiRawDataset(root, _split_path(split_dir, test_split), with_stereo=False, with_prev=False,
                            load_depth_gt=True, **common)
        )  # fmt: skip

    def adapt_to_model(self, model) -> None:
        """With ``train_ground_truth: auto``, load the training split's velodyne depth only if ``model`` says it
        reads ``depth_gt`` in training (its ``training_inputs``). Unlike the synthetic world's truth, which is
        rendered anyway, a scan costs a decode and a projection per sample, and KITTI's training batches never had
        it: a model that cannot tell (``training_inputs`` None or missing) does not get it."""
        if self.train_ground_truth != "auto":
            return
        inputs = getattr(model, "training_inputs", None)
        wanted = inputs is not None and "depth_gt" in inputs
        if wanted != self.train_set.load_depth_gt:
            self.train_set = self._training_split(wanted)

    def _training_split(self, load_depth_gt: bool) -> KittiRawDataset:
        return KittiRawDataset(*self._train_args, load_depth_gt=load_depth_gt, **self._train_options)
