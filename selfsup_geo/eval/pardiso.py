"""Intel MKL PARDISO, the sparse direct solver, through ``ctypes``: the float32 LU of the inpainting system.

PARDISO is MKL's supernodal sparse LU (``pip install mkl``, or any MKL runtime). No Python wrapper on PyPI
exposes what the inpainting needs: a single-precision factorisation (``iparm[27] = 1``, half the memory traffic
of float64), a fill-reducing order supplied by the caller (``iparm[4] = 1``: the grid's nested dissection, which
beats METIS here), and the symbolic analysis kept across frames of one size (phase 11 once, phase 22 per
frame: the 9-point pattern depends only on the image size). So this module binds the one C entry point,
``pardiso(pt, maxfct, mnum, mtype, phase, n, a, ia, ja, perm, nrhs, iparm, msglvl, b, x, error)``, with 32-bit
indices (the LP64 interface) and zero-based arrays (``iparm[34] = 1``).

Threads: MKL is switched to its sequential layer when this module first loads it, unless the user set
``MKL_THREADING_LAYER``: one thread is what the benchmarks compare, it cannot clash with PyTorch's OpenMP
runtime, and it is safe in forked DataLoader workers. (Two threads factorise a 375x1242 frame in 0.52 s instead
of 0.65 s: not worth a second OpenMP runtime in the process.) ``SELFSUP_GEO_MKL_RT`` names the ``mkl_rt``
library file if it is not found in ``sys.prefix/lib``, the user base's ``lib`` or on the loader path.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
import os
import site
import sys
import threading
import weakref
from functools import lru_cache

import numpy as np

__all__ = ["PardisoLU", "pardiso_available", "pardiso_unavailable_reason"]

_MTYPE_REAL_NONSYMMETRIC = 11
_MTYPE_REAL_STRUCTURALLY_SYMMETRIC = 1
_MKL_THREADING_SEQUENTIAL = 1
_ERRORS = {
    -1: "input inconsistent", -2: "not enough memory", -3: "reordering problem",
    -4: "zero pivot, numerical factorisation or iterative refinement problem", -5: "unclassified internal error",
    -6: "reordering failed", -7: "diagonal matrix is singular", -8: "32-bit integer overflow problem",
    -9: "not enough memory for out-of-core", -12: "pardiso_64 called from the 32-bit library",
}


@lru_cache(maxsize=1)
def _load() -> tuple[ctypes.CDLL | None, str]:
    """(library, "") or (None, why not)."""
    explicit = os.environ.get("SELFSUP_GEO_MKL_RT")
    # Where ``pip install mkl`` puts it (the environment's lib/, or the user base's with --user), then the loader.
    prefixes = [prefix for prefix in (sys.prefix, site.USER_BASE) if prefix]
    candidates = [explicit] if explicit else (
        [path for prefix in prefixes for path in sorted(glob.glob(os.path.join(prefix, "lib", "libmkl_rt.so*")))]
        + [ctypes.util.find_library("mkl_rt")])
    errors = []
    for path in filter(None, candidates):
        try:
            lib = ctypes.CDLL(path)
            pardiso = lib.pardiso
        except (OSError, AttributeError) as err:
            errors.append(f"{path}: {err}")
            continue
        if "MKL_THREADING_LAYER" not in os.environ:
            lib.MKL_Set_Threading_Layer.argtypes = [ctypes.c_int]
            lib.MKL_Set_Threading_Layer(_MKL_THREADING_SEQUENTIAL)
        p_int = ctypes.POINTER(ctypes.c_int32)
        pardiso.argtypes = [ctypes.c_void_p, p_int, p_int, p_int, p_int, p_int, ctypes.c_void_p, p_int, p_int,
                            p_int, p_int, p_int, p_int, ctypes.c_void_p, ctypes.c_void_p, p_int]
        pardiso.restype = None
        return lib, ""
    where = explicit or f"{sys.prefix}/lib/libmkl_rt.so* or the loader path"
    return None, (f"MKL's mkl_rt library was not found in {where}" + (f" ({'; '.join(errors)})" if errors else "")
                  + ": pip install mkl (x86-64), or set SELFSUP_GEO_MKL_RT to the libmkl_rt file")


def pardiso_available() -> bool:
    """Whether MKL PARDISO can be loaded in this process."""
    return _load()[0] is not None


def pardiso_unavailable_reason() -> str:
    """Why PARDISO cannot be loaded ("" when it can)."""
    return _load()[1]


class PardisoLU:
    """The LU factorisation of square sparse matrices of one sparsity pattern, in a fill-reducing order given.

    The symbolic analysis runs once, in the constructor; ``factorize`` then takes each new matrix of that
    pattern (its CSR ``data`` array) into the memory of the last factors, ``solve`` solves with the last one.
    ``release_factor`` frees the numbers of the factors and keeps the analysis (a 375x1242 9-point grid:
    analysis ~250 MB, float32 factors ~180 MB).
    Not thread-safe by itself: hold ``lock`` around a factorise-solve sequence shared between threads.

    Args:
        indptr, indices: the CSR pattern (sorted column indices in each row), shape (n + 1,) and (nnz,).
        order: (n,) permutation, ``order[k]`` = the row/column eliminated k-th.
        dtype: ``np.float32`` (single-precision factors) or ``np.float64``.
        structurally_symmetric: the pattern holds (j, i) wherever it holds (i, j) (checked): PARDISO's matrix
            type 1 instead of 11, pivots on the diagonal only (perturbed if tiny) and a kernel that skips the
            nonsymmetric type's pivot search: the same factors' nonzeros, a 375x1242 9-point grid factorised
            in float32 about 1.5x faster (docs/benchmarks.md). Right for diagonally dominant matrices.
    """

    def __init__(self, indptr: np.ndarray, indices: np.ndarray, order: np.ndarray, dtype=np.float32,
                 structurally_symmetric: bool = False):
        lib, why = _load()
        if lib is None:
            raise RuntimeError(f"PARDISO is not available: {why}")
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float32, np.float64):
            raise ValueError(f"dtype must be float32 or float64, got {self.dtype}")
        self.n = len(indptr) - 1
        if order.shape != (self.n,):
            raise ValueError(f"order must have shape ({self.n},) like the matrix, got {order.shape}")
        if structurally_symmetric and not _pattern_is_symmetric(indptr, indices):
            raise ValueError("structurally_symmetric=True, but the pattern holds (i, j) without (j, i)")
        self.mtype = _MTYPE_REAL_STRUCTURALLY_SYMMETRIC if structurally_symmetric else _MTYPE_REAL_NONSYMMETRIC
        self.lock = threading.Lock()
        self._lib = lib
        self._ia = np.ascontiguousarray(indptr, np.int32)
        self._ja = np.ascontiguousarray(indices, np.int32)
        self._perm = np.ascontiguousarray(order, np.int32)
        self._pt = np.zeros(64, np.int64)  # PARDISO's opaque handle: 64 pointers, zero before the first call
        self._iparm = np.zeros(64, np.int32)
        for index, value in {0: 1,    # these settings, not the defaults
                             1: 2,    # (METIS; unused with a user order)
                             4: 1,    # the fill-reducing order is ``perm``
                             7: 0,    # no refinement inside PARDISO: the caller refines in float64
                             9: 13,   # pivots below 1e-13 * |A| perturbed (none on diagonally dominant rows)
                             10: 0,   # no scaling
                             12: 0,   # no weighted matching (the diagonal dominates already)
                             17: -1,  # report the factors' nonzeros in iparm[17]
                             27: int(self.dtype == np.float32),
                             34: 1,   # zero-based ia, ja, perm
                             }.items():
            self._iparm[index] = value
        self._values: np.ndarray | None = None
        self._call(11, np.zeros(len(self._ja), self.dtype), np.zeros(self.n, self.dtype))
        self._finalizer = weakref.finalize(self, _release_all, lib, self._pt, self.mtype, self.n, self._ia,
                                           self._ja, self._perm, self._iparm)

    @property
    def factor_nonzeros(self) -> int:
        """Nonzeros of L + U (PARDISO's iparm[17], from the analysis)."""
        return int(self._iparm[17])

    @property
    def perturbed_pivots(self) -> int:
        """Pivots PARDISO perturbed in the last factorisation (iparm[13]); 0 means the LU is exact."""
        return int(self._iparm[13])

    def factorize(self, values: np.ndarray) -> None:
        """Factorise the matrix whose CSR ``data`` (in the pattern given to the constructor) is ``values``."""
        values = np.ascontiguousarray(values, self.dtype)
        if values.shape != self._ja.shape:
            raise ValueError(f"values must have shape {self._ja.shape} (the pattern's nonzeros), got {values.shape}")
        self._call(22, values, np.zeros(self.n, self.dtype))
        self._values = values

    def solve(self, b: np.ndarray) -> np.ndarray:
        """(n,) solution of the last factorised system for the (n,) right-hand side ``b``, in ``dtype``."""
        if self._values is None:
            raise RuntimeError("PardisoLU.solve before factorize (or after release_factor)")
        return self._call(33, self._values, np.ascontiguousarray(b, self.dtype))

    def release_factor(self) -> None:
        """Free the factors' numbers (phase 0); the analysis stays for the next ``factorize``."""
        if self._values is not None:
            self._call(0, self._values, np.zeros(self.n, self.dtype))
            self._values = None

    def _call(self, phase: int, values: np.ndarray, b: np.ndarray) -> np.ndarray:
        x = np.zeros_like(b)
        error = _pardiso(self._lib, self._pt, self.mtype, phase, self.n, values, self._ia, self._ja, self._perm,
                         self._iparm, b, x)
        if error:
            raise RuntimeError(f"PARDISO phase {phase} failed with error {error} ({_ERRORS.get(error, 'unknown')})")
        return x


def _pardiso(lib, pt, mtype, phase, n, values, ia, ja, perm, iparm, b, x) -> int:
    p_int = ctypes.POINTER(ctypes.c_int32)
    one, error = ctypes.c_int32(1), ctypes.c_int32(0)
    lib.pardiso(pt.ctypes.data, ctypes.byref(one), ctypes.byref(one), ctypes.byref(ctypes.c_int32(mtype)),
        ctypes.byref(ctypes.c_int32(phase)), ctypes.byref(ctypes.c_int32(n)),
        values.ctypes.data, ia.ctypes.data_as(p_int), ja.ctypes.data_as(p_int), perm.ctypes.data_as(p_int),
        ctypes.byref(one), iparm.ctypes.data_as(p_int), ctypes.byref(ctypes.c_int32(0)), b.ctypes.data,
        x.ctypes.data, ctypes.byref(error))
    return error.value


def _release_all(lib, pt, mtype, n, ia, ja, perm, iparm) -> None:
    """Phase -1: free everything PARDISO holds for this handle (run when the PardisoLU is collected)."""
    dtype = np.float32 if iparm[27] else np.float64
    _pardiso(lib, pt, mtype, -1, n, np.zeros(max(len(ja), 1), dtype), ia, ja, perm, iparm, np.zeros(n, dtype),
             np.zeros(n, dtype))


def _pattern_is_symmetric(indptr: np.ndarray, indices: np.ndarray) -> bool:
    """Whether the CSR pattern (sorted rows) equals its transpose's."""
    n = len(indptr) - 1
    rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
    forward = rows * n + indices
    backward = np.sort(np.asarray(indices, np.int64) * n + rows)
    return bool(np.array_equal(forward, backward))
