"""A stored sample's arrays as the tensors a sample delivers (float or 8-bit images, the moving cars' keys)."""

from __future__ import annotations

import numpy as np
import torch

from ..images import COLOUR_MATRIX, COLOUR_OFFSET, apply_colour_map

__all__ = ["sample_tensors"]


def sample_tensors(arrays: dict[str, np.ndarray], K: np.ndarray, T_stereo: np.ndarray,
                   colour: tuple[np.ndarray, np.ndarray] | None, deliver_8bit: bool) -> dict[str, torch.Tensor]:
    """The sample of ``SyntheticStreetDataset.render``'s arrays (8-bit (H,W,3) images, float32 maps, uint8
    ``moving_id``), with ``K`` (3,3) and ``T_stereo`` (4,4): images as float (3,H,W) in [0,1] with the colour map
    ``colour`` (A, b) applied, or with ``deliver_8bit`` as uint8 (3,H,W) views and the colour map as the keys
    ``colour_matrix`` and ``colour_offset``; ``moving_id`` as int64 with its ``moving_mask``."""
    sample: dict[str, torch.Tensor] = {"K": _tensor(K), "T_stereo": _tensor(T_stereo)}
    for name, array in arrays.items():
        if name == "moving_id":  # (H,W) uint8: 0 static, k the k-th moving car
            sample["moving_mask"] = torch.from_numpy(array[None] > 0)
            sample[name] = torch.from_numpy(array[None].astype(np.int64))
        elif array.dtype == np.uint8 and deliver_8bit:  # (H,W,3) -> (3,H,W) view; collation copies it
            sample[name] = torch.from_numpy(array).permute(2, 0, 1)
        elif array.dtype == np.uint8:  # an 8-bit (H,W,3) image -> float (3,H,W) in [0,1], augmented
            image = array.transpose(2, 0, 1).astype(np.float32, order="C")
            image /= np.float32(255)  # k / 255, correctly rounded
            image = torch.from_numpy(image)
            if colour is not None:  # the same arithmetic as finish_images, bit for bit on any CPU
                image = apply_colour_map(image, *(torch.from_numpy(c) for c in colour))
            sample[name] = image
        else:
            sample[name] = _tensor(array)
    if colour is not None and deliver_8bit:
        sample[COLOUR_MATRIX], sample[COLOUR_OFFSET] = (torch.from_numpy(c) for c in colour)
    return sample


def _tensor(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a, np.float32))
