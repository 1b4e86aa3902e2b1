"""Direct solves of 9-point systems on a pixel grid (the colorization inpainting's, ``inpaint.py``).

The unknowns are ordered by geometric nested dissection (a one-pixel row or column separates two halves of a
9-point grid; halves first, separator last, recursively), the fill-reducing order for grid graphs, and the LU is
taken in that order without pivoting (the inpainting's rows are diagonally dominant). ``solve_mixed_precision``
factorises in float32, by MKL PARDISO (``pardiso.py``, its analysis kept per grid size) or SciPy's SuperLU, and
refines in float64; ``solve_nested_dissection`` is the float64 SuperLU solve it falls back to.
"""

from __future__ import annotations

import warnings
from contextlib import contextmanager
from functools import lru_cache

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .pardiso import PardisoLU

__all__ = ["REFINE_MAXITER", "REFINE_TOL", "nested_dissection_order", "nine_point_pattern", "release_solver_memory",
           "solve_mixed_precision", "solve_nested_dissection", "window_inside"]

_ND_LEAF = 8  # regions of at most this many pixels are not cut further (measured: 4-32 cost the same)
REFINE_TOL = 1e-7  # mixed precision: estimated error left <= this * max(x) (1e-5 m at 100 m)
REFINE_MAXITER = 10  # mixed precision: refinement steps before falling back (3 are used on KITTI frames)


