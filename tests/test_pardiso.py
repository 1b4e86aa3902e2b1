"""MKL PARDISO through ctypes: exact solves, a kept analysis reused for new values, frames that never see each
other's factors, a clear error when the library is missing."""

import threading

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from selfsup_geo.eval import fill_depth_colorization, pardiso
from selfsup_geo.eval.inpaint import colorization_system, nested_dissection_order
from selfsup_geo.eval.pardiso import PardisoLU, pardiso_available, pardiso_unavailable_reason

needs_pardiso = pytest.mark.skipif(not pardiso_available(), reason=f"MKL PARDISO: {pardiso_unavailable_reason()}")


def _nonsymmetric_system(n=300, seed=0):
    """A random nonsymmetric sparse matrix with a symmetric pattern and a dominant diagonal."""
    rng = np.random.default_rng(seed)
    M = sp.random(n, n, density=0.02, random_state=seed)
    pattern = ((M + M.T) != 0).astype(float)
    values = pattern.multiply(rng.uniform(-1, 1, (n, n)))
    A = (values + sp.diags(np.abs(values).sum(1).A1 + 1.0)).tocsr()
    A.sort_indices()
    return A, rng.standard_normal(n)


@needs_pardiso
def test_float64_lu_solves_exactly_in_any_fill_order():
    A, b = _nonsymmetric_system()
    order = np.random.default_rng(3).permutation(A.shape[0])
    lu = PardisoLU(A.indptr, A.indices, order, np.float64)
    lu.factorize(A.data)
    assert lu.perturbed_pivots == 0 and lu.factor_nonzeros >= A.nnz
    np.testing.assert_allclose(lu.solve(b), spla.spsolve(A.tocsc(), b), rtol=1e-11, atol=1e-12)


@needs_pardiso
@pytest.mark.parametrize("dtype, rtol", [(np.float64, 1e-11), (np.float32, 1e-4)])
def test_the_structurally_symmetric_type_gives_the_same_solve(dtype, rtol):
    A, b = _nonsymmetric_system(seed=4)
    assert abs(A - A.T).max() > 0.1  # the numbers are not symmetric, only the pattern
    order = np.random.default_rng(5).permutation(A.shape[0])
    lu = PardisoLU(A.indptr, A.indices, order, dtype, structurally_symmetric=True)
    assert lu.mtype == 1
    lu.factorize(A.data)
    assert lu.perturbed_pivots == 0
    np.testing.assert_allclose(lu.solve(b), spla.spsolve(A.tocsc(), b), rtol=rtol, atol=rtol)


@needs_pardiso
def test_a_pattern_that_is_not_symmetric_is_refused_as_structurally_symmetric():
    A, _ = _nonsymmetric_system(60, seed=6)
    B = (A + sp.csr_matrix(([1.0], ([0], [59])), shape=A.shape)).tocsr()  # (0, 59) without (59, 0)
    B.sort_indices()
    assert A[59, 0] == 0
    with pytest.raises(ValueError, match=r"holds \(i, j\) without \(j, i\)"):
        PardisoLU(B.indptr, B.indices, np.arange(60), structurally_symmetric=True)
    assert PardisoLU(B.indptr, B.indices, np.arange(60)).mtype == 11


@needs_pardiso
def test_the_analysis_is_reused_for_new_values_of_the_same_pattern():
    A, b = _nonsymmetric_system(seed=1)
    lu = PardisoLU(A.indptr, A.indices, np.arange(A.shape[0]), np.float32)
    lu.factorize(A.data)
    x = lu.solve(b)
    assert x.dtype == np.float32
    np.testing.assert_allclose(x, spla.spsolve(A.tocsc(), b), rtol=1e-4, atol=1e-5)
    lu.release_factor()
    with pytest.raises(RuntimeError, match="before factorize"):
        lu.solve(b)
    B = A.copy()
    B.data = B.data * np.random.default_rng(2).uniform(0.5, 2.0, B.nnz)  # same pattern, other numbers
    B = B + sp.diags(np.abs(B).sum(1).A1)
    B = B.tocsr()
    B.sort_indices()
    assert np.array_equal(B.indices, A.indices) and np.array_equal(B.indptr, A.indptr)
    lu.factorize(B.data)
    np.testing.assert_allclose(lu.solve(b), spla.spsolve(B.tocsc(), b), rtol=1e-4, atol=1e-5)


@needs_pardiso
def test_bad_arguments_are_named():
    A, _ = _nonsymmetric_system(50)
    with pytest.raises(ValueError, match=r"order must have shape \(50,\)"):
        PardisoLU(A.indptr, A.indices, np.arange(49))
    with pytest.raises(ValueError, match="dtype must be float32 or float64"):
        PardisoLU(A.indptr, A.indices, np.arange(50), np.float16)
    lu = PardisoLU(A.indptr, A.indices, np.arange(50))
    with pytest.raises(ValueError, match=rf"values must have shape \({A.nnz},\)"):
        lu.factorize(A.data[:-1])


