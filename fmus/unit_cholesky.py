"""Solves with a banded Cholesky factor written ``S = U1ᵀ D² U1`` (U1 unit upper).

LAPACK's ``dpbtrs`` solves ``S x = b`` with the upper band factor ``S = Uᵀ U`` by two
triangular sweeps, each dividing by the diagonal of U at every row: 2n divisions on the
sweeps' critical path (each row waits for the one before).  With the rows of U divided
by its diagonal d, ``U = D U1``, the same solve is

    U1ᵀ y = b,   y ← y / d²,   U1 x = y

two unit-diagonal banded triangular sweeps (BLAS ``dtbsv``, no division) and one
vector product, the same solution to round-off: measured on this project's 2-core
machine, 14 µs instead of 25 µs for 1600 DOFs with half-bandwidth 3 (the track's active
window), 52 µs instead of 88 µs for 5752 DOFs with half-bandwidth 4 (the catenary).

Plain numpy/scipy, written once: each unit's physics package holds a symbolic link to it
(``tracktrain_physics/unit_cholesky.py``, ``catenary_physics/unit_cholesky.py``), so the
wheel and each FMU carry a copy inside the unit's own uniquely named package.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg.blas import dtbsv


def unit_diagonal(chol: np.ndarray):
    """``(U1, 1 / d²)`` of the upper band Cholesky factor ``chol`` (LAPACK storage,
    ``chol[kd + i - j, j] = U[i, j]``, as ``dpbtrf`` returns it): U1 in the same storage
    (Fortran order, its unit diagonal stored as ones) and the vector 1/d²."""
    kd = chol.shape[0] - 1
    n = chol.shape[1]
    d = chol[kd].copy()
    unit = np.zeros(chol.shape, order="F")
    for row in range(kd + 1):            # storage row `row`: U[j - kd + row, j]
        off = kd - row
        unit[row, off:] = chol[row, off:] / d[:n - off]
    return unit, 1.0 / (d * d)


def solve_in_place(kd: int, unit: np.ndarray, inv_d2: np.ndarray, r: np.ndarray):
    """``S⁻¹ r`` written into r (1-D, its length that of ``unit``'s columns); returns r.
    A contiguous float64 r (a view included) is solved in place, anything else via a
    copy that is written back."""
    x = dtbsv(kd, unit, r, trans=1, diag=1, overwrite_x=1)
    x *= inv_d2
    x = dtbsv(kd, unit, x, trans=0, diag=1, overwrite_x=1)
    if x is not r:
        r[...] = x
    return r