@lru_cache(maxsize=2)
def window_inside(H: int, W: int) -> np.ndarray:
    """(9, H, W) bool: whether each 3x3-window offset (dy, dx), raster order, lands inside an (H, W) grid.
    Read-only, shared."""
    inside = np.pad(np.ones((H, W), bool), 1)
    mask = np.stack([inside[1 + dy:1 + dy + H, 1 + dx:1 + dx + W] for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    mask.flags.writeable = False
    return mask


@lru_cache(maxsize=2)
def nine_point_pattern(H: int, W: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The CSR pattern of a 9-point stencil on an (H, W) grid, rows and columns the row-major pixels, each row its
    in-image 3x3 window in raster order: which of the (H*W, 9) window entries are inside the grid (flat
    positions), their columns (int32, sorted per row) and the row pointers. Read-only, shared."""
    keep = window_inside(H, W).reshape(9, H * W).T
    offsets = np.array([dy * W + dx for dy in (-1, 0, 1) for dx in (-1, 0, 1)], np.int32)
    indices = (np.arange(H * W, dtype=np.int32)[:, None] + offsets)[keep]
    indptr = np.zeros(H * W + 1, np.int32)
    np.cumsum(keep.sum(1), out=indptr[1:])
    for array in (indices, indptr):
        array.flags.writeable = False  # the cached copy; every matrix gets its own
    return np.flatnonzero(keep), indices, indptr


def nested_dissection_order(height: int, width: int, leaf: int = _ND_LEAF) -> np.ndarray:
    """A nested-dissection permutation of the row-major pixels of a (height, width) grid, 9-point stencil.

    Cut the longer side of a region with a one-pixel line (it separates the two halves also for diagonal
    neighbours), order the two halves recursively, the separator after them; regions of <= ``leaf`` pixels are
    kept in row-major order. Returns (height*width,) int64: position k holds the pixel eliminated k-th.
    """
    return _nested_dissection_order(int(height), int(width), int(leaf)).copy()


@lru_cache(maxsize=8)
def _nested_dissection_order(height: int, width: int, leaf: int) -> np.ndarray:
    index = np.arange(height * width).reshape(height, width)
    parts: list[np.ndarray] = []
    stack = [(0, height, 0, width, False)]  # (r0, r1, c0, c1, is_separator); LIFO: push in reverse order
    while stack:
        r0, r1, c0, c1, is_separator = stack.pop()
        h, w = r1 - r0, c1 - c0
        if h <= 0 or w <= 0:
            continue
        if is_separator or h * w <= leaf or (h < 3 and w < 3):
            parts.append(index[r0:r1, c0:c1].ravel())
        elif w >= h:
            m = c0 + w // 2
            stack += [(r0, r1, m, m + 1, True), (r0, r1, m + 1, c1, False), (r0, r1, c0, m, False)]
        else:
            m = r0 + h // 2
            stack += [(m, m + 1, c0, c1, True), (m + 1, r1, c0, c1, False), (r0, m, c0, c1, False)]
    return np.concatenate(parts)


def solve_nested_dissection(A: sp.csr_matrix, b: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Solve A x = b by LU in nested-dissection order, diagonal pivots only (A is diagonally dominant)."""
    order = _nested_dissection_order(shape[0], shape[1], _ND_LEAF)
    x = np.empty_like(b)
    x[order] = _splu_no_pivoting(A[order][:, order].tocsc()).solve(b[order])
    return x


def solve_mixed_precision(A: sp.csr_matrix, b: np.ndarray, shape: tuple[int, int], tol: float,
                          maxiter: int, backend: str) -> np.ndarray:
    """Solve A x = b with a float32 nested-dissection LU and float64 iterative refinement (b, x: max ~1).

    ``backend``: "pardiso" (MKL) or "superlu" (SciPy) factorises. Falls back to the float64 SuperLU, with a
    RuntimeWarning, when the refinement does not reach ``tol``.
    """
    order = _nested_dissection_order(shape[0], shape[1], _ND_LEAF)
    why = f"did not reach tol={tol:g} in maxiter={maxiter} steps"
    try:
        with _float32_lu(A, shape, order, backend) as solve32:
            x = solve32(b)
            previous = float(np.abs(x).max())  # the first solve is the first correction, from x = 0
            for step in range(1, maxiter + 1):
                dx = solve32(b - A @ x)
                x += dx
                size = float(np.abs(dx).max())
                if not size < 0.5 * previous:  # also NaN / inf
                    why = f"correction {size:.1e} at step {step} after {previous:.1e}: not converging"
                    break
                # The refinement contracts the error by a factor theta per step, so the error left after this
                # correction is about size * theta / (1 - theta). theta grows by up to ~1.5x from step to step
                # (measured on KITTI frames), so it is taken as twice the last one, size / previous.
                contraction = min(2.0 * size / previous, 0.99)
                if size * contraction / (1.0 - contraction) <= tol:
                    return x
                previous = size
    except RuntimeError as err:  # a zero pivot in float32: possible only for a nearly singular system
        why = f"float32 factorisation failed ({err})"
    warnings.warn(f"fill_depth_colorization: mixed-precision refinement {why}; "
                  "falling back to the float64 direct solve", RuntimeWarning, stacklevel=3)
    return solve_nested_dissection(A, b, shape)


@contextmanager
def _float32_lu(A: sp.csr_matrix, shape: tuple[int, int], order: np.ndarray, backend: str):
    """Yield ``solve32(r) -> float64 x`` with A's float32 LU in ``order``, natural-order vectors in and out."""
    if backend == "pardiso":
        lu = _pardiso_analysis(*shape)
        with lu.lock:  # the factors stay (their memory is reused by the next frame's factorize)
            lu.factorize(A.data.astype(np.float32))
            yield lambda r: lu.solve(r.astype(np.float32)).astype(np.float64)
        return
    lu = _splu_no_pivoting(A[order][:, order].tocsc().astype(np.float32))

    def solve32(r: np.ndarray) -> np.ndarray:
        x = np.empty_like(r)
        x[order] = lu.solve(r[order].astype(np.float32))
        return x

    yield solve32


@lru_cache(maxsize=2)  # image sizes kept (at 375x1242 ~250 MB of analysis and ~180 MB of float32 factors each)
def _pardiso_analysis(height: int, width: int) -> PardisoLU:
    """PARDISO's analysis of the 9-point pattern of a (height, width) grid in nested-dissection order: the
    pattern depends on the size alone, so the analysis (0.4-0.5 s of a 375x1242 frame) serves every frame of it.
    The last frame's factors are kept too: a new factorisation then writes into their memory, where freeing it
    and allocating it again costs ~44,000 page faults, 0.12-0.17 s of system time per 375x1242 frame (13% of
    the frame). ``release_solver_memory`` frees both."""
    _, indices, indptr = nine_point_pattern(height, width)
    return PardisoLU(indptr, indices, _nested_dissection_order(height, width, _ND_LEAF), np.float32,
                     structurally_symmetric=True)


def release_solver_memory() -> None:
    """Free what the PARDISO solves keep between frames: the analyses and last factors of the image sizes seen
    (a PardisoLU no longer referenced frees all of its memory, phase -1; one in use by a thread goes after)."""
    _pardiso_analysis.cache_clear()


def _splu_no_pivoting(A_csc: sp.csc_matrix):
    return spla.splu(A_csc, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
