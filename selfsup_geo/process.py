"""The process-wide settings an entry point (train, evaluate, predict) applies from its config before building
anything: glibc's malloc keeping freed memory (``keep_freed_memory``, selfsup_geo/allocator.py) and the CPU kernels'
backend (``kernels``, selfsup_geo/kernels)."""

from __future__ import annotations

from collections.abc import Mapping

from . import kernels
from .allocator import keep_freed_memory


def apply_process_settings(cfg: Mapping, error: type[Exception]) -> None:
    """Apply ``cfg.keep_freed_memory`` (default true) and ``cfg.kernels`` (default auto); a bad ``kernels`` value
    raises ``error`` (the entry point's own error type) with the reason."""
    if cfg.get("keep_freed_memory", True):
        keep_freed_memory()  # before the first batch and the DataLoader workers' fork: every batch reuses the memory
    try:
        kernels.configure(cfg.get("kernels", "auto"))
    except (ValueError, RuntimeError) as err:
        raise error(str(err)) from None
