"""The argument checks the datasets and datamodules share: one message format for a bad number or flag."""

from __future__ import annotations

import numpy as np

__all__ = ["non_negative", "non_negative_int", "positive_int", "true_or_false"]


def positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def non_negative_int(name: str, value, also: str = "") -> int:
    """``also``: what else the value may be, said in the message (e.g. " or null (one per usable CPU)")."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer{also}, got {value!r}")
    return int(value)


def non_negative(name: str, value) -> float:
    if not isinstance(value, (int, float, np.number)) or isinstance(value, bool) or not value >= 0:
        raise ValueError(f"{name} must be a non-negative number, got {value!r}")
    return float(value)


def true_or_false(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return bool(value)


def true_false_or_auto(name: str, value) -> bool | str:
    if value != "auto" and not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be true, false or auto, got {value!r}")
    return value if value == "auto" else bool(value)
