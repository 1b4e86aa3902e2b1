"""Depth and normals for your own pictures: ``python -m selfsup_geo.predict ckpt_path=.. input=.. output=..``

``input`` is an image, a folder of images or a video. For every frame, into ``output``:

- ``<name>_depth.npy``: metric depth in metres, float32 (H, W), at the input's size;
- ``<name>_normals.npy``: unit normals, float32 (H, W, 3), camera frame (x right, y down, z forward);
- ``<name>_depth.png``: depth coloured by inverse depth, with a colour bar in metres;
- ``<name>_normals.png``: normals as RGB (mapping in :mod:`selfsup_geo.visualize`);
- ``<name>.ply`` (``save.ply=true``): the coloured point cloud ``X = D(p) K^-1 p`` at the input's size;

and ``predictions.json`` (per frame: source, sizes, intrinsics at the input's and the net's size; skipped
files and why) plus ``predict_config.yaml``. Images are named by their file name, video frames by their index.

The nets run at the checkpoint's training size (``height``/``width`` override it): the image is resized with
OpenCV (area when shrinking, bilinear otherwise; both half-pixel-centred, as
:func:`~selfsup_geo.geometry.resize_intrinsics` assumes), and the inverse depth is upsampled back bilinearly
before ``D = 1 / (D_inv + 1e-4)``, so the depth is never interpolated across a depth edge in metres.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import hydra
import numpy as np
import torch
import torch.nn.functional as F
from omegaconf import DictConfig, ListConfig, OmegaConf

from .checkpoint import CheckpointError, load_module
from .config import CONFIG_DIR
from .geometry import backproject, inv_depth_to_depth, resize_intrinsics
from .visualize import add_depth_colorbar, colorize_depth, normals_to_rgb, save_png, write_ply

__all__ = [
    "Frame",
    "PredictError",
    "Prediction",
    "Predictor",
    "list_frames",
    "load_intrinsics",
    "point_cloud",
    "predict",
    "read_image",
    "resize_image",
]

log = logging.getLogger(__name__)

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")
VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")


class PredictError(ValueError):
    """Input that cannot be predicted on: a missing or unreadable file, an empty folder, bad intrinsics."""


# ---- inputs ------------------------------------------------------------------------------------------------


@dataclass
class Frame:
    """One picture to predict on: ``rgb`` (H, W, 3) uint8, or None and ``error`` saying why it is skipped."""

    name: str
    source: str
    rgb: np.ndarray | None = None
    error: str | None = None


def read_image(path: Path) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB (grey and 16-bit images are converted, alpha is dropped)."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise PredictError(f"cannot read image {str(path)!r}: not an image OpenCV can decode, or corrupt")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _unique_names(paths: list[Path]) -> list[str]:
    stems = [p.stem for p in paths]
    return [p.stem if stems.count(p.stem) == 1 else p.name.replace(".", "_") for p in paths]


def list_frames(input_path: str | Path) -> tuple[int | None, Iterator[Frame]]:
    """The frames of an image, a folder of images (sorted, not recursive) or a video.

    Returns:
        (number of frames, or None when unknown; an iterator of :class:`Frame`). A folder's unreadable image
        comes as a Frame with ``error`` set, so it can be reported and skipped.
    """
    path = Path(str(input_path)).expanduser()
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)
        if not files:
            raise PredictError(
                f"input folder {str(path)!r} has no images (looked for "
                f"{', '.join('*' + e for e in IMAGE_EXTENSIONS)})"
            )
        return len(files), _folder_frames(files)
    if not path.exists():
        raise PredictError(
            f"input {str(path)!r}: no such file or folder; expected an image, a folder of images or a video"
        )
    if path.suffix.lower() in VIDEO_EXTENSIONS:
        return _video_frames(path)
    if path.suffix.lower() in IMAGE_EXTENSIONS:
        return 1, iter([Frame(path.stem, str(path), read_image(path))])
    raise PredictError(
        f"input {str(path)!r}: unknown file type {path.suffix!r}; expected an image "
        f"({', '.join(IMAGE_EXTENSIONS)}) or a video ({', '.join(VIDEO_EXTENSIONS)})"
    )


def _folder_frames(files: list[Path]) -> Iterator[Frame]:
    for name, file in zip(_unique_names(files), files):
        try:
            yield Frame(name, str(file), read_image(file))
        except PredictError as err:
            yield Frame(name, str(file), error=str(err))


def _video_frames(path: Path) -> tuple[int | None, Iterator[Frame]]:
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise PredictError(f"cannot open video {str(path)!r}: not a video OpenCV can decode, or corrupt")
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))

    def frames() -> Iterator[Frame]:
        index = 0
        try:
            while True:
                ok, bgr = capture.read()
                if not ok:
                    break
                yield Frame(f"{index:06d}", f"{path}#{index}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
                index += 1
        finally:
            capture.release()
        if index == 0:
            raise PredictError(f"video {str(path)!r} has no frames that OpenCV can decode")

    return (count if count > 0 else None), frames()


# ---- intrinsics --------------------------------------------------------------------------------------------


def load_intrinsics(spec) -> np.ndarray | None:
    """Intrinsics (3, 3) at the input image's size, from ``[fx, fy, cx, cy]``, a text file holding a 3x3
    matrix, or a KITTI calibration file (``P_rect_02`` of the raw data's calib_cam_to_cam.txt, or ``P2`` of
    an odometry calib.txt: K is the left 3x3 of the projection). None gives None.
    """
    if spec is None:
        return None
    if isinstance(spec, (list, tuple, ListConfig)):
        values = list(spec)
        if len(values) != 4 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in values
        ):
            raise PredictError(
                f"intrinsics={values!r}: expected [fx, fy, cx, cy] (4 numbers, pixels at the "
                "input image's size) or the path of a calibration file"
            )
        fx, fy, cx, cy = (float(v) for v in values)
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return _check_K(K, f"intrinsics={values!r}")
    path = Path(str(spec)).expanduser()
    if not path.is_file():
        raise PredictError(f"intrinsics file {str(path)!r}: no such file")
    text = path.read_text(errors="replace")
    if ":" in text:
        return _check_K(_kitti_K(path), f"intrinsics file {str(path)!r}")
    try:
        values = np.loadtxt(path, dtype=np.float64, ndmin=1).ravel()
    except ValueError as err:
        raise PredictError(f"intrinsics file {str(path)!r}: not a matrix of numbers ({err})") from None
    if values.size != 9:
        raise PredictError(
            f"intrinsics file {str(path)!r}: expected a 3x3 matrix (9 numbers), got "
            f"{values.size} numbers; or give a KITTI calib file with P_rect_02 / P2"
        )
    return _check_K(values.reshape(3, 3), f"intrinsics file {str(path)!r}")


def _kitti_K(path: Path) -> np.ndarray:
    from .data.kitti.calib import read_calib_file  # the KITTI reader's parser and errors
    from .data.kitti.errors import KittiFormatError

    try:
        calib = read_calib_file(path)
    except KittiFormatError as err:
        raise PredictError(f"intrinsics file: {err}") from None
    for key in ("P_rect_02", "P2"):
        value = calib.get(key)
        if value is None:
            continue
        if isinstance(value, str) or value.shape != (12,):
            size = "text" if isinstance(value, str) else f"{value.size} values"
            raise PredictError(f"intrinsics file {str(path)!r}: {key} has {size}, expected 12 numbers (3x4)")
        return value.reshape(3, 4)[:, :3].copy()
    raise PredictError(
        f"intrinsics file {str(path)!r}: no P_rect_02 (raw calib_cam_to_cam.txt) or P2 "
        f"(odometry calib.txt) entry; it has: {', '.join(calib)}"
    )


def _check_K(K: np.ndarray, what: str) -> np.ndarray:
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise PredictError(
            f"{what}: not a camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0: {K.tolist()}"
        )
    return K


def default_intrinsics(height: int, width: int) -> np.ndarray:
    """KITTI's normalised intrinsics at (height, width), as the nets saw them on KITTI-like data."""
    from .data import kitti_intrinsics

    return kitti_intrinsics(height, width)


