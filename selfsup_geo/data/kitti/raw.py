"""``KittiRawDataset``: stereo pairs at t and t-1 of KITTI raw drives listed in a monodepth2 split file.

A sample (dict of float32 tensors, no batch dimension), keys as the synthetic dataset and DESIGN.md:
    image, image_stereo, image_prev, image_prev_stereo (3,H,W) in [0,1]: reference / other camera at t and t-1
        (side 'l': reference image_02, other image_03; side 'r': the roles swap);
    K (3,3): P_rect intrinsics of the date, resized from S_rect to (H, W) as the image is (half-pixel correct);
    T_stereo (4,4): T_reference_to_other = translation(-b, 0, 0) for 'l', (+b, 0, 0) for 'r', with the baseline
        b = (P_rect_02[0,3] - P_rect_03[0,3]) / fx (~0.54 m);
    depth_gt (1,H,W) when ``load_depth_gt``: the Eigen-protocol velodyne depth (``generate_depth_map``,
        vel_depth=True) of the reference camera, at full size, carried to (H, W) by keeping in each network pixel
        the nearest of the full-size pixels it covers; 0 = unknown.
Flip augmentation mirrors every image (and depth_gt); a mirrored left image is what a right camera of a mirrored
world sees, so T_stereo changes sign and K's cx becomes W - 1 - cx. Photometric jitter is one affine colour map
for all images of a sample (so warps between them stay exact). Randomness comes from torch's global generator:
reproducible under ``seed_everything`` (Lightning seeds each worker), different every epoch.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset, default_collate

from ...geometry import resize_intrinsics, stereo_transform
from ..checks import positive_int
from .calib import KittiCalibration, load_raw_calibration
from .depth import generate_depth_map
from .errors import KittiFormatError, location
from .io import SplitEntry, raw_image_path, read_image, read_split_lines, resize_image, velodyne_path

log = logging.getLogger(__name__)

_LUMA = np.array([0.299, 0.587, 0.114], np.float32)
ON_BAD_FILE = ("error", "skip", "replace")


class KittiRawDataset(Dataset):
    """KITTI raw samples of one split file (see the module docstring for the sample layout).

    Args:
        root: the raw-data root holding ``DATE/calib_*.txt`` and ``DATE/DATE_drive_NNNN_sync/``.
        split_file: monodepth2 split file (``DATE/DRIVE FRAME l|r`` per line).
        height, width: network input size; images of any date are resized to it.
        augment: photometric jitter (brightness, contrast, saturation, colour balance), one map per sample.
        flip: mirror the sample with probability 1/2 (geometrically exact, see the module docstring).
        load_depth_gt: add ``depth_gt`` from the velodyne scan of frame t.
        on_bad_file: "error" raises KittiFormatError naming the split file, line and file; "skip" logs a warning
            with the path and returns None (use :func:`collate_skip_bad`, which drops such samples and counts them);
            "replace" logs the same warning and returns the next line that loads instead, with ``skipped`` = 1
            (every sample then has ``skipped``, 0 or 1): batches keep their size, which training under DDP needs
            (a rank whose batch came back empty would skip a step the other ranks take, and they would wait).
        with_stereo, with_prev: load the other camera, and frame t-1 (a test set needs neither).
        prev_stereo: with both, also the other camera at t-1 (``image_prev_stereo``); no term of the paper reads it
            (conf/data/kitti_eigen.yaml: false, a quarter fewer images decoded per training sample, and the file
            need not exist).

    Raises at construction (KittiFormatError): missing root, missing/empty/malformed split file, a date whose
    calibration is missing or malformed. The files of a line are checked when it is loaded.
    """

    def __init__(
        self,
        root: str | Path,
        split_file: str | Path,
        height: int = 160,
        width: int = 608,
        augment: bool = False,
        flip: bool = False,
        load_depth_gt: bool = False,
        on_bad_file: str = "error",
        with_stereo: bool = True,
        with_prev: bool = True,
        prev_stereo: bool = True,
    ) -> None:
        self.root, self.split_file = Path(root), Path(split_file)
        if not self.root.is_dir():
            raise KittiFormatError(f"{self.root}: KITTI raw-data root not found (set data.root to the folder "
                                   "holding the date folders, e.g. 2011_09_26/)")  # fmt: skip
        if on_bad_file not in ON_BAD_FILE:
            raise ValueError(f"on_bad_file must be one of {ON_BAD_FILE}, got {on_bad_file!r}")
        self.height, self.width = positive_int("height", height), positive_int("width", width)
        self.with_stereo, self.with_prev = bool(with_stereo), bool(with_prev)
        self.prev_stereo = bool(prev_stereo)
        self.augment, self.flip, self.load_depth_gt = bool(augment), bool(flip), bool(load_depth_gt)
        self.on_bad_file = on_bad_file
        self.lines: list[tuple[int, SplitEntry]] = read_split_lines(self.split_file)
        self.calibrations: dict[str, KittiCalibration] = {}
        for number, entry in self.lines:
            if len(Path(entry.folder).parts) < 2:
                raise KittiFormatError(f"{location(self.split_file, number)}: folder {entry.folder!r} is not "
                                       "DATE/DATE_drive_NNNN_sync (the calibration lives in DATE/)")  # fmt: skip
            if entry.date not in self.calibrations:
                try:
                    self.calibrations[entry.date] = load_raw_calibration(self.root / entry.date)
                except KittiFormatError as err:
                    raise KittiFormatError(f"{err} (needed by {location(self.split_file, number)})") from None

    def __len__(self) -> int:
        return len(self.lines)

    @property
    def entries(self) -> list[SplitEntry]:
        return [entry for _, entry in self.lines]

    def calibration(self, index: int) -> KittiCalibration:
        return self.calibrations[self.lines[index][1].date]

    def intrinsics(self, index: int) -> np.ndarray:
        """(3,3) K of sample ``index`` at (height, width), before any flip."""
        calib, entry = self.calibration(index), self.lines[index][1]
        K = torch.from_numpy(calib.K(entry.cam))[None]
        return resize_intrinsics(K, calib.image_size, (self.height, self.width))[0].numpy()

    def __getitem__(self, index: int) -> dict[str, torch.Tensor] | None:
        if not 0 <= index < len(self.lines):
            raise IndexError(f"index {index} out of range for {len(self.lines)} lines of {self.split_file}")
        tries = len(self.lines) if self.on_bad_file == "replace" else 1
        for offset in range(tries):
            line = (index + offset) % len(self.lines)
            number, entry = self.lines[line]
            try:
                sample = self._load(line, entry)
            except KittiFormatError as err:
                message = f"{location(self.split_file, number)} ({entry.folder} {entry.frame} {entry.side}): {err}"
                if self.on_bad_file == "error":
                    raise KittiFormatError(message) from None
                log.warning("skipping a sample with a bad file: %s", message)
                if self.on_bad_file == "skip":
                    return None
                continue
            if self.on_bad_file == "replace":
                sample["skipped"] = torch.tensor(int(offset > 0), dtype=torch.int64)
            return sample
        raise KittiFormatError(f"{self.split_file}: none of its {len(self.lines)} lines loads (each has a bad file, "
                               "see the warnings above); on_bad_file='replace' has no sample to put in their place")

    def _load(self, index: int, entry: SplitEntry) -> dict[str, torch.Tensor]:
        calib = self.calibration(index)
        ref, other = (2, 3) if entry.side == "l" else (3, 2)
        views = {"image": (entry.frame, ref)}
        if self.with_stereo:
            views["image_stereo"] = (entry.frame, other)
        if self.with_prev:
            if entry.frame == 0:
                raise KittiFormatError("frame 0 has no previous frame (training lines need frame t-1: list frames >= 1)")
            views["image_prev"] = (entry.frame - 1, ref)
            if self.with_stereo and self.prev_stereo:
                views["image_prev_stereo"] = (entry.frame - 1, other)
        # Check every file of the line before decoding anything, so the message names the first missing one.
        paths = {key: raw_image_path(self.root, entry.folder, frame, cam) for key, (frame, cam) in views.items()}
        if self.load_depth_gt:
            paths["depth_gt"] = velodyne_path(self.root, entry.folder, entry.frame)
        for key, path in paths.items():
            if not path.is_file():
                what = "previous frame" if key.startswith("image_prev") else "frame"
                raise KittiFormatError(f"{path}: {what} not found")
        images = {key: self._image(paths[key], calib) for key in views}
        K = self.intrinsics(index)
        sign = -1.0 if entry.side == "l" else 1.0  # T_ref_to_other: the other camera is at +b ('l') or -b ('r')
        depth = None
        if self.load_depth_gt:
            depth = _downsample_sparse(generate_depth_map(calib, paths["depth_gt"], cam=ref, vel_depth=True),
                                       (self.height, self.width))  # fmt: skip
        if self.flip and torch.rand(()) < 0.5:
            images = {k: np.ascontiguousarray(v[:, ::-1]) for k, v in images.items()}
            depth = None if depth is None else np.ascontiguousarray(depth[:, ::-1])
            K = K.copy()
            K[0, 2] = self.width - 1 - K[0, 2]
            sign = -sign
        if self.augment:
            colour_map = _random_colour_map()
            images = {k: colour_map(v) for k, v in images.items()}
        sample = {k: _tensor(v.transpose(2, 0, 1)) for k, v in images.items()}
        sample["K"] = _tensor(K)
        sample["T_stereo"] = stereo_transform(-sign * calib.baseline, dtype=torch.float32)[0]
        if depth is not None:
            sample["depth_gt"] = _tensor(depth[None])
        return sample

    def _image(self, path: Path, calib: KittiCalibration) -> np.ndarray:
        image = read_image(path)
        if image.shape[:2] != calib.image_size:
            (h, w), (H, W) = image.shape[:2], calib.image_size
            raise KittiFormatError(
                f"{path}: image is {h}x{w} (HxW), expected {H}x{W} from S_rect_02 of {calib.source} (every image "
                "of a date has the rectified size of its calibration)"
            )
        return resize_image(image, (self.height, self.width))


def _downsample_sparse(depth: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H0,W0) sparse depth (0 = unknown) -> (H,W): each network pixel keeps the nearest of the full-size pixels it
    covers (full-size pixel (r, c) lies in network pixel (floor((r + 1/2) H / H0), floor((c + 1/2) W / W0)))."""
    (H0, W0), (H, W) = depth.shape, size
    r, c = np.nonzero(depth)
    rr = np.minimum(((r + 0.5) * H / H0).astype(np.int64), H - 1)
    cc = np.minimum(((c + 0.5) * W / W0).astype(np.int64), W - 1)
    out = np.full(H * W, np.inf, np.float32)
    np.minimum.at(out, rr * W + cc, depth[r, c])
    out[~np.isfinite(out)] = 0.0
    return out.reshape(H, W)


