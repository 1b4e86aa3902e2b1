"""``SyntheticStreetDataset``: the synthetic world's samples as a torch Dataset (its LightningDataModule is in
``datamodule.py``).

Every sample is a pure function of (seed, split, index): scenes are keyed by (seed, split code, scene number), so
splits never share a scene, and all randomness (scene, sensor noise, augmentation) comes from
``numpy.random.default_rng`` seeded with such keys, never from global state. The same sample comes back in any
process, with any number of workers, in any order.

Images are 8-bit, as a camera's are: exposed, noisy, rounded to k / 255, then augmented (``photometry.py``). The cache (``cache_dir``, ``cache.py``) stores exactly
what the renderer produces before augmentation (8-bit images, float32 depth, normals and poses), so a sample read
from it is bit for bit the sample rendered afresh.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import scipy
import torch
from torch.utils.data import Dataset

from ...geometry import stereo_transform
from ..checks import non_negative, non_negative_int, positive_int, true_or_false
from .cache import RenderCache, cache_key, check_codec, code_version
from .camera import BASELINE, kitti_intrinsics
from .delivery import sample_tensors
from .photometry import colour_map, expose, normal_quantiles, to_8bit
from .plain import check_plain_share
from .traffic import check_moving_cars, scene_flow
from .world import SyntheticWorld

SPLITS = {"train": 0, "val": 1, "test": 2}
_FRAME_OFFSET = 1 << 20  # frames may be negative (previous frames of frame 0); SeedSequence wants >= 0
# The version of the code that produces a sample (render cache key): computed when the renderer is imported, so it
# describes the code this process runs even if the sources are edited later.
CODE_VERSION = code_version(extra=(inspect.getsource(stereo_transform), f"numpy {np.__version__}",
                                   f"scipy {scipy.__version__}",  # scipy: the sensor noise's normal quantiles
                                   # the renderer's numba kernels (bit for bit numpy's, tested; versioned all
                                   # the same)
                                   *((Path(__file__).parents[2] / "kernels" / name).read_text()
                                     for name in ("noise.py", "raycast.py", "hits.py", "shaders.py"))))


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
        sensor_effects: per-image exposure gain and Gaussian noise, keyed on (scene, frame, camera) (the noise drawn as
            one of 2**16 equally likely normal quantiles per value: ``photometry.normal_quantiles``).
        noise_std: std of the sensor noise (image units). exposure_jitter: gain drawn in [1 - j, 1 + j].
        moving_cars: p in [0, 1]: each driving lane moves, and a lead car moves with the camera, with probability p
            (``traffic``; docs/data.md, "Moving cars"). 0 (default): the static world; > 0 adds the keys below.
        plain_share: share in [0, 1] of the surfaces painted in one flat colour, no texture (``plain.paint_plain``;
            docs/data.md, "Textureless surfaces"). 0 (default): the textured world.
        cache_dir: directory of the render cache (``RenderCache``; ``~`` expanded), or None / "" for none. A sample
            is rendered once, stored under a key of every option above but ``augment`` (applied after the cache)
            and of the renderer's code version, and read back afterwards: the same tensors, several times faster.
        cache_codec: how the cache stores a sample: "raw" (the bytes as they are, read without decoding) or
            "compressed" (PNG and zlib, about 1.5x the CPU per read; ``cache.py``); sizes in docs/data.md, "Render
            cache". Each codec has its own entries.
        prev_stereo: render the right images of the previous frames (``image_prev_stereo``, ``image_prev_{j}_stereo``),
            which none of the paper's six terms reads (L_P warps I_R^t and I_L^{t-1}). True (default).
        prev_ground_truth: deliver the depth and normals of the previous frames (``depth_gt_prev``,
            ``normals_gt_prev`` and their ``_{j}`` twins), which no loss term, metric or evaluation reads. True (default).
        ground_truth: deliver the depth and normals at t (``depth_gt``, ``normals_gt``), which in training only the
            bounds and supervised terms read (the datamodule's ``train_ground_truth: auto``). True (default).
            For these three, False leaves the keys out (and their rendering or bytes), every other tensor bit for
            bit the same (docs/data.md, "Data module and configuration").
        reference_only: deliver only what the metrics read: the left image at t and its truth (``image``,
            ``depth_gt``, ``normals_gt``, ``K``, ``T_stereo``, and with moving cars ``moving_mask``, ``moving_id``,
            ``scene_flow``), one view rendered instead of three or four; bit for bit the full sample's tensors.
            The loss needs the other views, so a split built this way is scored but has no loss. False (default).
        deliver_8bit: images as the camera's bytes, (3,H,W) uint8, and the augmentation (if any) as the keys
            ``colour_matrix`` (3,3) and ``colour_offset`` (3,) instead of applied; ``selfsup_geo.data.finish_images``
            turns them into the float images below, on the device (``data/images.py``). False (default): floats.

    Images are quantised to 8 bits (k / 255) after the sensor effects and before augmentation, as a camera's are.

    A sample (dict of float32 tensors, no batch dimension):
        image, image_stereo, image_prev, image_prev_stereo (3,H,W) in [0,1]: left/right at t and t-1 (the last
        only with ``prev_stereo``);
        K (3,3); T_stereo (4,4) T_left_to_right; pose_gt (4,4) T_t_to_prev;
        depth_gt (1,H,W) z-depth, 0 = sky; normals_gt (3,H,W) unit, camera frame, facing the camera, 0 = sky (with
        ``ground_truth``);
        depth_gt_prev (1,H,W), normals_gt_prev (3,H,W): the same at t-1 (in camera t-1; with ``prev_ground_truth``);
        for j = 2..num_prev_frames: image_prev_{j}, image_prev_{j}_stereo (with ``prev_stereo``), pose_gt_{j}
        (T_t_to_(t-j)), depth_gt_prev_{j}, normals_gt_prev_{j} (with ``prev_ground_truth``);
        with moving_cars > 0: moving_mask (1,H,W) bool, moving_id (1,H,W) int64 (0 static, k the k-th moving car),
        scene_flow (3,H,W) float32 m, camera t: X_t(p) - X_(t-1)(same material point), 0 on the static world.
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
        cache_dir: str | os.PathLike | None = None,
        moving_cars: float = 0.0,
        cache_codec: str = "raw",
        deliver_8bit: bool = False,
        plain_share: float = 0.0,
        prev_stereo: bool = True,
        prev_ground_truth: bool = True,
        reference_only: bool = False,
        ground_truth: bool = True,
    ) -> None:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
        self.split, self.seed = split, non_negative_int("seed", seed)
        self.num_samples = positive_int("num_samples", num_samples)
        self.height = positive_int("height", height)
        self.width = positive_int("width", width)
        self.frames_per_scene = positive_int("frames_per_scene", frames_per_scene)
        self.num_prev_frames = positive_int("num_prev_frames", num_prev_frames)
        self.augment, self.sensor_effects = bool(augment), bool(sensor_effects)
        self.deliver_8bit = bool(deliver_8bit)
        self.prev_stereo = true_or_false("prev_stereo", prev_stereo)
        self.prev_ground_truth = true_or_false("prev_ground_truth", prev_ground_truth)
        self.reference_only = true_or_false("reference_only", reference_only)
        self.ground_truth = true_or_false("ground_truth", ground_truth)
        if self.reference_only and not self.ground_truth:
            raise ValueError("reference_only=True delivers what the metrics read, the truth at t among it: "
                             "it needs ground_truth=True")
        self.noise_std = non_negative("noise_std", noise_std)
        self._noise_table = None  # noise_std times the normal quantiles, made when first needed
        self.exposure_jitter = non_negative("exposure_jitter", exposure_jitter)
        if self.exposure_jitter >= 1:
            raise ValueError(f"exposure_jitter must be below 1, got {exposure_jitter!r}")
        self.moving_cars = check_moving_cars(moving_cars)
        self.plain_share = check_plain_share(plain_share)
        self.K = kitti_intrinsics(self.height, self.width)
        self.T_stereo = stereo_transform(BASELINE)[0].double().numpy()
        if cache_dir is not None and not isinstance(cache_dir, (str, os.PathLike)):
            raise ValueError(f"cache_dir must be a path, an empty string or None, got {cache_dir!r}")
        self.cache_dir = Path(cache_dir).expanduser().absolute() if cache_dir else None
        options = {
            "seed": self.seed, "frames_per_scene": self.frames_per_scene, "num_prev_frames": self.num_prev_frames,
            "sensor_effects": self.sensor_effects, "noise_std": self.noise_std,
            "exposure_jitter": self.exposure_jitter, "moving_cars": self.moving_cars,
            # Only when set: the textured world's cache entries keep their key.
            **({"plain_share": self.plain_share} if self.plain_share > 0 else {}),
            **({} if self.prev_stereo else {"prev_stereo": False}),
            **({} if self.prev_ground_truth else {"prev_ground_truth": False}),
            **({"reference_only": True} if self.reference_only else {}),
            **({} if self.ground_truth else {"ground_truth": False}),
        }  # fmt: skip
        self.cache_codec = check_codec(cache_codec)
        self.cache_key = cache_key(self.split, self.height, self.width, options, CODE_VERSION, self.cache_codec)
        self.cache = None
        if self.cache_dir is not None:
            description = {"split": self.split, "height": self.height, "width": self.width, **options,
                           "code_version": CODE_VERSION, "codec": self.cache_codec}  # fmt: skip
            self.cache = RenderCache(self.cache_dir, self.cache_key, self._layout(), description, self.cache_codec)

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
        return SyntheticWorld.for_frames(self.scene_key(index), self.frames(index), self.moving_cars,
                                         self.plain_share)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        index = self._check(index)
        arrays = self.render(index) if self.cache is None else self.cache.get(index, self.render)
        colour = self.colour_map(index) if self.augment else None
        return sample_tensors(arrays, self.K, self.T_stereo, colour, self.deliver_8bit)

    def missing_from_cache(self, indices: Iterable[int]) -> list[int]:
        """Those of ``indices`` (checked) that have no entry in the render cache, in order; all of them without a
        cache. An entry that is there but corrupt counts as present: reading it re-renders it."""
        indices = [self._check(int(i)) for i in indices]
        if self.cache is None:
            return indices
        return [i for i in indices if not self.cache.path(i).is_file()]

    def fill_cache(self, index: int) -> None:
        """Render sample ``index`` into the render cache unless it is there already (``data/prefill.py``)."""
        if self.cache is None:
            raise ValueError("fill_cache needs a render cache: this dataset was built with cache_dir=None")
        index = self._check(index)
        if not self.cache.path(index).is_file():
            self.cache.store(index, self.render(index))

    def render(self, index: int) -> dict[str, np.ndarray]:
        """What the render cache stores for sample ``index``, rendered afresh (``_layout`` names its arrays): the
        sample before augmentation, with images as 8-bit (H,W,3) arrays and everything else float32."""
        key, frames, world = self.scene_key(index), self.frames(index), self.world(index)
        poses = [world.camera_pose(f) for f in frames]
        arrays: dict[str, np.ndarray] = {}
        for j, (frame, pose) in enumerate(zip(frames, poses)):
            if j >= 1 and self.reference_only:
                break
            now = world.at(frame)  # the moving cars where they are at this frame (the world itself if static)
            views = [(0, now.render(pose, self.K, self.height, self.width))]
            if (j == 0 or self.prev_stereo) and not self.reference_only:
                views.append((1, now.render(self.T_stereo @ pose, self.K, self.height, self.width)))
            left, suffix = views[0][1], _suffix(j)
            for cam, view in views:
                image = self._sensor(view.image.transpose(2, 0, 1), key, frame, cam)  # (3,H,W), contiguous
                arrays["image" + suffix + ("_stereo" if cam else "")] = to_8bit(image)
            if self._delivers_truth(j):
                arrays["depth_gt" + suffix] = _float32(left.depth[None])
                arrays["normals_gt" + suffix] = _float32(left.normals.transpose(2, 0, 1))
            if j >= 1:
                arrays["pose_gt" if j == 1 else f"pose_gt_{j}"] = _float32(pose @ np.linalg.inv(poses[0]))
            if j == 0 and world.traffic is not None:
                flow, arrays["moving_id"] = scene_flow(world.traffic, left, pose, self.K, frame, frames[1])
                arrays["scene_flow"] = flow
        return arrays

    def _layout(self) -> dict[str, tuple[tuple[int, ...], str]]:
        """Names, shapes and dtypes of the arrays of :meth:`render`, in the order of a sample's keys."""
        H, W = self.height, self.width
        layout: dict[str, tuple[tuple[int, ...], str]] = {}
        for j in range(1 if self.reference_only else self.num_prev_frames + 1):
            suffix = _suffix(j)
            layout["image" + suffix] = ((H, W, 3), "uint8")
            if (j == 0 or self.prev_stereo) and not self.reference_only:
                layout["image" + suffix + "_stereo"] = ((H, W, 3), "uint8")
            if self._delivers_truth(j):
                layout["depth_gt" + suffix] = ((1, H, W), "float32")
                layout["normals_gt" + suffix] = ((3, H, W), "float32")
            if j >= 1:
                layout["pose_gt" if j == 1 else f"pose_gt_{j}"] = ((4, 4), "float32")
            if j == 0 and self.moving_cars > 0:
                layout["moving_id"], layout["scene_flow"] = ((H, W), "uint8"), ((3, H, W), "float32")
        return layout

    def _delivers_truth(self, j: int) -> bool:
        """Whether the sample holds the depth and normals of frame t-j."""
        return self.ground_truth if j == 0 else self.prev_ground_truth

    def _check(self, index: int) -> int:
        if not 0 <= index < self.num_samples:
            raise IndexError(f"index {index} out of range for a dataset of {self.num_samples} samples")
        return int(index)

    def _sensor(self, image: np.ndarray, key: tuple[int, ...], frame: int, cam: int) -> np.ndarray:
        """Exposure gain and noise of one (3,H,W) exposure, keyed on the physical frame (a drive stays consistent)."""
        if not self.sensor_effects:
            return image
        if self._noise_table is None:
            self._noise_table = normal_quantiles() * np.float32(self.noise_std)
        rng = np.random.default_rng([*key, 2, frame + _FRAME_OFFSET, cam])
        return expose(image, rng, self.exposure_jitter, self._noise_table)

    def colour_map(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """The photometric augmentation of sample ``index``, ``x -> clip(A x + b, 0, 1)`` per pixel of every image
        of the sample: (A (3,3), b (3,)) float32 (``photometry.colour_map``). Pointwise, so warps between views stay
        exact."""
        return colour_map(np.random.default_rng([self.seed, SPLITS[self.split], self._check(index), 3]))


def _suffix(j: int) -> str:
    return "" if j == 0 else "_prev" if j == 1 else f"_prev_{j}"


def _float32(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, np.float32)
