"""The camera's photometric side of a sample: exposure gain and sensor noise, 8-bit quantisation, and the
augmentation's colour map (numpy). ``SyntheticStreetDataset`` keys the random draws; these functions take them."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

_LUMA = np.array([0.299, 0.587, 0.114], np.float32)


@lru_cache(maxsize=1)
def normal_quantiles() -> np.ndarray:
    """The 2**16 quantiles of the standard normal at (k + 1/2) / 2**16, float32: a uniform 16-bit index into them is a
    Gaussian draw to within 2**-16 in probability (tails cut at 4.32 sigma), at a quarter of the CPU of numpy's
    ziggurat for an image's 10**5 values (docs/benchmarks.md, "The truth at t-1 left out")."""
    from scipy.special import ndtri

    return ndtri((np.arange(1 << 16) + 0.5) / (1 << 16)).astype(np.float32)


def expose(image: np.ndarray, rng: np.random.Generator, exposure_jitter: float, noise_table: np.ndarray) -> np.ndarray:
    """``clip(gain * image + noise, 0, 1)`` of a (3,H,W) float32 exposure: the gain drawn in [1 - j, 1 + j], the noise
    one entry of ``noise_table`` (``normal_quantiles()`` times the noise's std) per value, both from ``rng``."""
    gain = rng.uniform(1.0 - exposure_jitter, 1.0 + exposure_jitter)
    noise = noise_table.take(rng.integers(0, 1 << 16, size=image.shape, dtype=np.uint16))
    noise += image * np.float32(gain)
    return np.clip(noise, 0.0, 1.0, out=noise)


def to_8bit(image: np.ndarray) -> np.ndarray:
    """(3,H,W) float in [0,1] -> (H,W,3) uint8, rounded to the nearest k / 255."""
    levels = np.rint(np.clip(image, 0.0, 1.0) * np.float32(255)).astype(np.uint8)
    return np.ascontiguousarray(levels.transpose(1, 2, 0))


def colour_map(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A photometric augmentation ``x -> clip(A x + b, 0, 1)`` drawn from ``rng``: (A (3,3), b (3,)) float32.

    Colour balance and brightness (gains), contrast about a fixed 0.5 and saturation about the luma are all affine in
    the colour, so they fold into one 3x3 matrix and an offset.
    """
    brightness, contrast, saturation = rng.uniform(0.8, 1.2, 3)
    gains = rng.uniform(0.95, 1.05, 3) * brightness
    # towards_grey @ x = grey + saturation (x - grey), grey = luma . x
    towards_grey = saturation * np.eye(3) + (1.0 - saturation) * _LUMA[None, :]
    A = (towards_grey @ np.diag(gains) * contrast).astype(np.float32)
    b = (towards_grey @ np.full(3, 0.5 - 0.5 * contrast)).astype(np.float32)
    return A, b