def _frames(count, h=40, w=120):
    """Different images and depths of one size: the kept PARDISO analysis serves them all."""
    rng = np.random.default_rng(7)
    frames = []
    for _ in range(count):
        rgb = np.clip(np.cumsum(rng.normal(0, 0.03, (h, w, 3)), axis=1) + 0.5, 0, 1)
        depth = np.where(rng.random((h, w)) < 0.08, rng.uniform(2, 60, (h, w)), 0.0)
        frames.append((rgb, depth))
    return frames


@needs_pardiso
def test_consecutive_frames_of_one_size_each_get_their_own_answer():
    for rgb, depth in _frames(3):
        filled = fill_depth_colorization(rgb, depth, solver="mixed_precision_pardiso")
        exact = spla.spsolve(colorization_system(rgb, depth > 0).tocsc(), ((depth > 0) * depth).ravel())
        np.testing.assert_allclose(filled.ravel(), exact, rtol=1e-7, atol=1e-7)


@needs_pardiso
def test_the_kept_analysis_and_factors_are_freed_on_request_and_rebuilt_after():
    from selfsup_geo.eval import grid_solve
    from selfsup_geo.eval.inpaint import release_solver_memory

    (rgb, depth), (rgb2, depth2) = _frames(2)
    release_solver_memory()  # whatever earlier tests left
    first = fill_depth_colorization(rgb, depth, solver="mixed_precision_pardiso")
    assert grid_solve._pardiso_analysis.cache_info().currsize == 1
    release_solver_memory()
    assert grid_solve._pardiso_analysis.cache_info().currsize == 0
    again = fill_depth_colorization(rgb, depth, solver="mixed_precision_pardiso")  # a fresh analysis
    np.testing.assert_array_equal(again, first)
    other = fill_depth_colorization(rgb2, depth2, solver="mixed_precision_pardiso")  # into the kept factors
    exact = spla.spsolve(colorization_system(rgb2, depth2 > 0).tocsc(), ((depth2 > 0) * depth2).ravel())
    np.testing.assert_allclose(other.ravel(), exact, rtol=1e-7, atol=1e-7)


@needs_pardiso
def test_threads_sharing_the_kept_analysis_do_not_mix_their_factors():
    frames = _frames(4)
    expected = [fill_depth_colorization(rgb, depth, solver="nested_dissection") for rgb, depth in frames]
    results: dict[int, np.ndarray] = {}

    def run(i):
        results[i] = fill_depth_colorization(*frames[i], solver="mixed_precision_pardiso")

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(frames))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i, exact in enumerate(expected):
        np.testing.assert_allclose(results[i], exact, rtol=1e-7, atol=1e-7)


def test_a_missing_library_is_reported_with_what_to_install(monkeypatch, tmp_path):
    missing = tmp_path / "libmkl_rt.so.3"
    monkeypatch.setenv("SELFSUP_GEO_MKL_RT", str(missing))
    pardiso._load.cache_clear()
    try:
        assert not pardiso_available()
        assert str(missing) in pardiso_unavailable_reason() and "pip install mkl" in pardiso_unavailable_reason()
        A, _ = _nonsymmetric_system(20)
        with pytest.raises(RuntimeError, match="PARDISO is not available: .*pip install mkl"):
            PardisoLU(A.indptr, A.indices, np.arange(20))
    finally:
        monkeypatch.delenv("SELFSUP_GEO_MKL_RT")
        pardiso._load.cache_clear()


@needs_pardiso
def test_the_grid_order_gives_less_fill_than_none():
    rgb, depth = _frames(1, 30, 60)[0]
    A = colorization_system(rgb, depth > 0)
    natural = PardisoLU(A.indptr, A.indices, np.arange(A.shape[0]))
    dissected = PardisoLU(A.indptr, A.indices, nested_dissection_order(30, 60))
    assert dissected.factor_nonzeros < 0.8 * natural.factor_nonzeros


def _fill_in_child(queue, rgb, depth):
    queue.put(fill_depth_colorization(rgb, depth, solver="mixed_precision_pardiso"))


@needs_pardiso
def test_a_forked_worker_reuses_the_parents_analysis_and_gets_its_own_answer():
    """DataLoader workers are forked: the child inherits the kept analysis (and MKL, sequential) of the parent."""
    import multiprocessing

    frames = _frames(2)
    fill_depth_colorization(*frames[0], solver="mixed_precision_pardiso")  # the parent keeps this size's analysis
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    child = context.Process(target=_fill_in_child, args=(queue, *frames[1]))
    child.start()
    filled = queue.get(timeout=60)
    child.join(timeout=60)
    assert child.exitcode == 0
    exact = fill_depth_colorization(*frames[1], solver="nested_dissection")
    np.testing.assert_allclose(filled, exact, rtol=1e-7, atol=1e-7)
