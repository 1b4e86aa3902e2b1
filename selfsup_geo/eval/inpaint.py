"""Dense depth from sparse depth by colorization (the NYU Depth v2 toolbox's ``fill_depth_colorization``).

Levin, Lischinski and Weiss, "Colorization using Optimization" (SIGGRAPH 2004), applied to depth as Silberman
et al. do for NYU v2: every pixel's depth should be the weighted mean of its 3x3 neighbours', with weights
that fall off with the grey-level difference, and the known pixels should keep their value:

    g = grey image (MATLAB rgb2gray: 0.2989 R + 0.5870 G + 0.1140 B)
    for pixel c with in-image neighbours n (8 inside, fewer on the border):
        var_c  = mean over the window (centre included) of (g - mean g)^2     (population variance)
        csig_c = max(0.6 var_c, -min_n (g_n - g_c)^2 / log(0.01), 2e-6)
        w_cn   = exp(-(g_n - g_c)^2 / csig_c),  normalised so that sum_n w_cn = 1
    A = I - W  (A_cc = 1, A_cn = -w_cn),  M = alpha * diag(known)
    (A + M) x = M d / max(d),   depth = x * max(d)

The floor -min/log(0.01) makes the most similar neighbour weigh at least 0.01 before normalisation. The toolbox
scales depth by its maximum before solving; the system is linear, so that changes nothing but rounding.

Solving: the matrix is a 9-point stencil on the pixel grid with rows weakly diagonally dominant (|A_cc| >= sum
of |A_cn|, strictly at known pixels). No weight is 0: a window of n <= 9 values holding g_c and g_n has variance
>= (g_n - g_c)^2 / (2n), so w_cn >= exp(-2n / 0.6) >= exp(-30) before normalisation. The grid graph is therefore
connected, and with one known pixel the matrix is irreducibly diagonally dominant: non-singular, and Gaussian
elimination needs no pivoting. The unknowns are ordered by geometric nested dissection of the grid (a one-pixel
row or column separates two halves of a 9-point grid; halves first, separator last, recursively), the
fill-reducing order for grid graphs, and SuperLU factorises in that order without pivoting.

``solver="mixed_precision"`` (default) factorises in single precision and refines in double (Wilkinson's
iterative refinement, what LAPACK's dsgesv does): x <- x + LU32^-1 (b - A x), the residual in float64 with the
float64 matrix. Each step shrinks the error by about cond(A) * 6e-8 (measured 1e-3 to 4e-3 per step on 375x1242
KITTI-like frames), so 3 steps reach 1e-9 m; it stops when the last correction is <= ``tol`` times max(depth)
everywhere (default 1e-8: 1e-6 m at 100 m; the error left is about the contraction times that). If a correction
is not below half the previous one, or ``maxiter`` steps do not reach ``tol``, or the float32 factorisation
fails, it warns and falls back to the float64 solve. The float32 LU is MKL PARDISO's (``pip install mkl``; the
``pardiso`` extra) when MKL loads, SciPy's SuperLU otherwise; ``"mixed_precision_pardiso"`` and
``"mixed_precision_superlu"`` name one. PARDISO takes the same nested-dissection order (less fill than its own
METIS here), keeps its symbolic analysis for the image size (the pattern depends on nothing else), and factorises
the 10 GFLOP of a 375x1242 frame at ~12 GFLOP/s on one core, 2.3x faster than SuperLU (selfsup_geo/eval/
pardiso.py). ``solver="nested_dissection"`` is the float64 nested-dissection SuperLU; ``solver="spsolve"`` is
SciPy's plain ``spsolve`` (SuperLU, COLAMD ordering, partial pivoting), the reference. All agree to rounding;
benchmarks/bench_inpaint.py times them.

Why not an iterative solver (AMG, Krylov)? The matrix is not symmetric, and in general no diagonal scaling makes
it so: w_cn is exp(-(g_n - g_c)^2 / csig_c) over the row's sum, csig_c differs from csig_n, and the products
round 3-cycles, w_ab w_bc w_ca and w_ac w_cb w_ba, which any scaling keeps, differ. So CG / MINRES do not
apply and GMRES / BiCGStab are needed. It is also badly conditioned: 8-bit images quantise smooth gradients
(the sky) into one-level bands whose mutual weights are ~5e-4, and the top third of a KITTI frame has no LiDAR,
so the depth there is set by weak leaks across those bands. Measured on 375x1242 fixture frames (CPU seconds per frame,
one thread, docs/benchmarks.md): pyamg smoothed aggregation (nonsymmetric, evolution strength) + GMRES to rtol
1e-10, the best pyamg set-up, 9.3-12.7 s (``benchmarks/bench_inpaint.py --amg``), as slow as ``spsolve`` (10.4 s);
symmetric-strength SA + GMRES 9.3 s and ``pyamg.solve``'s black-box choice 57 s (set-up and solve); classical
(Ruge-Stuben) AMG + BiCGStab 17-21 s; AIR stalls at a 2e-3 relative residual; SuperLU ILU + GMRES does not reach
1e-2 m in 600 iterations; its drop-tolerance ILU in nested-dissection order costs more than the full float32
LU (2.0 s at drop_tol 1e-5, then 18 refinement steps). The float64 SuperLU takes 2.6 s, the mixed-precision
solve 2.2 s with SuperLU (1.6 s of it the float32 factorisation) and 1.1 s with PARDISO (0.7 s of it the
factorisation, 0.09 s building the system, 0.2 s four triangular solves).
"""

