"""fill_depth_colorization: the toolbox's system built right, solvers that agree, recovery of known answers."""

import math
import warnings

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from selfsup_geo.data import SyntheticWorld, kitti_intrinsics
from selfsup_geo.eval import fill_depth_colorization, grid_solve, inpaint
from selfsup_geo.eval.inpaint import GREY_WEIGHTS, colorization_system, nested_dissection_order
from selfsup_geo.eval.pardiso import pardiso_available, pardiso_unavailable_reason

# The float32 LU of the mixed-precision solve, by each library that provides it. CI installs ``mkl``
# (the test extra), so both run there; elsewhere PARDISO's cases are skipped with the reason.
BACKENDS = ["mixed_precision_superlu",
            pytest.param("mixed_precision_pardiso", marks=pytest.mark.skipif(
                not pardiso_available(), reason=f"MKL PARDISO: {pardiso_unavailable_reason()}"))]


def _reference_system(rgb, known, alpha):
    """The toolbox's matrix written pixel by pixel from its description (slow, for small images only)."""
    H, W = known.shape
    grey = rgb @ GREY_WEIGHTS
    A = np.zeros((H * W, H * W))
    for i in range(H):
        for j in range(W):
            c = i * W + j
            nbrs = [(ii, jj) for ii in range(max(0, i - 1), min(H, i + 2))
                    for jj in range(max(0, j - 1), min(W, j + 2)) if (ii, jj) != (i, j)]
            g = np.array([grey[p] for p in nbrs])
            window = np.append(g, grey[i, j])
            csig = 0.6 * np.mean((window - window.mean()) ** 2)
            csig = max(csig, -np.min((g - grey[i, j]) ** 2) / math.log(0.01), 2e-6)
            w = np.exp(-((g - grey[i, j]) ** 2) / csig)
            w /= w.sum()
            for (ii, jj), wn in zip(nbrs, w):
                A[c, ii * W + jj] = -wn
            A[c, c] = 1.0 + alpha * known[i, j]
    return A


def test_system_matches_the_toolbox_definition_pixel_by_pixel():
    rng = np.random.default_rng(0)
    rgb = rng.random((5, 7, 3))
    rgb[:, :3] *= 0.05  # a dark block: strong edges, so the csig floors are exercised too
    known = rng.random((5, 7)) < 0.3
    A = colorization_system(rgb, known, alpha=0.7).toarray()
    np.testing.assert_allclose(A, _reference_system(rgb, known, 0.7), rtol=1e-12, atol=1e-15)


def test_nested_dissection_order_is_a_permutation():
    for h, w in ((1, 9), (7, 5), (13, 40)):
        order = nested_dissection_order(h, w, leaf=2)
        assert np.array_equal(np.sort(order), np.arange(h * w))


def _render(h=48, w=160, key=(5, 1)):
    world = SyntheticWorld(key=key)
    return world.render(world.camera_pose(0), kitti_intrinsics(h, w), h, w)


@pytest.mark.parametrize("mixed_solver", BACKENDS)
def test_solvers_agree_with_a_plain_dense_solve(mixed_solver):
    view = _render(24, 60)
    rng = np.random.default_rng(1)
    depth = np.where((rng.random(view.depth.shape) < 0.1) & (view.depth > 0), view.depth, 0.0)
    fast = fill_depth_colorization(view.image, depth, solver="nested_dissection")
    plain = fill_depth_colorization(view.image, depth, solver="spsolve")
    mixed = fill_depth_colorization(view.image, depth, solver=mixed_solver)
    A = colorization_system(view.image.astype(np.float64), depth > 0).toarray()
    dense = np.linalg.solve(A, (depth > 0).ravel() * depth.ravel()).reshape(depth.shape)
    np.testing.assert_allclose(fast, dense, rtol=1e-9)
    np.testing.assert_allclose(plain, dense, rtol=1e-9)
    np.testing.assert_allclose(mixed, dense, rtol=1e-8)
    # The same system, sparse LU: what the benchmark's speed-up is measured against.
    sparse = spla.spsolve(colorization_system(view.image.astype(np.float64), depth > 0).tocsc(),
                          ((depth > 0) * depth).ravel())
    np.testing.assert_allclose(fast.ravel(), sparse, rtol=1e-9)


def _kitti_like_frame(h=60, w=200, density=0.05, seed=4):
    """A street view with LiDAR-like sparse depth: 5% of the pixels known, up to 80 m, none in the sky."""
    view = _render(h, w, (5, 1))
    rng = np.random.default_rng(seed)
    keep = (rng.random(view.depth.shape) < density) & (view.depth > 0) & (view.depth <= 80)
    return view.image, np.where(keep, view.depth, 0.0).astype(np.float64)