# ---- the model ---------------------------------------------------------------------------------------------


def resize_image(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an (H, W, 3) image to ``size`` = (h, w): area averaging when shrinking both sides, else
    bilinear."""
    h, w = size
    if rgb.shape[:2] == (h, w):
        return rgb
    shrink = h <= rgb.shape[0] and w <= rgb.shape[1]
    return cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


@dataclass
class Prediction:
    """The nets' output for one frame, at the input's size: ``inv_depth``, ``depth`` (H, W) float32,
    ``normals`` (3, H, W) float32 unit vectors, or None for a model without a NormalNet."""

    inv_depth: np.ndarray
    depth: np.ndarray
    normals: np.ndarray | None


class Predictor:
    """Runs a SelfSupGeoModule on pictures of any size and returns depth and normals at that size.

    Args:
        module: the trained module (eval mode).
        net_size: (height, width) the nets run at, normally the training size.
        device: torch device.
    """

    def __init__(self, module, net_size: tuple[int, int], device: torch.device | str = "cpu"):
        self.module = module.to(device).eval()
        self.net_size = (int(net_size[0]), int(net_size[1]))
        self.device = torch.device(device)

    @torch.no_grad()
    def __call__(self, images: list[np.ndarray]) -> list[Prediction]:
        """Predict on a list of (H_i, W_i, 3) uint8 RGB images (sizes may differ)."""
        batch = np.stack([resize_image(im, self.net_size) for im in images])
        x = torch.from_numpy(batch).to(self.device).permute(0, 3, 1, 2).float() / 255.0
        out = self.module(x)
        results = []
        for b, image in enumerate(images):
            size = image.shape[:2]
            inv = F.interpolate(
                out["inv_depth"][b : b + 1].float(), size=size, mode="bilinear", align_corners=False
            )
            normals = None
            if "normals" in out:
                n = F.interpolate(
                    out["normals"][b : b + 1].float(), size=size, mode="bilinear", align_corners=False
                )
                normals = F.normalize(n, dim=1)[0].cpu().numpy()
            results.append(
                Prediction(inv[0, 0].cpu().numpy(), inv_depth_to_depth(inv)[0, 0].cpu().numpy(), normals)
            )
        return results


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in ("cpu", "cuda") and not name.startswith("cuda:"):
        raise PredictError(f"device={name!r}: expected auto, cpu, cuda or cuda:N")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise PredictError(f"device={name!r}, but CUDA is not available here; use device=cpu or device=auto")
    return torch.device(name)


def net_size(cfg: DictConfig, run_cfg: DictConfig) -> tuple[int, int]:
    """The nets' input size: ``height``/``width`` of the predict config, else the run's data.height/width."""
    data = run_cfg.get("data") or {}
    h = cfg.get("height") or data.get("height")
    w = cfg.get("width") or data.get("width")
    if not h or not w:
        raise PredictError(
            "the checkpoint's config has no data.height/data.width; give the nets' input size "
            "as height=... width=..."
        )
    return int(h), int(w)


# ---- outputs -----------------------------------------------------------------------------------------------


def point_cloud(
    depth: np.ndarray, K: np.ndarray, rgb: np.ndarray, max_depth: float | None = None, stride: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points ``X = D(p) K^-1 p`` (pixel centres at integer u, v) and their colours.

    Args:
        depth: (H, W) metres; K: (3, 3) at the same size; rgb: (H, W, 3) uint8.
        max_depth: drop points farther than this (sky); None keeps all.
        stride: keep every ``stride``-th pixel in u and v.

    Returns:
        points (N, 3) float32 and colours (N, 3) uint8, in row-major pixel order.
    """
    pts = backproject(torch.from_numpy(depth)[None, None].double(), torch.from_numpy(K)[None].double())
    pts = pts[0].permute(1, 2, 0).numpy()[::stride, ::stride]
    d, colors = depth[::stride, ::stride], rgb[::stride, ::stride]
    keep = np.isfinite(d) & (d > 0) & ((d <= max_depth) if max_depth is not None else True)
    return pts[keep].astype(np.float32), colors[keep]


def _depth_range(cfg: DictConfig) -> list:
    value = cfg.get("depth_range")
    if value is None:
        return [None, None]
    value = list(value) if isinstance(value, (list, tuple, ListConfig)) else [value]
    if len(value) != 2 or not all(isinstance(v, (int, float)) for v in value) or not 0 < value[0] < value[1]:
        raise PredictError(
            f"depth_range={value!r}: expected [min_depth, max_depth] in metres, 0 < min < max, "
            "or null for each frame's own range"
        )
    return [float(v) for v in value]


def save_frame(out_dir: Path, frame: Frame, pred: Prediction, K: np.ndarray, cfg: DictConfig) -> dict:
    """Write one frame's outputs; returns its entry of predictions.json."""
    save = cfg.save
    depth_range = _depth_range(cfg)
    files = []
    if save.npy:
        np.save(out_dir / f"{frame.name}_depth.npy", pred.depth.astype(np.float32))
        files.append(f"{frame.name}_depth.npy")
        if pred.normals is not None:
            np.save(out_dir / f"{frame.name}_normals.npy", pred.normals.transpose(1, 2, 0).astype(np.float32))
            files.append(f"{frame.name}_normals.npy")
    colored, (lo, hi) = colorize_depth(pred.depth, *depth_range, cmap=cfg.colormap)
    if save.depth_png:
        save_png(out_dir / f"{frame.name}_depth.png", add_depth_colorbar(colored, lo, hi, cfg.colormap))
        files.append(f"{frame.name}_depth.png")
    if save.normals_png and pred.normals is not None:
        save_png(out_dir / f"{frame.name}_normals.png", normals_to_rgb(pred.normals))
        files.append(f"{frame.name}_normals.png")
    if save.ply:
        points, colors = point_cloud(pred.depth, K, frame.rgb, cfg.ply.max_depth, int(cfg.ply.stride))
        write_ply(out_dir / f"{frame.name}.ply", points, colors, binary=bool(cfg.ply.binary))
        files.append(f"{frame.name}.ply")
    return {
        "name": frame.name,
        "source": frame.source,
        "size": list(pred.depth.shape),
        "K": K.tolist(),
        "depth_display_range_m": [lo, hi],
        "files": files,
    }


# ---- the command -------------------------------------------------------------------------------------------


def predict(cfg: DictConfig) -> dict:
    """Run the configured prediction (conf/predict.yaml); returns the predictions.json content."""
    from rich.progress import Progress

    # Cheap checks first, then the model.
    _check_mandatory(cfg, PredictError)
    device = pick_device(str(cfg.device))
    given_K = load_intrinsics(cfg.get("intrinsics"))
    if given_K is None:
        log.warning(
            "no intrinsics given: using KITTI's normalised ones at each image's size "
            "(fx = 0.58 W, fy = 1.92 H, centre); give intrinsics=<file> or [fx, fy, cx, cy] for point clouds "
            "of your camera"
        )
    _depth_range(cfg)  # fail before any work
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


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="predict")
def main(cfg: DictConfig) -> None:
    try:
        predict(cfg)
    except (PredictError, CheckpointError) as err:
        raise SystemExit(f"selfsup_geo.predict: {err}") from None


if __name__ == "__main__":
    main()