from __future__ import annotations

import math
import threading
import warnings
from collections import OrderedDict
from contextlib import contextmanager
from functools import lru_cache

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .pardiso import PardisoLU, pardiso_available, pardiso_unavailable_reason

__all__ = [
    "GREY_WEIGHTS",
    "INPAINT_SOLVERS",
    "colorization_system",
    "fill_depth_colorization",
    "nested_dissection_order",
]

GREY_WEIGHTS = np.array([0.2989, 0.5870, 0.1140])  # MATLAB rgb2gray, which the toolbox uses
INPAINT_SOLVERS = ("mixed_precision", "mixed_precision_pardiso", "mixed_precision_superlu", "nested_dissection",
                   "spsolve")
_OFFSETS = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)]
_LOG_001 = math.log(0.01)
_CSIG_FLOOR = 2e-6
_ND_LEAF = 8  # regions of at most this many pixels are not cut further (measured: 4-32 cost the same)
REFINE_TOL = 1e-8  # mixed_precision: last correction <= this * max(depth) (1e-6 m at 100 m)
REFINE_MAXITER = 10  # mixed_precision: refinement steps before falling back (3 are used on KITTI frames)


def fill_depth_colorization(rgb, depth, alpha: float = 1.0, solver: str = "mixed_precision",
                            tol: float = REFINE_TOL, maxiter: int = REFINE_MAXITER) -> np.ndarray:
    """Inpaint a sparse depth map guided by its image (NYU v2 toolbox colorization).

    Args:
        rgb: (H, W, 3) float image in [0, 1] (numpy array or tensor).
        depth: (H, W) depth, 0 = missing; known values positive and finite.
        alpha: weight of the known values (the toolbox's 1: known pixels move a little towards their neighbours).
        solver: ``"mixed_precision"`` (float32 LU + float64 refinement, fastest: the LU by MKL PARDISO when
            ``mkl`` is installed, else by SuperLU), ``"mixed_precision_pardiso"`` / ``"mixed_precision_superlu"``
            (the same with that LU; PARDISO missing is an error), ``"nested_dissection"`` (float64 LU) or
            ``"spsolve"`` (SciPy's default direct solve); see the module docstring.
        tol: ``mixed_precision*`` only: stop refining when the last correction is at most ``tol * max(depth)``
            at every pixel.
        maxiter: ``mixed_precision*`` only: refinement steps allowed; if ``tol`` is not reached, a
            ``RuntimeWarning`` is issued and the float64 ``nested_dissection`` solve is returned instead.

    Returns:
        (H, W) float64 dense depth, in the units of ``depth``.

    Example:
        >>> rgb = np.full((8, 10, 3), 0.5)
        >>> d = np.zeros((8, 10)); d[::3, ::3] = 4.0
        >>> bool(np.allclose(fill_depth_colorization(rgb, d), 4.0))
        True
    """
    rgb, depth = _check_inputs(rgb, depth)
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float, np.floating)) or not alpha > 0:
        raise ValueError(f"alpha must be a positive number, got {alpha!r}")
    if solver not in INPAINT_SOLVERS:
        raise ValueError(f"solver must be one of {', '.join(INPAINT_SOLVERS)}, got {solver!r}")
    if solver == "mixed_precision_pardiso" and not pardiso_available():
        raise RuntimeError(f"solver='mixed_precision_pardiso' needs MKL PARDISO: {pardiso_unavailable_reason()}; "
                           "solver='mixed_precision' uses SciPy's SuperLU without it")
    if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating)) or not 0 <= tol < math.inf:
        raise ValueError(f"tol must be a finite number >= 0, got {tol!r}")
    if isinstance(maxiter, bool) or not isinstance(maxiter, (int, np.integer)) or maxiter < 0:
        raise ValueError(f"maxiter must be an integer >= 0, got {maxiter!r}")
    known = depth > 0
    scale = float(depth.max())
    A = colorization_system(rgb, known, alpha)
    b = (alpha * known * (depth / scale)).ravel()
    if solver.startswith("mixed_precision"):
        backend = solver.removeprefix("mixed_precision_") if solver != "mixed_precision" else (
            "pardiso" if pardiso_available() else "superlu")
        x = _solve_mixed_precision(A, b, depth.shape, float(tol), int(maxiter), backend)
    elif solver == "nested_dissection":
        x = _solve_nested_dissection(A, b, depth.shape)
    else:
        x = spla.spsolve(A.tocsc(), b)
    return x.reshape(depth.shape) * scale


