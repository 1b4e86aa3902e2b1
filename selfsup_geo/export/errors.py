"""The error of ``python -m selfsup_geo.export``: an export that cannot be done or does not reproduce PyTorch."""

from __future__ import annotations

__all__ = ["ExportError"]


class ExportError(RuntimeError):
    """An export that cannot be done or does not reproduce PyTorch: the message says which net and why."""