@pytest.mark.parametrize("solver", ["mixed_precision", *BACKENDS])
def test_mixed_precision_default_matches_spsolve_to_1e_4_m_without_falling_back(solver):
    rgb, depth = _kitti_like_frame()
    assert 0.03 < np.mean(depth > 0) < 0.06 and depth.max() > 40
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no fallback warning: the refinement converged
        mixed = fill_depth_colorization(rgb, depth, solver=solver)
    plain = fill_depth_colorization(rgb, depth, solver="spsolve")
    assert np.abs(mixed - plain).max() <= 1e-4
    # The default tol: the error left, estimated from the contraction, <= 1e-8 of max depth (~1e-6 m here), far
    # less than the 1e-4 m asked for; an estimate that trusted a slow contraction would fail this.
    assert np.abs(mixed - plain).max() <= inpaint.REFINE_TOL * depth.max()


def test_the_default_solver_takes_pardiso_when_mkl_is_there_and_superlu_otherwise(monkeypatch):
    rgb, depth = _kitti_like_frame(30, 90)
    used = []
    real = grid_solve._float32_lu

    def spy(A, shape, order, backend):
        used.append(backend)
        return real(A, shape, order, backend)

    monkeypatch.setattr(grid_solve, "_float32_lu", spy)
    fill_depth_colorization(rgb, depth)
    assert used == ["pardiso" if pardiso_available() else "superlu"]
    monkeypatch.setattr(inpaint, "pardiso_available", lambda: False)
    monkeypatch.setattr(inpaint, "pardiso_unavailable_reason", lambda: "mkl_rt not found (test)")
    fill_depth_colorization(rgb, depth)
    assert used[-1] == "superlu"
    with pytest.raises(RuntimeError, match=r"needs MKL PARDISO: mkl_rt not found \(test\).*SuperLU"):
        fill_depth_colorization(rgb, depth, solver="mixed_precision_pardiso")


@pytest.mark.parametrize("solver", BACKENDS)
@pytest.mark.parametrize("kwargs", [{"maxiter": 0}, {"maxiter": 1, "tol": 0.0}])
def test_mixed_precision_warns_and_falls_back_to_the_exact_solve_when_refinement_does_not_converge(kwargs, solver):
    rgb, depth = _kitti_like_frame()
    with pytest.warns(RuntimeWarning, match="falling back to the float64 direct solve"):
        filled = fill_depth_colorization(rgb, depth, solver=solver, **kwargs)
    exact = fill_depth_colorization(rgb, depth, solver="nested_dissection")
    np.testing.assert_array_equal(filled, exact)  # the fallback is the float64 direct solve itself
    plain = fill_depth_colorization(rgb, depth, solver="spsolve")
    assert np.abs(filled - plain).max() <= 1e-8


@pytest.mark.parametrize("key", [(5, 1), (2, 2)])
def test_synthetic_depth_with_90_percent_removed_is_recovered_in_smooth_regions(key):
    view = _render(96, 320, key)
    gt = view.depth.astype(np.float64)
    rng = np.random.default_rng(2)
    keep = (rng.random(gt.shape) < 0.10) & (gt > 0)
    sparse = np.where(keep, gt, 0.0)
    filled = fill_depth_colorization(view.image, sparse)
    # Smooth: not sky and one surface over the 5x5 window (no depth edge nearby).
    s = np.pad(view.surface, 2, constant_values=-2)
    same = np.ones(gt.shape, bool)
    for dy in range(5):
        for dx in range(5):
            same &= s[dy:dy + gt.shape[0], dx:dx + gt.shape[1]] == view.surface
    scored = same & (gt > 0) & ~keep
    assert scored.sum() > 0.3 * gt.size
    abs_rel = np.mean(np.abs(filled[scored] - gt[scored]) / gt[scored])
    assert abs_rel < 0.05, abs_rel
    # Known pixels are almost kept: alpha=1 pulls each halfway to its neighbours' mean, which is close;
    # a large alpha pins them.
    assert np.median(np.abs(filled[keep] - gt[keep]) / gt[keep]) < 0.01
    pinned = fill_depth_colorization(view.image, sparse, alpha=1e4)
    assert np.max(np.abs(pinned[keep] - gt[keep]) / gt[keep]) < 1e-3


