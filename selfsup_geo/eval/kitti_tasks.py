"""Run a trained model through the three KITTI protocols: depth (Eigen test), normals (stereo 2015), pose (odometry).

Each ``run_*`` takes the loaded SelfSupGeoModule, the network input size and the evaluation config section, and
returns a JSON-ready dict: ``rows`` (table rows: name -> metrics) plus what the run used (counts, files, options).
The protocols themselves live in depth_protocol, normal_protocol and pose_metrics; this module only reads the
data, runs the nets and feeds them.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from .datasets import KittiDepthEvalDataset, Stereo2015NormalDataset, network_input
from .depth_protocol import DepthEvaluator
from .normal_protocol import NormalEvaluator
from .pose_metrics import evaluate_pose_sequence
from .scoring import add_depth, add_normals, has_trained_normal_net, model_outputs

__all__ = ["EvaluationInputError", "network_input", "run_depth", "run_normal", "run_pose"]

log = logging.getLogger(__name__)


class EvaluationInputError(ValueError):
    """An evaluation input that is missing or inconsistent; the message names the config key and the path."""


def progress_bar(enabled: bool = True):
    """A rich progress bar (or a no-op stand-in when disabled)."""
    if not enabled:
        return nullcontext(_NoProgress())
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TimeRemainingColumn())


class _NoProgress:
    def add_task(self, *args, **kwargs) -> int:
        return 0

    def advance(self, *args, **kwargs) -> None:
        pass


def require_path(path, key: str, kind: str = "file", hint: str = "") -> Path:
    """``path`` as a Path if it exists (a file or a folder), else EvaluationInputError naming ``key`` and path."""
    if path is None:
        raise EvaluationInputError(f"{key} is not set{': ' + hint if hint else ''}")
    p = Path(str(path)).expanduser()
    ok = p.is_file() if kind == "file" else p.is_dir()
    if not ok:
        raise EvaluationInputError(f"{key}={str(path)!r}: no such {kind}{' (' + hint + ')' if hint else ''}")
    return p


def _device_of(module: torch.nn.Module) -> torch.device:
    return next(module.parameters()).device


# ---- depth: Table I --------------------------------------------------------------------------------------------


def run_depth(module, size: tuple[int, int], data: Any, depth_cfg: Any, batch_size: int = 4, num_workers: int = 0,
              progress: bool = True) -> dict:
    """The Eigen protocol on ``data.split`` (default: the 697-line Eigen test split) of ``data.root``.

    Ground truth: ``data.gt_depths`` (an npz from ``python -m selfsup_geo.data.kitti.export_gt``, one map per split
    line) when set, else the velodyne scans projected on the fly (``generate_depth_map``, vel_depth=True).
    """
    from torch.utils.data import DataLoader

    root = require_path(data.root, "data.root", "dir", "the KITTI raw-data root, holding 2011_09_26/ ...")
    split = require_path(data.split, "data.split", "file", "an Eigen test split file, e.g. splits/eigen/test_files.txt")
    gt_depths = data.get("gt_depths")
    if gt_depths:
        gt_depths = require_path(gt_depths, "data.gt_depths", "file", "an npz written by export_gt")
    dataset = KittiDepthEvalDataset(root, split, size[0], size[1], gt_depths=gt_depths or None)
    evaluator = DepthEvaluator(float(depth_cfg.min_depth), float(depth_cfg.max_depth), _crop(depth_cfg.crop),
                               bool(depth_cfg.median_scaling))
    loader = DataLoader(dataset, batch_size=batch_size, num_workers=num_workers, shuffle=False,
                        collate_fn=collate_eval_items)
    with progress_bar(progress) as bar:
        task = bar.add_task("depth (Eigen test)", total=len(dataset))
        for images, items in loader:
            for output, item in zip(model_outputs(module, images), items):
                add_depth(evaluator, output, item)
                bar.advance(task)
    metrics = evaluator.result()
    return {"rows": {"ours": {k: metrics[k] for k in metrics if k not in ("n_images", "n_skipped")}},
            "n_images": metrics["n_images"], "n_skipped": metrics["n_skipped"], "split": str(split),
            "ground_truth": str(gt_depths) if gt_depths else "velodyne (generate_depth_map)",
            "crop": depth_cfg.crop, "median_scaling": bool(depth_cfg.median_scaling),
            "min_depth": float(depth_cfg.min_depth), "max_depth": float(depth_cfg.max_depth)}


def collate_eval_items(items: list[dict]) -> tuple[torch.Tensor, list[dict]]:
    """Stack the network inputs; keep the items (ground truth of varying sizes) as a list."""
    return torch.stack([item["image"] for item in items]), items


def _crop(value):
    return None if value in (None, "none", "None", "null") else str(value)


# ---- normals: Table II -----------------------------------------------------------------------------------------


def run_normal(module, size: tuple[int, int], data: Any, normal_cfg: Any, progress: bool = True) -> dict:
    """The stereo 2015 normal protocol (see normal_protocol): images not in ``data.train_split`` are scored.

    Images whose files are absent (e.g. a partial download) are skipped with a warning and counted.
    """
    root = require_path(data.stereo2015_root, "data.stereo2015_root", "dir",
                        "the KITTI stereo 2015 folder holding training/ and devkit/")
    require_path(root / "devkit" / "mapping" / "train_mapping.txt", "data.stereo2015_root", "file",
                 "devkit/mapping/train_mapping.txt of the stereo 2015 devkit is needed")
    train_split = require_path(data.train_split, "data.train_split", "file",
                               "the Eigen training split whose frames are dropped")
    crop = _crop(normal_cfg.crop)
    dataset = Stereo2015NormalDataset(root, train_split, size[0], size[1], match=str(normal_cfg.match), crop=crop,
                                      inpaint_solver=str(normal_cfg.inpaint_solver),
                                      cache_dir=normal_cfg.get("gt_cache") or None)
    count = len(dataset) if not normal_cfg.get("max_images") else min(len(dataset), int(normal_cfg.max_images))
    use_net = has_trained_normal_net(module)
    evaluator = NormalEvaluator(average=str(normal_cfg.average))
    with progress_bar(progress) as bar:
        task = bar.add_task("normals (stereo 2015)", total=count)
        for item in range(count):
            sample = dataset[item]
            output = model_outputs(module, sample["image"][None])[0]
            add_normals(evaluator, output, sample, crop, use_net)
            bar.advance(task)
    result = evaluator.result()
    rows = {name: {k: v for k, v in m.items() if k not in ("n_images", "n_pixels")} for name, m in result.items()}
    any_source = next(iter(result.values()))
    return {"rows": rows, "n_images": any_source["n_images"], "n_pixels": any_source["n_pixels"],
            "n_kept": len(dataset.kept), "n_dropped": len(dataset.dropped), "n_missing": dataset.missing,
            "train_split": str(train_split), "match": str(normal_cfg.match), "average": str(normal_cfg.average),
            "crop": normal_cfg.crop, "calibration": dict(dataset.calibration_sources)}


# ---- pose: odometry 09, 10 -------------------------------------------------------------------------------------


def run_pose(module, size: tuple[int, int], data: Any, pose_cfg: Any, batch_size: int = 4,
             progress: bool = True) -> dict:
    """PoseNet on consecutive frames of each odometry sequence, scored by ATE (5-frame snippets) and the devkit.

    The GT poses (poses/XX.txt) are camera 0's; PoseNet sees camera 2, so they are carried to camera 2 with the
    rig offset of calib.txt: T_cam2_i_to_world2 = T_0to2 T_cam0_i_to_world T_2to0 (a fixed ~6 cm translation).
    """
    from ..data.kitti import (
        odometry_calib_path,
        odometry_image_path,
        odometry_poses_path,
        read_image,
        read_odometry_calib,
        read_odometry_poses,
    )

    root = require_path(data.odometry_root, "data.odometry_root", "dir",
                        "the KITTI odometry folder holding sequences/ and poses/")
    rows = {}
    device = _device_of(module)
    sequences = [f"{int(s):02d}" for s in _as_list(pose_cfg.sequences)]
    with progress_bar(progress) as bar, torch.no_grad():
        for seq in sequences:
            poses_path = require_path(odometry_poses_path(root, seq), "pose.sequences", "file",
                                      f"ground-truth poses of sequence {seq}")
            poses = read_odometry_poses(poses_path)
            calib = read_odometry_calib(require_path(odometry_calib_path(root, seq), "pose.sequences", "file",
                                                     f"calib.txt of sequence {seq}"))
            images = [odometry_image_path(root, seq, i, cam=2) for i in range(len(poses))]
            absent = [p for p in images if not p.is_file()]
            if absent:
                raise EvaluationInputError(f"data.odometry_root={str(root)!r}: sequence {seq} has {len(poses)} "
                                           f"poses in {poses_path} but {len(absent)} of its images are missing, "
                                           f"e.g. {absent[0]}")
            task = bar.add_task(f"pose (sequence {seq})", total=len(images) - 1)
            pred = []
            previous = network_input(read_image(images[0]), size)
            pairs: list[tuple[torch.Tensor, torch.Tensor]] = []
            for path in images[1:]:
                current = network_input(read_image(path), size)
                pairs.append((current, previous))
                previous = current
                if len(pairs) == batch_size or path == images[-1]:
                    T, _ = module.pose_net(torch.cat([p[0] for p in pairs]).to(device),
                                           torch.cat([p[1] for p in pairs]).to(device))
                    pred.append(T.double().cpu().numpy())
                    bar.advance(task, len(pairs))
                    pairs = []
            T_0to2 = calib.cam0_to_cam(2)
            gt_cam2 = T_0to2 @ poses @ np.linalg.inv(T_0to2)
            rows[seq] = evaluate_pose_sequence(gt_cam2, _nearest_rigid(np.concatenate(pred)),
                                               int(pose_cfg.snippet_length))
    return {"rows": rows, "sequences": sequences, "snippet_length": int(pose_cfg.snippet_length)}


def _nearest_rigid(T: np.ndarray) -> np.ndarray:
    """Re-orthonormalise rotation blocks (float32 nets leave ~1e-7 drift; the metrics check rigidity)."""
    U, _, Vt = np.linalg.svd(T[:, :3, :3])
    out = T.copy()
    out[:, :3, :3] = U @ Vt
    out[:, 3] = [0.0, 0.0, 0.0, 1.0]
    return out


def _as_list(value) -> list:
    if isinstance(value, (int, str)):
        return [value]
    return list(value) if isinstance(value, Iterable) else [value]
