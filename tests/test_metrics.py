"""Depth and normal metrics against hand-computed values."""

import math

import numpy as np
import pytest
import torch

from selfsup_geo.eval import compute_normal_metrics


def _normals_at_angles(degrees):
    """(3, 1, N) unit normals at the given angles from (0, 0, -1), rotated about the x axis."""
    a = torch.deg2rad(torch.tensor(degrees, dtype=torch.float64))
    return torch.stack([torch.zeros_like(a), torch.sin(a), -torch.cos(a)])[:, None, :]


def test_normal_median_is_numpys_for_an_even_count():
    gt = _normals_at_angles([0.0] * 4)
    pred = _normals_at_angles([10.0, 20.0, 31.0, 40.0])
    m = compute_normal_metrics(gt, pred)
    assert m["median"] == pytest.approx(25.5, abs=1e-6)  # torch.median would give the lower middle value, 20
    assert m["mean"] == pytest.approx(25.25, abs=1e-6)
    assert (m["a11"], m["a22"], m["a30"]) == (0.25, 0.5, 0.5)


@pytest.mark.parametrize("n", [1, 5, 6, 101])
def test_normal_median_matches_numpy_on_random_errors(n):
    rng = np.random.default_rng(n)
    angles = rng.uniform(0, 90, n)
    m = compute_normal_metrics(_normals_at_angles([0.0] * n), _normals_at_angles(angles.tolist()))
    assert m["median"] == pytest.approx(float(np.median(angles)), abs=1e-6)
    assert math.isclose(m["mean"], float(np.mean(angles)), abs_tol=1e-6)


def test_normal_median_respects_the_mask():
    gt = _normals_at_angles([0.0] * 4)
    pred = _normals_at_angles([10.0, 20.0, 30.0, 80.0])
    m = compute_normal_metrics(gt, pred, mask=torch.tensor([[True, True, True, False]]))
    assert m["median"] == pytest.approx(20.0, abs=1e-6)
