"""The nets on pictures of any size: resize to the nets' size, run, upsample the inverse depth and normals back
(:class:`Predictor`); the device and the nets' input size from the config."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from omegaconf import DictConfig

from ..geometry import inv_depth_to_depth
from .errors import PredictError

__all__ = ["Prediction", "Predictor", "net_size", "pick_device", "resize_image"]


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
