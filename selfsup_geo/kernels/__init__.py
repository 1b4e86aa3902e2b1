"""Compiled CPU kernels (numba) for the longest per-pixel chains of the loss and the renderer, with the torch /
numpy formulation as the fallback.

On a CPU a term written in torch runs as a chain of elementwise operators, each a pass over the whole map; the
mean-cross normals of one 128x416 batch are some 160 of them. A numba kernel computes each pixel in one pass, in
registers. The torch formulation stays the reference (tests compare the two in float64) and is what runs on a GPU,
under ``torch.compile``, for dtypes other than float32 / float64, and wherever numba is not installed.

Kernels: the mean-cross normals of L_N (:mod:`.normals`), and the synthetic renderer's longest chains, each bit for
bit the numpy path and on one thread (the renderer runs in one process per core): its fractal noise (:mod:`.noise`),
ray cast (:mod:`.raycast`), per-hit geometry and lighting (:mod:`.hits`) and its largest shaders (:mod:`.shaders`).

numba caches the compiled kernels beside the sources (``__pycache__``) and checks only the file that defines each
kernel: after editing a helper that another module inlines (``hits._maximum``, ``noise.lattice``), delete the
caches (``find selfsup_geo/kernels -name "*.nb[ci]" -delete``). An installed release has every file new.

The backend is a process-wide choice:

- ``auto`` (default): numba for CPU tensors where numba imports, torch otherwise;
- ``torch``: always the torch formulation;
- ``numba``: as ``auto``, but an error if numba cannot be imported.

Set it with :func:`set_backend`, the ``kernels`` option of the train / evaluate / predict configs, or the
``SELFSUP_GEO_KERNELS`` environment variable (read at import).

The kernels run on the calling thread. They are compiled ``parallel=True`` all the same: numba compiles a ``prange``
body with non-aliasing arrays, which LLVM vectorises (the loops run several times slower without). On two threads
in a training step they were no faster than on one: numba's thread pool and torch's OpenMP threads, which spin a
while after each operator, share the cores; on one thread the pool is never woken and takes nothing from torch.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import torch

__all__ = ["BACKENDS", "backend", "configure", "numba_available", "numba_enabled", "set_backend", "use_backend",
           "use_numba"]

BACKENDS = ("auto", "torch", "numba")
_lock = threading.Lock()  # numba's built-in thread pool (workqueue) must not be entered from two threads at once


def _checked(name: str, source: str) -> str:
    name = str(name).lower()
    if name not in BACKENDS:
        raise ValueError(f"{source}: unknown kernel backend {name!r}; expected one of {', '.join(BACKENDS)}")
    return name


_backend = _checked(os.environ.get("SELFSUP_GEO_KERNELS", "auto"), "SELFSUP_GEO_KERNELS")
_numba_error: str | None = None
_numba_checked = False


def numba_available() -> bool:
    """True if numba imports (checked once; the reason it does not is kept for the error of ``numba``)."""
    global _numba_checked, _numba_error
    if not _numba_checked:
        try:
            import numba  # noqa: F401
        except Exception as exc:  # noqa: BLE001 (ImportError, or a numba that fails to load against this numpy)
            _numba_error = f"{type(exc).__name__}: {exc}"
        _numba_checked = True
    return _numba_error is None


def backend() -> str:
    """The current backend: ``auto``, ``torch`` or ``numba``."""
    return _backend


def set_backend(name: str) -> None:
    """Choose the backend for this process (``auto``, ``torch`` or ``numba``)."""
    global _backend
    name = _checked(name, "kernels")
    if name == "numba" and not numba_available():
        raise RuntimeError(f"kernels=numba, but numba cannot be imported ({_numba_error}); "
                           "pip install numba (the [kernels] extra), or choose kernels=auto / torch")
    _backend = name


def configure(name: str) -> None:
    """:func:`set_backend` for this process and the processes it starts (DDP's, data workers): the entry points
    call it with their config's ``kernels`` option; it also sets ``SELFSUP_GEO_KERNELS``."""
    set_backend(name)
    os.environ["SELFSUP_GEO_KERNELS"] = _backend


@contextmanager
def use_backend(name: str) -> Iterator[None]:
    """``with use_backend("torch"): ...`` runs the block with another backend, then restores the previous one."""
    previous = _backend
    set_backend(name)
    try:
        yield
    finally:
        set_backend(previous)


def numba_enabled() -> bool:
    """The backend allows numba and numba imports (for numpy callers: the renderer's noise)."""
    return _backend != "torch" and numba_available()


def use_numba(*tensors: torch.Tensor) -> bool:
    """Whether a kernel should take the numba path for these inputs: the backend allows it, numba imports, every
    tensor is a CPU float32 / float64 tensor of one dtype, and nothing is being traced by ``torch.compile``."""
    if torch.compiler.is_compiling():
        return False
    dtype = tensors[0].dtype
    if dtype not in (torch.float32, torch.float64) or any(t.device.type != "cpu" or t.dtype != dtype for t in tensors):
        return False
    return numba_enabled()


class launch:
    """``with launch(): kernel(...)``: one caller at a time, on ``threads`` threads (the calling one by default).

    A class rather than a generator context manager, and numba's thread count set only when it changes: the renderer
    enters it some 25 times per sample."""

    __slots__ = ("threads",)
    _set = threading.local()  # the count this thread last gave numba

    def __init__(self, threads: int = 1) -> None:
        self.threads = threads

    def __enter__(self) -> None:
        import numba

        _lock.acquire()
        threads = max(1, min(self.threads, numba.config.NUMBA_NUM_THREADS))
        if getattr(launch._set, "threads", None) != threads:
            numba.set_num_threads(threads)
            launch._set.threads = threads

    def __exit__(self, *exc) -> None:
        _lock.release()
