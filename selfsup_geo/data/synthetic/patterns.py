"""Box-filtered patterns: pulse trains and intervals integrated over a pixel's footprint, so that lines, stripes,
windows and mortar are sharp up close and their mean far away (no aliasing), and the (N, 3) colour blend."""

from __future__ import annotations

import numpy as np

__all__ = ["filtered_box", "filtered_pulse", "mix"]


def _pulse_integral(x: np.ndarray, period: np.ndarray | float, width: np.ndarray | float) -> np.ndarray:
    """Integral from 0 to x of a pulse train that is 1 on [0, width) of every period (``x`` is clobbered)."""
    cell = x / period
    np.floor(cell, out=cell)
    x -= cell * period
    np.minimum(x, width, out=x)
    cell *= width
    cell += x
    return cell


def filtered_pulse(
    x: np.ndarray, period: np.ndarray | float, width: np.ndarray | float, footprint: np.ndarray
) -> np.ndarray:
    """Box-filtered pulse train (1 on [0, width) of every period), exact for a box filter of ``footprint``.

    Lines, stripes, windows and mortar use it: sharp up close, their mean duty cycle far away (no aliasing).
    """
    f = np.maximum(footprint, 1e-4)
    h = 0.5 * f
    out = _pulse_integral(x + h, period, width)
    out -= _pulse_integral(np.subtract(x, h, out=h), period, width)
    out /= f
    return out


def filtered_box(
    x: np.ndarray, lo: float | np.ndarray, hi: float | np.ndarray, footprint: np.ndarray
) -> np.ndarray:
    """Box-filtered indicator of lo <= x < hi."""
    f = np.maximum(footprint, 1e-4)
    h = 0.5 * f
    b = x + h
    a = np.subtract(x, h, out=h)
    for y in (a, b):  # np.clip(y, lo, hi), without its Python-level overhead
        np.maximum(y, lo, out=y)
        np.minimum(y, hi, out=y)
    b -= a
    b /= f
    return b


def mix(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear blend of colours ``a, b`` ((N,3) or (3,)) by ``t`` (N,)."""
    return a + (b - a) * t[:, None]