def colorization_system(rgb: np.ndarray, known: np.ndarray, alpha: float = 1.0) -> sp.csr_matrix:
    """The (H*W, H*W) matrix ``A + alpha * diag(known)`` of the colorization inpainting (row-major pixels).

    Args:
        rgb: (H, W, 3) float image in [0, 1]; known: (H, W) bool, the pixels with depth.
    """
    H, W = known.shape
    grey = rgb.astype(np.float64) @ GREY_WEIGHTS
    padded = np.pad(grey, 1)
    inside = np.pad(np.ones((H, W), bool), 1)
    neighbours = np.stack([padded[1 + dy:1 + dy + H, 1 + dx:1 + dx + W] for dy, dx in _OFFSETS])  # (8,H,W)
    valid = np.stack([inside[1 + dy:1 + dy + H, 1 + dx:1 + dx + W] for dy, dx in _OFFSETS])

    # Window statistics over the in-image neighbours plus the centre.
    count = valid.sum(0) + 1
    mean = (np.where(valid, neighbours, 0.0).sum(0) + grey) / count
    var = (np.where(valid, (neighbours - mean) ** 2, 0.0).sum(0) + (grey - mean) ** 2) / count
    diff2 = np.where(valid, (neighbours - grey) ** 2, np.inf)
    csig = np.maximum(np.maximum(0.6 * var, -diff2.min(0) / _LOG_001), _CSIG_FLOOR)
    weights = np.exp(-diff2 / csig)  # exp(-inf) = 0 for the neighbours outside the image
    weights /= -weights.sum(0)  # the off-diagonal entries, -w_cn

    # CSR directly: each row holds its in-image window in raster order (centre in the middle), so the column
    # indices of a row come out sorted; the pattern depends on the size alone and is built once per size.
    H9 = H * W
    window = np.empty((H9, 9))
    window[:, :4] = weights[:4].reshape(4, H9).T
    window[:, 4] = (1.0 + alpha * known).ravel()
    window[:, 5:] = weights[4:].reshape(4, H9).T
    kept, indices, indptr = _window_pattern(H, W)
    # The pattern's arrays copied: the caller owns the matrix (pyamg, for one, eliminates zeros in place).
    return sp.csr_matrix((window.ravel().take(kept), indices.copy(), indptr.copy()), shape=(H9, H9))


