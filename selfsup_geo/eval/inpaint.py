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
fill-reducing order for grid graphs, and the LU is taken in that order without pivoting (``grid_solve.py``).

``solver="mixed_precision"`` (default) factorises in single precision and refines in double (Wilkinson's
iterative refinement, what LAPACK's dsgesv does): x <- x + LU32^-1 (b - A x), the residual in float64 with the
float64 matrix. Each step shrinks the error by about cond(A) * 6e-8 (measured 1e-3 to 4e-3 per step on 375x1242
KITTI-like frames), so 3 steps reach 1e-9 m. It stops when the error left, estimated from the last correction
c_k and the contraction theta = 2 c_k / c_(k-1) as c_k theta / (1 - theta) (maximum norms; the factor 2 because
the contraction grows by up to 1.5x from step to step), is <= ``tol`` times max(depth). The default 1e-7 is 1e-5 m
at 100 m, a tenth of the 1e-4 m the evaluation allows and ~1/2500 of the quantisation of KITTI's ground truth
(1/256 px of disparity: 2.5 cm at 50 m); it ends most frames after the second correction. If a correction
is not below half the previous one, or ``maxiter`` steps do not reach ``tol``, or the float32 factorisation
fails, it warns and falls back to the float64 solve. The float32 LU is MKL PARDISO's (``pip install mkl``; the
``pardiso`` extra) when MKL loads, SciPy's SuperLU otherwise; ``"mixed_precision_pardiso"`` and
``"mixed_precision_superlu"`` name one. PARDISO takes the same nested-dissection order (less fill than its own
METIS here), keeps its symbolic analysis and the last factors' memory for the last two image sizes (the pattern
depends on nothing else; ~430 MB a size at 375x1242, freed by ``release_solver_memory()``), and factorises
the 10 GFLOP of a 375x1242 frame at ~14 GFLOP/s on one core, 2.3x faster than SuperLU, as a structurally
symmetric matrix (diagonal pivots; selfsup_geo/eval/pardiso.py). ``solver="nested_dissection"`` is the float64
nested-dissection SuperLU; ``solver="spsolve"`` is SciPy's plain ``spsolve`` (SuperLU, COLAMD ordering, partial
pivoting), the reference. All agree to rounding; benchmarks/bench_inpaint.py times them.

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
solve 2.2 s with SuperLU (1.6 s of it the float32 factorisation) and 0.9 s with PARDISO (0.65-0.75 s of it
the factorisation, 0.08 s building the system, 0.13 s three triangular solves).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .grid_solve import (
    REFINE_MAXITER,
    REFINE_TOL,
    nested_dissection_order,
    nine_point_pattern,
    release_solver_memory,
    solve_mixed_precision,
    solve_nested_dissection,
    window_inside,
)
from .pardiso import pardiso_available, pardiso_unavailable_reason

__all__ = [
    "GREY_WEIGHTS",
    "INPAINT_SOLVERS",
    "colorization_system",
    "fill_depth_colorization",
    "nested_dissection_order",
    "release_solver_memory",
]

GREY_WEIGHTS = np.array([0.2989, 0.5870, 0.1140])  # MATLAB rgb2gray, which the toolbox uses
INPAINT_SOLVERS = ("mixed_precision", "mixed_precision_pardiso", "mixed_precision_superlu", "nested_dissection",
                   "spsolve")
_OFFSETS = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)]
_LOG_001 = math.log(0.01)
_CSIG_FLOOR = 2e-6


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
        tol: ``mixed_precision*`` only: stop refining when the error left, estimated from the last two
            corrections, is at most ``tol * max(depth)`` at every pixel.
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
    if solver == "mixed_precision":
        solver = "mixed_precision_pardiso" if pardiso_available() else "mixed_precision_superlu"
    if solver.startswith("mixed_precision_"):
        backend = solver.removeprefix("mixed_precision_")
        x = solve_mixed_precision(A, b, depth.shape, float(tol), int(maxiter), backend)
    elif solver == "nested_dissection":
        x = solve_nested_dissection(A, b, depth.shape)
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
    padded = np.pad(grey, 1)  # zeros outside: an out-of-image neighbour adds nothing to a window's sum
    outside, count = _window_outside(H, W)
    # One (H, W) map at a time, in place: the same sums in the same order as over an (8, H, W) stack, bit for
    # bit, at a third less time (each map fits in cache, no temporaries of the stack's size).
    neighbours = np.empty((8, H, W))
    for k, (dy, dx) in enumerate(_OFFSETS):
        neighbours[k] = padded[1 + dy:1 + dy + H, 1 + dx:1 + dx + W]

    # Window statistics over the in-image neighbours plus the centre.
    mean = neighbours.sum(0)  # numpy adds the 8 maps in order, as a loop would
    mean += grey
    mean /= count
    var, term = np.zeros((H, W)), np.empty((H, W))
    for k in range(8):
        np.subtract(neighbours[k], mean, out=term)
        term *= term
        np.copyto(term, 0.0, where=outside[k])
        var += term
    np.subtract(grey, mean, out=term)
    term *= term
    var += term
    var /= count
    diff2 = neighbours  # from here on, (g_n - g_c)^2 in place of the neighbours
    diff2 -= grey
    diff2 *= diff2
    np.copyto(diff2, np.inf, where=outside)
    csig = np.maximum(np.maximum(0.6 * var, -diff2.min(0) / _LOG_001), _CSIG_FLOOR)
    diff2 /= csig
    np.negative(diff2, out=diff2)
    # exp(-inf) = 0 for the neighbours outside the image. (PyTorch's exp is 2.6x faster here, but a process
    # forked after PyTorch ran OpenMP threads hangs in it: DataLoader workers, multiprocessing pools.)
    weights = np.exp(diff2, out=diff2)
    total = weights.sum(0)
    np.negative(total, out=total)
    weights /= total  # the off-diagonal entries, -w_cn

    # CSR directly: each row holds its in-image window in raster order (centre in the middle), so the column
    # indices of a row come out sorted; the pattern depends on the size alone and is built once per size.
    H9 = H * W
    window = np.empty((H9, 9))
    window[:, :4] = weights[:4].reshape(4, H9).T
    window[:, 4] = (1.0 + alpha * known).ravel()
    window[:, 5:] = weights[4:].reshape(4, H9).T
    kept, indices, indptr = nine_point_pattern(H, W)
    # The pattern's arrays copied: the caller owns the matrix (pyamg, for one, eliminates zeros in place).
    return sp.csr_matrix((window.ravel().take(kept), indices.copy(), indptr.copy()), shape=(H9, H9))


@lru_cache(maxsize=2)
def _window_outside(H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """(8, H, W) bool, where each neighbour offset falls outside the image, and (H, W) float, the in-image
    pixels of each 3x3 window (centre included). Read-only, shared."""
    inside = window_inside(H, W)
    outside = ~np.delete(inside, 4, axis=0)  # the centre (offset 0, 0) is always inside
    count = inside.sum(0).astype(np.float64)
    for array in (outside, count):
        array.flags.writeable = False
    return outside, count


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
