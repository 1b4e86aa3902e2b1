"""The command ``python -m selfsup_geo.predict`` (conf/predict.yaml): check the config, read the frames, run the
nets in batches, write every frame's outputs and predictions.json."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from ..checkpoint import CheckpointError, load_module
from ..config import CONFIG_DIR
from ..geometry import resize_intrinsics
from ..process import apply_process_settings
from .errors import PredictError
from .inputs import Frame, list_frames
from .intrinsics import default_intrinsics, load_intrinsics
from .predictor import Predictor, net_size, pick_device
from .writers import depth_display_range, save_frame

__all__ = ["main", "predict"]

log = logging.getLogger(__name__)


def predict(cfg: DictConfig) -> dict:
    """Run the configured prediction (conf/predict.yaml); returns the predictions.json content."""
    from rich.progress import Progress

    # Cheap checks first, then the model.
    _check_mandatory(cfg, PredictError)
    apply_process_settings(cfg, PredictError)  # malloc keeping freed memory, the CPU kernels' backend
    device = pick_device(str(cfg.device))
    given_K = load_intrinsics(cfg.get("intrinsics"))
    if given_K is None:
        log.warning(
            "no intrinsics given: using KITTI's normalised ones at each image's size "
            "(fx = 0.58 W, fy = 1.92 H, centre); give intrinsics=<file> or [fx, fy, cx, cy] for point clouds "
            "of your camera"
        )
    depth_display_range(cfg)  # fail before any work
    stride, max_depth = cfg.ply.stride, cfg.ply.max_depth
    if cfg.save.ply and (int(stride) < 1 or (max_depth is not None and max_depth <= 0)):
        raise PredictError(f"ply.stride={stride!r} must be >= 1, ply.max_depth={max_depth!r} > 0 or null")
    batch_size = int(cfg.batch_size)
    if batch_size < 1:
        raise PredictError(f"batch_size={batch_size}: expected a positive integer")
    total, frames = list_frames(cfg.input)
    module, run_cfg = load_module(cfg.ckpt_path, device=device)
    size = net_size(cfg, run_cfg)
    out_dir = Path(str(cfg.output)).expanduser()
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "predict_config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    predictor = Predictor(module, size, device)
    report = {"checkpoint": str(cfg.ckpt_path), "net_size": list(size), "frames": [], "skipped": []}

    def flush(pending: list[Frame]) -> None:
        for frame, pred in zip(pending, predictor([f.rgb for f in pending])):
            K = given_K if given_K is not None else default_intrinsics(*frame.rgb.shape[:2])
            entry = save_frame(out_dir, frame, pred, K, cfg)
            entry["K_net"] = resize_intrinsics(torch.from_numpy(K), frame.rgb.shape[:2], size).tolist()
            report["frames"].append(entry)
        pending.clear()

    pending: list[Frame] = []
    with Progress(disable=not cfg.get("progress", True)) as progress:
        task = progress.add_task("predicting", total=total)
        for frame in frames:
            if frame.error:
                log.warning("skipping %s", frame.error)
                report["skipped"].append({"source": frame.source, "reason": frame.error})
            else:
                pending.append(frame)
                if len(pending) == batch_size:
                    flush(pending)
            progress.advance(task)
        if pending:
            flush(pending)
    _warn_focal_length(report, size)
    (out_dir / "predictions.json").write_text(json.dumps(report, indent=1))
    if not report["frames"]:
        raise PredictError(
            f"no frame of {str(cfg.input)!r} could be read; skipped: "
            + "; ".join(s["reason"] for s in report["skipped"])
        )
    log.info(
        "%d frame(s) -> %s%s",
        len(report["frames"]),
        out_dir,
        f" ({len(report['skipped'])} skipped)" if report["skipped"] else "",
    )
    return report


def _check_mandatory(cfg: DictConfig, error: type[Exception]) -> None:
    """Name every ``???`` value left unset, with an example, instead of OmegaConf's traceback."""
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise error(f"mandatory value(s) not set: {', '.join(missing)} (e.g. {missing[0]}=...)")


def _warn_focal_length(report: dict, size: tuple[int, int]) -> None:
    """Metric depth from one image scales with the focal length: say so when the camera is not KITTI-like."""
    if not report["frames"]:
        return
    fx_net = report["frames"][0]["K_net"][0][0]
    fx_kitti = default_intrinsics(*size)[0, 0]
    ratio = fx_net / fx_kitti
    if not 0.8 <= ratio <= 1.25 or not math.isfinite(ratio):
        # An object of size S at depth Z spans f S / Z pixels; a net assuming KITTI's f reads Z f_kitti / f.
        log.warning(
            "your camera's focal length at the nets' size is %.1f px, KITTI's is %.1f px: a net trained on "
            "KITTI-like data judges depth for KITTI's focal length; multiply its depth by about %.2f",
            fx_net,
            fx_kitti,
            ratio,
        )


def _main(cfg: DictConfig) -> None:
    try:
        predict(cfg)
    except (PredictError, CheckpointError) as err:
        raise SystemExit(f"selfsup_geo.predict: {err}") from None


# Hydra names the job after the task function's module: "predict", as before the package (``--help`` says
# "predict is powered by Hydra"; ${hydra.job.name} is "predict"), not "cli". conf/ is found by absolute path.
_main.__module__ = __package__
main = hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="predict")(_main)
