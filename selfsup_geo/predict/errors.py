"""The error of ``python -m selfsup_geo.predict``: input it cannot predict on, with a message saying why."""

from __future__ import annotations

__all__ = ["PredictError"]


class PredictError(ValueError):
    """Input that cannot be predicted on: a missing or unreadable file, an empty folder, bad intrinsics."""