def test_constant_depth_stays_constant_for_any_image():
    rng = np.random.default_rng(3)
    rgb = rng.random((20, 30, 3))
    depth = np.where(rng.random((20, 30)) < 0.05, 7.25, 0.0)
    depth[0, 0] = 7.25
    np.testing.assert_allclose(fill_depth_colorization(rgb, depth), 7.25, rtol=1e-10)


def test_a_single_known_pixel_reaches_every_pixel_even_across_the_strongest_edges():
    # Black/white checkerboard: every neighbour differs by 1 grey level; no weight may underflow to 0, or the
    # system would split into parts cut off from the known pixel (singular).
    rgb = np.indices((12, 15)).sum(0)[..., None].repeat(3, 2) % 2 * 1.0
    depth = np.zeros((12, 15))
    depth[5, 7] = 3.0
    A = colorization_system(rgb, depth > 0)
    assert A.count_nonzero() == A.nnz == 12 * 15 * 9 - 2 * (12 + 15) * 3 + 4  # 9-point stencil, borders clipped
    np.testing.assert_allclose(fill_depth_colorization(rgb, depth), 3.0, rtol=1e-8)


def test_depth_edge_that_is_an_image_edge_stays_sharp():
    # Left half dark and 5 m away, right half bright and 10 m away; a few known pixels on each side.
    H, W = 20, 40
    rgb = np.zeros((H, W, 3))
    rgb[:, W // 2:] = 1.0
    truth = np.where(np.arange(W) < W // 2, 5.0, 10.0)[None].repeat(H, 0)
    depth = np.zeros((H, W))
    depth[::6, 3::8] = truth[::6, 3::8]
    filled = fill_depth_colorization(rgb, depth)
    assert np.abs(filled - truth).max() < 0.05  # the weights do not cross the edge
    blurred = fill_depth_colorization(np.full((H, W, 3), 0.5), depth)
    assert np.abs(blurred - truth).max() > 1.0  # without the edge the two depths mix


@pytest.mark.parametrize(
    ("rgb", "depth", "kwargs", "message"),
    [
        (np.zeros((4, 5)), np.ones((4, 5)), {}, r"rgb must be an \(H, W, 3\) image"),
        (np.zeros((4, 5, 3)), np.ones((4, 6)), {}, r"depth must be \(H, W\) = \(4, 5\)"),
        (np.zeros((4, 5, 3), np.uint8), np.ones((4, 5)), {}, "divide an 8-bit image by 255"),
        (np.zeros((4, 5, 3)), np.ones((4, 5), np.int32), {}, "depth must be a float array"),
        (np.full((4, 5, 3), 2.0), np.ones((4, 5)), {}, r"in \[0, 1\]"),
        (np.zeros((4, 5, 3)), np.full((4, 5), np.nan), {}, "1 non-finite|20 non-finite"),
        (np.zeros((4, 5, 3)), -np.ones((4, 5)), {}, "20 negative"),
        (np.zeros((4, 5, 3)), np.zeros((4, 5)), {}, "no known pixel"),
        (np.zeros((4, 5, 3)), np.ones((4, 5)), {"solver": "cg"}, "solver must be one of mixed_precision, mixed_precision_pardiso"),
        (np.zeros((4, 5, 3)), np.ones((4, 5)), {"tol": -1.0}, "tol must be a finite number >= 0"),
        (np.zeros((4, 5, 3)), np.ones((4, 5)), {"tol": np.inf}, "tol must be a finite number >= 0"),
        (np.zeros((4, 5, 3)), np.ones((4, 5)), {"maxiter": 2.5}, "maxiter must be an integer >= 0"),
        (np.zeros((4, 5, 3)), np.ones((4, 5)), {"maxiter": -1}, "maxiter must be an integer >= 0"),
        (np.zeros((4, 5, 3)), np.ones((4, 5)), {"alpha": 0}, "alpha must be a positive number"),
        (np.zeros((1, 5, 3)), np.ones((1, 5)), {}, "at least 2x2"),
    ],
)
def test_bad_input_is_named(rgb, depth, kwargs, message):
    with pytest.raises(ValueError, match=message):
        fill_depth_colorization(rgb, depth, **kwargs)


def test_every_system_owns_its_arrays_and_the_next_one_is_unchanged():
    """The pattern is built once per size; a caller that edits its matrix in place (pyamg eliminates zeros)
    must not reach the next one."""
    rgb, depth = _kitti_like_frame(20, 30)
    A = colorization_system(rgb, depth > 0)
    reference = A.copy()
    A.data[:] = 0.0
    A.eliminate_zeros()  # rewrites indices and indptr in place
    B = colorization_system(rgb, depth > 0)
    assert (B != reference).nnz == 0 and np.array_equal(B.indices, reference.indices)