@lru_cache(maxsize=2)
def _window_pattern(H: int, W: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The CSR pattern of ``colorization_system`` at (H, W): which of the (H*W, 9) window entries are inside
    the image (flat positions), their columns (int32, sorted per row) and the row pointers."""
    inside = np.pad(np.ones((H, W), bool), 1)
    keep = np.stack([inside[1 + dy:1 + dy + H, 1 + dx:1 + dx + W] for dy in (-1, 0, 1) for dx in (-1, 0, 1)],
                    axis=-1).reshape(H * W, 9)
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


def _solve_nested_dissection(A: sp.csr_matrix, b: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Solve A x = b by LU in nested-dissection order, diagonal pivots only (A is diagonally dominant)."""
    order = _nested_dissection_order(shape[0], shape[1], _ND_LEAF)
    x = np.empty_like(b)
    x[order] = _splu_no_pivoting(A[order][:, order].tocsc()).solve(b[order])
    return x


def _solve_mixed_precision(A: sp.csr_matrix, b: np.ndarray, shape: tuple[int, int], tol: float,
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
            previous = math.inf
            for step in range(1, maxiter + 1):
                dx = solve32(b - A @ x)
                x += dx
                size = float(np.abs(dx).max())
                if size <= tol:
                    return x
                if not size < 0.5 * previous:  # also NaN / inf
                    why = f"correction {size:.1e} at step {step} after {previous:.1e}: not converging"
                    break
                previous = size
    except RuntimeError as err:  # a zero pivot in float32: possible only for a nearly singular system
        why = f"float32 factorisation failed ({err})"
    warnings.warn(f"fill_depth_colorization: mixed-precision refinement {why}; "
                  "falling back to the float64 direct solve", RuntimeWarning, stacklevel=3)
    return _solve_nested_dissection(A, b, shape)


@contextmanager
def _float32_lu(A: sp.csr_matrix, shape: tuple[int, int], order: np.ndarray, backend: str):
    """Yield ``solve32(r) -> float64 x`` with A's float32 LU in ``order``, natural-order vectors in and out."""
    if backend == "pardiso":
        lu = _pardiso_analysis(shape, order, A)
        with lu.lock:
            lu.factorize(A.data.astype(np.float32))
            try:
                yield lambda r: lu.solve(r.astype(np.float32)).astype(np.float64)
            finally:
                lu.release_factor()
        return
    lu = _splu_no_pivoting(A[order][:, order].tocsc().astype(np.float32))

    def solve32(r: np.ndarray) -> np.ndarray:
        x = np.empty_like(r)
        x[order] = lu.solve(r[order].astype(np.float32))
        return x

    yield solve32


_PARDISO_CACHE: OrderedDict[tuple, PardisoLU] = OrderedDict()
_PARDISO_CACHE_SIZE = 2  # image sizes whose analysis is kept (~250 MB each at 375x1242)
_PARDISO_CACHE_LOCK = threading.Lock()


def _pardiso_analysis(shape: tuple[int, int], order: np.ndarray, A: sp.csr_matrix) -> PardisoLU:
    """The PARDISO analysis of ``colorization_system``'s pattern for an image of ``shape``: the pattern is a
    function of the size alone (the in-image 3x3 windows), so the analysis (0.4-0.5 s of a 375x1242 frame) is
    kept for the last two sizes."""
    key = tuple(shape)
    with _PARDISO_CACHE_LOCK:
        lu = _PARDISO_CACHE.pop(key, None)
        if lu is None:
            lu = PardisoLU(A.indptr, A.indices, order, np.float32)
        _PARDISO_CACHE[key] = lu
        while len(_PARDISO_CACHE) > _PARDISO_CACHE_SIZE:
            _PARDISO_CACHE.popitem(last=False)
        return lu


def _splu_no_pivoting(A_csc: sp.csc_matrix):
    return spla.splu(A_csc, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})


def _check_inputs(rgb, depth) -> tuple[np.ndarray, np.ndarray]:
    rgb, depth = _as_numpy(rgb), _as_numpy(depth)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be an (H, W, 3) image, got shape {rgb.shape}")
    if depth.ndim != 2 or depth.shape != rgb.shape[:2]:
        raise ValueError(f"depth must be (H, W) = {rgb.shape[:2]} like rgb, got shape {depth.shape}")
    if not np.issubdtype(rgb.dtype, np.floating):
        raise ValueError(f"rgb must be a float image in [0, 1], got dtype {rgb.dtype} "
                         "(divide an 8-bit image by 255)")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be a float array (0 = missing), got dtype {depth.dtype}")
    if not np.isfinite(rgb).all() or rgb.min() < 0 or rgb.max() > 1:
        raise ValueError(f"rgb must be finite and in [0, 1], got values in [{np.nanmin(rgb)}, {np.nanmax(rgb)}]")
    if not np.isfinite(depth).all() or (depth < 0).any():
        raise ValueError("depth must be finite and non-negative, with 0 for missing pixels "
                         f"(found {int((~np.isfinite(depth)).sum())} non-finite, {int((depth < 0).sum())} negative)")
    if min(depth.shape) < 2:
        raise ValueError(f"depth and rgb must be at least 2x2 pixels, got {depth.shape}")
    if not (depth > 0).any():
        raise ValueError(f"depth has no known pixel (all {depth.size} are 0): nothing to inpaint from")
    return rgb.astype(np.float64), depth.astype(np.float64)


def _as_numpy(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x)