def _random_colour_map():
    """One random affine colour map x -> clip(A x + b) for all images of a sample (brightness, contrast about 0.5,
    saturation about the luma, per-channel gains), drawn from torch's global generator."""
    brightness, contrast, saturation = (0.8 + 0.4 * torch.rand(3)).tolist()
    gains = (0.95 + 0.1 * torch.rand(3)).numpy() * brightness
    towards_grey = saturation * np.eye(3) + (1.0 - saturation) * _LUMA[None, :]
    A = (towards_grey @ np.diag(gains) * contrast).astype(np.float32)
    b = (towards_grey @ np.full(3, 0.5 - 0.5 * contrast)).astype(np.float32)

    def colour_map(image: np.ndarray) -> np.ndarray:  # (H, W, 3)
        return np.clip(image @ A.T + b, 0.0, 1.0)

    return colour_map


def _tensor(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a, np.float32))


def collate_skip_bad(samples: Sequence[dict[str, torch.Tensor] | None]) -> dict[str, torch.Tensor] | None:
    """``default_collate`` of the samples that loaded, plus ``skipped`` (0-dim int64 tensor): how many of this
    batch had a bad file, dropped (``on_bad_file="skip"`` returns None for them) or replaced (``"replace"``: their
    own ``skipped`` keys, added up). None when every sample was dropped (Lightning's training loop skips a None
    batch with a warning; the data module's training split uses "replace", so that never happens there)."""
    good = [s for s in samples if s is not None]
    if not good:
        log.warning("every sample of a batch of %d had a bad file; the batch is skipped", len(samples))
        return None
    batch = default_collate(good)
    replaced = int(batch.pop("skipped").sum()) if "skipped" in batch else 0
    batch["skipped"] = torch.tensor(len(samples) - len(good) + replaced, dtype=torch.int64)
    return batch
