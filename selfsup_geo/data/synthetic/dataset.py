"""``SyntheticStreetDataset`` (torch Dataset) and ``SyntheticDataModule`` (LightningDataModule).

Every sample is a pure function of (seed, split, index): scenes are keyed by (seed, split code, scene number), so
splits never share a scene, and all randomness (scene, sensor noise, augmentation) comes from
``numpy.random.default_rng`` seeded with such keys, never from global state. The same sample comes back in any
process, with any number of workers, in any order.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from ...geometry import stereo_transform
from ..loading import SplitDataModule
from .camera import BASELINE, kitti_intrinsics
from .world import SyntheticWorld

SPLITS = {"train": 0, "val": 1, "test": 2}
_FRAME_OFFSET = 1 << 20  # frames may be negative (previous frames of frame 0); SeedSequence wants >= 0
_LUMA = np.array([0.299, 0.587, 0.114], np.float32)


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _non_negative(name: str, value) -> float:
    if not isinstance(value, (int, float, np.number)) or isinstance(value, bool) or not value >= 0:
        raise ValueError(f"{name} must be a non-negative number, got {value!r}")
    return float(value)


class SyntheticStreetDataset(Dataset):
    """Stereo pairs at t and t-1 of procedural KITTI-like drives, with exact depth, normals and poses.

    Args:
        split: "train", "val" or "test"; splits draw from disjoint scene keys.
        num_samples: length of the dataset.
        height, width: output resolution; K is KITTI's normalised intrinsics at this size.
        seed: dataset seed; with (split, index) it determines everything.
        frames_per_scene: consecutive samples from one drive (1: every sample is its own street).
        num_prev_frames: previous stereo pairs per sample (1: t-1 only; j >= 2 adds keys with suffix ``_{j}``).
        augment: photometric jitter (brightness, contrast, saturation, colour balance), the same pointwise
            colour map for all images of a sample, never applied to ground truth; keyed on (seed, split, index),
            so it is fixed per sample (epoch-independent).
        sensor_effects: per-image exposure gain and Gaussian noise, keyed on (scene, frame, camera).
        noise_std: std of the sensor noise (image units). exposure_jitter: gain drawn in [1 - j, 1 + j].

    A sample (dict of float32 tensors, no batch dimension):
        image, image_stereo, image_prev, image_prev_stereo (3,H,W) in [0,1]: left/right at t and t-1;
        K (3,3); T_stereo (4,4) T_left_to_right; pose_gt (4,4) T_t_to_prev;
        depth_gt (1,H,W) z-depth, 0 = sky; normals_gt (3,H,W) unit, camera frame, facing the camera, 0 = sky;
        depth_gt_prev (1,H,W), normals_gt_prev (3,H,W): the same at t-1 (in camera t-1);
        for j = 2..num_prev_frames: image_prev_{j}, image_prev_{j}_stereo, pose_gt_{j} (T_t_to_(t-j)),
        depth_gt_prev_{j}, normals_gt_prev_{j}.
    """

    def __init__(
        self,
        split: str = "train",
        num_samples: int = 2000,
        height: int = 128,
        width: int = 416,
        seed: int = 0,
        frames_per_scene: int = 1,
        num_prev_frames: int = 1,
        augment: bool = False,
        sensor_effects: bool = True,
        noise_std: float = 0.01,
        exposure_jitter: float = 0.05,
    ) -> None:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.split, self.seed = split, int(seed)
        self.num_samples = _positive_int("num_samples", num_samples)
        self.height = _positive_int("height", height)
        self.width = _positive_int("width", width)
        self.frames_per_scene = _positive_int("frames_per_scene", frames_per_scene)
        self.num_prev_frames = _positive_int("num_prev_frames", num_prev_frames)
        self.augment, self.sensor_effects = bool(augment), bool(sensor_effects)
        self.noise_std = _non_negative("noise_std", noise_std)
        self.exposure_jitter = _non_negative("exposure_jitter", exposure_jitter)
        if self.exposure_jitter >= 1:
            raise ValueError(f"exposure_jitter must be below 1, got {exposure_jitter!r}")
        self.K = kitti_intrinsics(self.height, self.width)
        self.T_stereo = stereo_transform(BASELINE)[0].double().numpy()

    def __len__(self) -> int:
        return self.num_samples

    def scene_key(self, index: int) -> tuple[int, int, int]:
        """(seed, split code, scene number): the key of the street that sample ``index`` is taken from."""
        return self.seed, SPLITS[self.split], self._check(index) // self.frames_per_scene

    def frames(self, index: int) -> list[int]:
        """Frame numbers of the drive used by sample ``index``: [t, t-1, ..., t-num_prev_frames]."""
        t = self._check(index) % self.frames_per_scene
        return [t - j for j in range(self.num_prev_frames + 1)]

    def world(self, index: int) -> SyntheticWorld:
        """The stretch of street that sample ``index`` sees (for extra renders, e.g. the right view's depth)."""
        return SyntheticWorld.for_frames(self.scene_key(index), self.frames(index))

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        key, frames, world = self.scene_key(index), self.frames(index), self.world(index)
        colour_map = self._augmentation(index) if self.augment else None
        poses = [world.camera_pose(f) for f in frames]
        sample: dict[str, torch.Tensor] = {"K": _tensor(self.K), "T_stereo": _tensor(self.T_stereo)}
        for j, (frame, pose) in enumerate(zip(frames, poses)):
            left = world.render(pose, self.K, self.height, self.width)
            right = world.render(self.T_stereo @ pose, self.K, self.height, self.width)
            suffix = "" if j == 0 else "_prev" if j == 1 else f"_prev_{j}"
            for cam, view in ((0, left), (1, right)):
                image = self._sensor(view.image.transpose(2, 0, 1), key, frame, cam)  # (3,H,W), contiguous
                if colour_map is not None:
                    image = colour_map(image)
                sample["image" + suffix + ("_stereo" if cam else "")] = _tensor(image)
            sample["depth_gt" + suffix] = _tensor(left.depth[None])
            sample["normals_gt" + suffix] = _tensor(left.normals.transpose(2, 0, 1))
            if j >= 1:
                sample["pose_gt" if j == 1 else f"pose_gt_{j}"] = _tensor(pose @ np.linalg.inv(poses[0]))
        return sample

    def _check(self, index: int) -> int:
        if not 0 <= index < self.num_samples:
            raise IndexError(f"index {index} out of range for a dataset of {self.num_samples} samples")
        return int(index)

    def _sensor(self, image: np.ndarray, key: tuple[int, ...], frame: int, cam: int) -> np.ndarray:
        """Exposure gain and noise of one (3,H,W) exposure, keyed on the physical frame (a drive stays consistent)."""
        if not self.sensor_effects:
            return image
        rng = np.random.default_rng([*key, 2, frame + _FRAME_OFFSET, cam])
        gain = rng.uniform(1.0 - self.exposure_jitter, 1.0 + self.exposure_jitter)
        noise = rng.standard_normal(image.shape, dtype=np.float32) * np.float32(self.noise_std)
        return np.clip(image * np.float32(gain) + noise, 0.0, 1.0)

    def _augmentation(self, index: int):
        """A random pointwise colour map of (3,H,W) images; pointwise, so warps between views stay exact.

        Colour balance and brightness (gains), contrast about a fixed 0.5 and saturation about the luma are all
        affine in the colour, so they fold into one 3x3 matrix and an offset: x -> clip(A x + b).
        """
        rng = np.random.default_rng([self.seed, SPLITS[self.split], index, 3])
        brightness, contrast, saturation = rng.uniform(0.8, 1.2, 3)
        gains = rng.uniform(0.95, 1.05, 3) * brightness
        # towards_grey @ x = grey + saturation (x - grey), grey = luma . x
        towards_grey = saturation * np.eye(3) + (1.0 - saturation) * _LUMA[None, :]
        A = (towards_grey @ np.diag(gains) * contrast).astype(np.float32)
        b = (towards_grey @ np.full(3, 0.5 - 0.5 * contrast)).astype(np.float32)

        def colour_map(image: np.ndarray) -> np.ndarray:
            out = (A @ image.reshape(3, -1) + b[:, None]).reshape(image.shape)
            return np.clip(out, 0.0, 1.0, out=out)

        return colour_map


def _tensor(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a, np.float32))


class SyntheticDataModule(SplitDataModule):
    """Train / val / test splits of the synthetic street world (the default ``data`` of training).

    The training split is shuffled with a generator seeded by ``seed`` and augmented if ``augment``; validation and
    test are neither. Other arguments are those of ``SyntheticStreetDataset``. ``num_workers`` > 0 uses persistent
    workers; ``pin_memory`` defaults to whether CUDA is available.
    """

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
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        for name, n in (("num_train", num_train), ("num_val", num_val), ("num_test", num_test)):
            _positive_int(name, n)
        self._init_loading(batch_size, num_workers, seed, pin_memory)
        common = {
            "height": height, "width": width, "seed": seed, "frames_per_scene": frames_per_scene,
            "num_prev_frames": num_prev_frames, "sensor_effects": sensor_effects, "noise_std": noise_std,
            "exposure_jitter": exposure_jitter,
        }  # fmt: skip
        # Built eagerly (cheap: nothing is rendered until indexed) so bad arguments fail at construction.
        self.train_set = SyntheticStreetDataset("train", num_train, augment=augment, **common)
        self.val_set = SyntheticStreetDataset("val", num_val, **common)
        self.test_set = SyntheticStreetDataset("test", num_test, **common)
