"""glibc's malloc told to keep freed memory for the next training step instead of handing it back to the system.

A training step allocates and frees hundreds of megabytes of activations and gradients (27 MB per full-resolution
decoder map at 128x416, batch 4, both views; 50 MB at 160x608). glibc serves every block above its mmap threshold
(at most 32 MiB) with fresh pages from the system and unmaps them when freed, and trims the top of its heap beyond
a threshold, so every step touches those pages anew: 26,000-99,000 page faults per step at 128x416 and 270,000 at
160x608 on the project's VM, 5-10% and 20% of the step's CPU in the kernel (docs/benchmarks.md, "Speed: a
training step"). PyTorch's CPU tuning guides replace the allocator (jemalloc, tcmalloc) for this; glibc's own
``mallopt`` does it without a dependency: no block is mmapped (``M_MMAP_MAX`` 0), the heap is never trimmed
(``M_TRIM_THRESHOLD`` at its maximum), so the memory of one step is reused by the next. The cost: the process keeps
its peak memory (its resident size does not shrink after a peak; 2-5% higher in the training runs measured).

The settings hold for this process and for the processes it forks afterwards (DataLoader workers). With another
allocator (musl, or jemalloc / tcmalloc preloaded) nothing changes.
"""

from __future__ import annotations

import ctypes
import logging
import sys

log = logging.getLogger(__name__)

__all__ = ["keep_freed_memory"]

_M_TRIM_THRESHOLD = -1  # glibc's <malloc.h> parameter numbers
_M_MMAP_MAX = -4
_INT_MAX = 2**31 - 1  # mallopt takes a C int


def _glibc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)  # the C library this process already runs on
        libc.gnu_get_libc_version  # only glibc has it  # noqa: B018
        return libc
    except (OSError, AttributeError):
        return None


def keep_freed_memory() -> bool:
    """Make glibc's malloc serve every block from its heap and never return freed memory to the system (module
    docstring). Returns whether the settings took: False off glibc, where the allocator keeps its own policy."""
    libc = _glibc()
    if libc is None:
        return False
    libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    ok = libc.mallopt(_M_MMAP_MAX, 0) == 1 and libc.mallopt(_M_TRIM_THRESHOLD, _INT_MAX) == 1
    if not ok:
        log.warning("glibc's mallopt refused M_MMAP_MAX=0 / M_TRIM_THRESHOLD=%d: freed memory is handed back to the "
                    "system as usual", _INT_MAX)
    return ok
