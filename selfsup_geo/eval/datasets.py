"""Evaluation datasets: the network input plus full-resolution ground truth, one image per item.

Every item is a dict with ``image`` (3, h, w) in [0, 1] at the network size and ``K`` (3, 3) at that size, and
ground truth at its own (full) size: ``depth_gt`` (H, W) metres, 0 = unknown, and/or ``normals_gt`` (3, H, W)
with ``normals_mask`` (H, W) bool and ``K_gt`` (3, 3) at (H, W). The evaluation callbacks and
``python -m selfsup_geo.evaluate`` read these keys; the synthetic dataset's items (image, depth_gt (1, H, W),
normals_gt, K, all at one size) are accepted too (see ``ground_truth_of``).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from ..data.kitti.io import resize_image
from ..geometry import resize_intrinsics
from .depth_protocol import crop_mask
from .normal_protocol import normal_ground_truth, select_normal_eval_images, stereo2015_calibration

__all__ = ["KittiDepthEvalDataset", "Stereo2015NormalDataset", "ground_truth_of", "network_input"]

log = logging.getLogger(__name__)


def network_input(rgb: np.ndarray, size: tuple[int, int]) -> torch.Tensor:
    """(H, W, 3) image in [0, 1] -> (1, 3, h, w) float32 tensor at the network size, resized as KittiRawDataset
    resizes training images (:func:`~selfsup_geo.data.kitti.io.resize_image`)."""
    rgb = resize_image(rgb, size)
    return torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1), np.float32))[None]


def _resolve_split(root: Path, split: str | Path, split_dir: str | Path | None) -> Path:
    split = Path(split)
    if split.is_absolute():
        return split
    return (root / "splits" if split_dir is None else Path(split_dir)) / split


class KittiDepthEvalDataset(Dataset):
    """Eigen-protocol items of a monodepth2 split: the reference image at (height, width) and its velodyne depth
    at the full image size (``generate_depth_map``, vel_depth=True), or the maps of an export_gt npz.

    Args:
        root: KITTI raw-data root; split: split file, relative to ``split_dir`` (default ``root/splits``) unless
        absolute; height, width: network input size; gt_depths: optional npz (one map per split line).
    """

    def __init__(self, root: str | Path, split: str | Path, height: int, width: int,
                 split_dir: str | Path | None = None, gt_depths: str | Path | None = None) -> None:
        from ..data.kitti import KittiFormatError, KittiRawDataset

        self.root = Path(root)
        self.split_file = _resolve_split(self.root, split, split_dir)
        self.raw = KittiRawDataset(self.root, self.split_file, height, width, with_stereo=False, with_prev=False)
        self.gt_maps = None
        if gt_depths is not None:
            path = Path(gt_depths)
            if not path.is_file():
                raise KittiFormatError(f"{path}: ground-truth npz not found (write it with python -m "
                                       "selfsup_geo.data.kitti.export_gt)")
            self.gt_maps = np.load(path, allow_pickle=True)["data"]
            if len(self.gt_maps) != len(self.raw):
                raise KittiFormatError(f"{path} holds {len(self.gt_maps)} depth maps but {self.split_file} has "
                                       f"{len(self.raw)} lines; export it for this split")

    def __len__(self) -> int:
        return len(self.raw)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        from ..data.kitti import generate_depth_map, velodyne_path

        sample = self.raw[index]
        entry = self.raw.entries[index]
        if self.gt_maps is not None:
            gt = self.gt_maps[index]
        else:
            scan = velodyne_path(self.root, entry.folder, entry.frame)
            gt = generate_depth_map(self.raw.calibration(index), scan, cam=entry.cam, vel_depth=True)
        return {"image": sample["image"], "K": sample["K"], "depth_gt": torch.from_numpy(np.asarray(gt, np.float32))}


class Stereo2015NormalDataset(Dataset):
    """Items of the stereo 2015 normal protocol (see normal_protocol): images not mapped to a frame of
    ``train_split``, with inpainted GT normals at full size (computed once per image, kept in memory and, with
    ``cache_dir``, on disk).

    Args:
        root: the stereo 2015 folder (training/, devkit/); train_split: the Eigen training split file, relative
        to ``split_dir`` (default ``raw_root/splits``, as the KITTI datamodule resolves splits) unless absolute;
        height, width: network input size; match: "frame" or "drive" (see ``select_normal_eval_images``);
        crop: scored region ("garg"); inpaint_solver: see ``fill_depth_colorization``; skip_missing: images
        listed in the mapping but absent on disk are skipped with a warning (else an error).
    """

    def __init__(self, root: str | Path, train_split: str | Path, height: int, width: int,
                 split_dir: str | Path | None = None, raw_root: str | Path | None = None, match: str = "frame",
                 crop: str | None = "garg", inpaint_solver: str = "mixed_precision",
                 cache_dir: str | Path | None = None, skip_missing: bool = True) -> None:
        from ..data.kitti import KittiFormatError, read_split_file, read_train_mapping, stereo2015_paths

        self.root, self.size = Path(root), (int(height), int(width))
        if not Path(train_split).is_absolute():
            if split_dir is None and raw_root is None:
                raise ValueError(f"train_split {str(train_split)!r} is relative: give split_dir or raw_root too")
            train_split = _resolve_split(Path(raw_root or "."), train_split, split_dir)
        if not self.root.is_dir():
            raise KittiFormatError(f"{self.root}: KITTI stereo 2015 folder not found (it holds training/ and devkit/)")
        mapping = read_train_mapping(self.root / "devkit" / "mapping" / "train_mapping.txt")
        self.kept, self.dropped = select_normal_eval_images(mapping, read_split_file(train_split), match)
        present = [i for i in self.kept if stereo2015_paths(self.root, i).image_2.is_file()]
        self.missing = len(self.kept) - len(present)
        if self.missing and not skip_missing:
            absent = next(i for i in self.kept if i not in present)
            raise KittiFormatError(f"{stereo2015_paths(self.root, absent).image_2}: stereo 2015 image not found "
                                   f"({self.missing} of the {len(self.kept)} images to score are absent)")
        if self.missing:
            log.warning("stereo 2015 normals: %d of the %d images to score are absent under %s; using %d",
                        self.missing, len(self.kept), self.root / "training", len(present))
        if not present:
            raise KittiFormatError(f"{self.root}: none of the {len(self.kept)} stereo 2015 images to score exists "
                                   "under training/image_2/")
        self.indices = present
        self.crop, self.inpaint_solver = crop, inpaint_solver
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.calibration_sources = {"file": 0, "default": 0}
        self._memory: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, item: int) -> dict[str, torch.Tensor]:
        from ..data.kitti import read_disparity_png, read_image, stereo2015_paths

        index = self.indices[item]
        paths = stereo2015_paths(self.root, index)
        rgb, disparity = read_image(paths.image_2), read_disparity_png(paths.disp_noc_0)
        calib = stereo2015_calibration(paths.calib, disparity.shape)
        self.calibration_sources["default" if calib.source == "default" else "file"] += 1
        normals, mask = self._ground_truth(index, rgb, disparity, calib)
        image = network_input(rgb, self.size)[0]
        K = resize_intrinsics(torch.from_numpy(calib.K)[None], disparity.shape, self.size)[0].float()
        return {"image": image, "K": K, "normals_gt": torch.from_numpy(normals),
                "normals_mask": torch.from_numpy(mask), "K_gt": torch.from_numpy(calib.K).float(),
                "index": torch.tensor(index)}

    def _ground_truth(self, index, rgb, disparity, calib) -> tuple[np.ndarray, np.ndarray]:
        if index in self._memory:
            return self._memory[index]
        name = f"{index:06d}_{self.crop}_{self.inpaint_solver}.npz"
        if self.cache_dir is not None and (self.cache_dir / name).is_file():
            stored = np.load(self.cache_dir / name)
            gt = stored["normals"], stored["mask"]
        else:
            gt = normal_ground_truth(rgb, disparity, calib, crop=self.crop, inpaint_solver=self.inpaint_solver)
            if self.cache_dir is not None:
                self.cache_dir.mkdir(parents=True, exist_ok=True)
                np.savez_compressed(self.cache_dir / name, normals=gt[0], mask=gt[1])
        self._memory[index] = gt
        return gt


def ground_truth_of(sample: dict, crop: str | None = None) -> dict[str, torch.Tensor]:
    """The ground truth of one evaluation item, normalised: ``depth`` (H, W) (0 = unknown) when present;
    ``normals`` (3, H, W), ``normals_mask`` (H, W) bool and ``K`` (3, 3) at the GT size when normals are present.

    Items without ``normals_mask`` score the pixels with depth (or with non-zero normals) inside ``crop``;
    items without ``K_gt`` take ``K`` resized from the image size to the GT size.
    """
    out: dict[str, torch.Tensor] = {}
    if "depth_gt" in sample:
        depth = torch.as_tensor(sample["depth_gt"]).float()
        out["depth"] = depth[0] if depth.dim() == 3 else depth
    if "normals_gt" in sample:
        normals = torch.as_tensor(sample["normals_gt"]).float()
        H, W = normals.shape[1:]
        if "normals_mask" in sample:
            mask = torch.as_tensor(sample["normals_mask"]).bool()
        else:
            has = out["depth"] > 0 if "depth" in out else normals.abs().sum(0) > 0
            mask = has & torch.from_numpy(crop_mask(crop, H, W))
        if "K_gt" in sample:
            K = torch.as_tensor(sample["K_gt"]).double()
        else:
            image_hw = tuple(sample["image"].shape[-2:])
            K = resize_intrinsics(torch.as_tensor(sample["K"]).double()[None], image_hw, (H, W))[0]
        out.update(normals=normals, normals_mask=mask, K=K)
    return out
