"""fmus/unit_cholesky.py (both units' per-step banded solve) against an independent dense
solve.  Oracle: numpy.linalg.solve of the full matrix assembled from the band; tolerance
1e-12 relative (the matrices below have condition numbers < 1e3: round-off ~1e-14)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg.lapack import dpbtrf

from railcosim.fmus.unit_cholesky import solve_in_place, unit_diagonal


def _spd_band(n, kd, seed):
    """A random SPD matrix, half-bandwidth kd: LAPACK upper band storage and dense."""
    rng = np.random.default_rng(seed)
    dense = np.zeros((n, n))
    for d in range(1, kd + 1):
        off = rng.uniform(-1.0, 1.0, n - d)
        dense[np.arange(n - d), np.arange(d, n)] = off
        dense[np.arange(d, n), np.arange(n - d)] = off
    dense[np.arange(n), np.arange(n)] = 2.0 * kd + 1.0 + rng.uniform(0.0, 1.0, n)
    ab = np.zeros((kd + 1, n))
    for d in range(kd + 1):
        ab[kd - d, d:] = dense[np.arange(n - d), np.arange(d, n)]
    return ab, dense


@pytest.mark.parametrize("kd", [3, 4])
def test_the_unit_diagonal_solve_is_the_dense_solve(kd):
    n = 400
    ab, dense = _spd_band(n, kd, seed=kd)
    chol, info = dpbtrf(ab, lower=0)
    assert info == 0
    unit, inv_d2 = unit_diagonal(chol)
    assert np.all(unit[kd] == 1.0)                      # the unit diagonal is stored
    b = np.random.default_rng(7).standard_normal(n)
    x = b.copy()
    out = solve_in_place(kd, unit, inv_d2, x)
    assert out is x                                     # in place for contiguous input
    exact = np.linalg.solve(dense, b)
    assert np.max(np.abs(x - exact)) <= 1e-12 * np.max(np.abs(exact))


def test_a_leading_block_solve_uses_the_leading_columns():
    """TrackTrain solves S[:m, :m] with the first m columns of the factor (a clamp at m):
    the leading block of S = U^T U is U[:m, :m]^T U[:m, :m]."""
    kd, n, m = 3, 300, 170
    ab, dense = _spd_band(n, kd, seed=11)
    chol, _ = dpbtrf(ab, lower=0)
    unit, inv_d2 = unit_diagonal(chol)
    b = np.random.default_rng(3).standard_normal(n)
    x = b.copy()
    solve_in_place(kd, unit[:, :m], inv_d2[:m], x[:m])  # a view: solved in place
    exact = np.linalg.solve(dense[:m, :m], b[:m])
    assert np.max(np.abs(x[:m] - exact)) <= 1e-12 * np.max(np.abs(exact))
    assert np.array_equal(x[m:], b[m:])                 # untouched beyond the block


def test_a_right_hand_side_that_is_not_contiguous_float64_is_written_back():
    """A strided or non-float64 right-hand side is solved via a copy and written back."""
    kd, n = 3, 200
    ab, dense = _spd_band(n, kd, seed=5)
    chol, _ = dpbtrf(ab, lower=0)
    unit, inv_d2 = unit_diagonal(chol)
    b = np.random.default_rng(9).standard_normal(2 * n)
    strided = b[::2]
    expected = np.linalg.solve(dense, strided.copy())
    assert solve_in_place(kd, unit, inv_d2, strided) is strided
    assert np.max(np.abs(strided - expected)) <= 1e-12 * np.max(np.abs(expected))
