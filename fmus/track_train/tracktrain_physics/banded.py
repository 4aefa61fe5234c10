"""Banded SPD factorisation and a band of its inverse (for the moving-wheel coupling).

The constant Newmark matrix of the track, S = K + (2/h) C + (4/h^2) M, is symmetric
positive definite with half-bandwidth 3.  It is factorised once (LAPACK dpbtrf,
S = U^T U) and every step solves with it (two unit-diagonal triangular sweeps,
``unit_cholesky``; dpbtrs for several right-hand sides).

The wheel coupling needs the entries ``S^-1[a, b]`` for DOFs a, b under the wheels.
They are taken from a precomputed band of the inverse, ``Z[i, i + d]`` for
0 <= d <= B, computed exactly by the Takahashi recurrence (Takahashi, Fagan & Chin
1973; Erisman & Tinney, Comm. ACM 18 (1975) 177): with S = U1^T D U1, U1 unit upper,

    Z[i, j] = delta_ij / D_i - sum_{s=1..3} U1[i, i+s] Z[i+s, j]      (j >= i)

which for j - i <= B only uses entries within the same band.  B is chosen from the
measured decay of S^-1 (the Green's function of the beam on the foundation plus
the inertia and damping of the time step decays exponentially): beyond B every
entry is below ``DECAY_TOLERANCE`` times the diagonal, i.e. below round-off, so
treating it as zero changes nothing at double precision.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from .track import KD
from .unit_cholesky import solve_in_place, unit_diagonal


#: relative size of S^-1 entries treated as zero (below double round-off)
DECAY_TOLERANCE = 1e-18
#: largest band of the inverse stored (entries), beyond which dense columns are used
MAX_BAND_ENTRIES = 30_000_000


class BandedSPD:
    """Cholesky factor of an upper-banded SPD matrix (half-bandwidth ``KD``)."""

    def __init__(self, ab):
        factor, info = lapack.dpbtrf(ab, lower=0)
        if info != 0:
            raise np.linalg.LinAlgError(
                f"track matrix is not positive definite (dpbtrf info = {info})")
        self.factor = factor
        self.n = ab.shape[1]
        self._ab = ab
        # the per-step solve's form of the factor (unit_cholesky): U1, 1/d^2
        self._unit = unit_diagonal(factor)
        self._window = (0, factor, self._unit)   # (lo, factor of S[lo:, lo:], its U1, 1/d^2)

    def solve(self, b):
        x, info = lapack.dpbtrs(self.factor, b, lower=0)
        if info != 0:  # pragma: no cover - only for malformed input
            raise np.linalg.LinAlgError(f"dpbtrs failed (info = {info})")
        return x

    def window_factor(self, lo):
        """Cholesky factor of the trailing block S[lo:, lo:] (the matrix with the DOFs
        below lo clamped), factorised when lo changes (the last one is kept)."""
        return self._window_factors(lo)[1]

    def _window_factors(self, lo):
        if self._window[0] != lo:
            factor, info = lapack.dpbtrf(self._ab[:, lo:], lower=0)
            if info != 0:  # pragma: no cover - a principal block of an SPD matrix
                raise np.linalg.LinAlgError(f"dpbtrf failed (info = {info})")
            self._window = (lo, factor, unit_diagonal(factor))
        return self._window

    def solve_leading_inplace(self, b, hi, lo=0):
        """Solve with the block S[lo:hi, lo:hi] (the DOFs outside [lo, hi) clamped), written
        into b[lo:hi] (b contiguous float64), b zero beyond hi and left as it is below lo:
        used where the solution is negligible outside [lo, hi) (see ``model``).  With lo = 0
        this is the leading block, S[:hi, :hi] = U[:hi, :hi]^T U[:hi, :hi] of the one
        factor; otherwise the leading block of the factor of S[lo:, lo:].  Solved as
        ``unit_cholesky.solve_in_place`` (the same solution as dpbtrs to round-off)."""
        n = self.n
        unit, inv_d2 = self._unit if lo <= 0 else self._window_factors(lo)[2]
        if lo <= 0 and hi >= n:
            arg = b
        else:
            hi = min(hi, n)
            m = hi - max(lo, 0)
            arg = b[lo:hi]
            unit, inv_d2 = unit[:, :m], inv_d2[:m]
            b[hi:] = 0.0
        solve_in_place(KD, unit, inv_d2, arg)
        return b

    # ------------------------------------------------------------------ inverse band
    def decay_band(self, probes):
        """Number of DOFs beyond which |S^-1[:, p]| < DECAY_TOLERANCE * S^-1[p, p]
        for every probe DOF p (max over probes)."""
        rhs = np.zeros((self.n, len(probes)))
        rhs[probes, np.arange(len(probes))] = 1.0
        cols = self.solve(rhs)
        band = KD
        for j, p in enumerate(probes):
            big = np.nonzero(np.abs(cols[:, j]) > DECAY_TOLERANCE * abs(cols[p, j]))[0]
            band = max(band, int(np.max(np.abs(big - p))))
        return band + 2 * KD

    def inverse_band(self, band):
        """Z[i, d] = S^-1[i, i + d] for 0 <= d <= band (rows padded with zeros)."""
        n = self.n
        f = self.factor
        diag = f[KD].copy()
        u = np.zeros((n + KD + 1, KD + 1))          # u[i, s] = U1[i, i + s]
        for s in range(1, KD + 1):
            u[: n - s, s] = f[KD - s, s:] / diag[: n - s]
        inv_d = 1.0 / (diag * diag)
        z = np.zeros((n + band + KD + 1, band + 1))
        width = band + 1
        for i in range(n - 1, -1, -1):
            row = z[i]
            u1, u2, u3 = u[i, 1], u[i, 2], u[i, 3]
            # d >= s part: Z[i+s, i+d] = z[i+s, d-s]
            row[1:] = -u1 * z[i + 1, : width - 1]
            row[2:] -= u2 * z[i + 2, : width - 2]
            row[3:] -= u3 * z[i + 3, : width - 3]
            # d < s part (only d = 1, 2): Z[i+s, i+d] = Z[i+d, i+s] = z[i+d, s-d]
            row[1] -= u2 * z[i + 1, 1] + u3 * z[i + 1, 2]
            row[2] -= u3 * z[i + 2, 1]
            row[0] = inv_d[i] - (u1 * row[1] + u2 * row[2] + u3 * row[3])
        return z


class InverseBand:
    """Rows of S^-1 within +-B of the diagonal (see the module docstring).

    ``rows[c, B + d] = S^-1[c, c + d]`` for -B <= d <= B (zero outside the matrix).
    """

    def __init__(self, factor: BandedSPD, probes):
        self.factor = factor
        n = factor.n
        band = min(factor.decay_band(probes), n - 1)
        if n * (2 * band + 1) > MAX_BAND_ENTRIES:
            raise MemoryError("inverse band too wide")
        self.band = band
        self.width = 2 * band + 1
        zb = factor.inverse_band(band)
        # stored with KD zeros either side of every row (flat, for element_rows); rows
        # is a view of the band itself
        self._stride = self.width + 2 * KD
        ext = np.zeros((n + KD, self._stride))
        rows = ext[:n, KD:KD + self.width]
        rows[:, band:] = zb[:n]
        for d in range(1, band + 1):
            rows[d:, band - d] = zb[: n - d, d]
        self.rows = rows
        self._ext_flat = ext.reshape(-1)
        self._pair_cache = None
        # element_rows(c)[a, k] = ext[c + a, KD - a + k]: a strided view of ext, so an
        # element's 4 rows are 4 contiguous runs
        flat = ext.reshape(-1)
        step = flat.strides[0]
        self._element_windows = np.lib.stride_tricks.as_strided(
            flat[KD:], shape=(n - KD, 4, self.width + KD),
            strides=(self._stride * step, (self._stride - 1) * step, step), writeable=False)

    def blocks(self, dofs, cols=None):
        """S^-1[dofs[i, a], cols[j, b]] as an (m, 4, mc, 4) array (cols = dofs if None)."""
        if cols is None and dofs.shape[0] ** 2 > 64:
            return self._pair_blocks(dofs)
        cols = dofs if cols is None else cols
        m, mc = dofs.shape[0], cols.shape[0]
        if m * mc > 64:
            # many wheels (several cars): only pairs of elements within the band can have
            # non-zero entries (|c_i - c_l| <= B + 3); gather those, zeros elsewhere
            ii, ll = np.nonzero(np.abs(dofs[:, :1] - cols[:, 0]) <= self.band + KD)
            a = dofs[ii][:, :, None]                              # (pairs, 4, 1)
            d = cols[ll][:, None, :] - a + self.band              # (pairs, 4, 4)
            far = (d < 0) | (d >= self.width)
            d[far] = 0
            values = self.rows[a, d]
            values[far] = 0.0
            out = np.zeros((m, 4, mc, 4))
            out[ii, :, ll, :] = values
            return out
        a = dofs[:, :, None, None]
        d = cols[None, None, :, :] - a + self.band
        far = (d < 0) | (d >= self.width)
        d[far] = 0
        out = self.rows[a, d]
        out[far] = 0.0
        return out

    def _pair_blocks(self, dofs):
        """``blocks(dofs)`` for many wheels: the same entries as the pairs path of
        ``blocks`` (the same stored numbers), with the index pattern - which pairs, where
        in the band, where in the result - cached on the DOFs' offsets from dofs[0, 0]: a
        train on a uniform mesh, whose wheels all enter their next elements together, keeps
        it, and a refresh is one gather from the flat band and one scatter."""
        base = int(dofs[0, 0])
        rel = dofs - base
        key = rel.tobytes()
        cache = self._pair_cache
        if cache is None or cache[0] != key:
            m = dofs.shape[0]
            ii, ll = np.nonzero(np.abs(rel[:, :1] - rel[:, 0]) <= self.band + KD)
            a = rel[ii][:, :, None]                               # (pairs, 4, 1)
            d = rel[ll][:, None, :] - a + self.band               # (pairs, 4, 4)
            far = (d < 0) | (d >= self.width)
            offset = a * self._stride + KD + d                    # rows[c, d] in ext, - base
            offset[far] = 0
            target = (((ii[:, None, None] * 4 + np.arange(4)[None, :, None]) * m
                       + ll[:, None, None]) * 4 + np.arange(4)[None, None, :])
            cache = self._pair_cache = (key, offset, far, target, (m, 4, m, 4))
        _, offset, far, target, shape = cache
        values = self._ext_flat[offset + base * self._stride]
        values[far] = 0.0
        out = np.zeros(shape)
        out.reshape(-1)[target] = values
        return out

    def padded_buffer(self):
        """A zero-padded vector (n + 2B + 3) and its element-windows view:
        windows[c] = r[c - B .. c + 3 + B] (the window of the 4 DOFs c..c+3)."""
        padded = np.zeros(self.factor.n + 2 * self.band + 3)
        windows = np.lib.stride_tricks.sliding_window_view(padded, self.width + 3)
        return padded, windows

    def element_rows(self, first_dofs):
        """rows4[i, a, k] = S^-1[c + a, c - B + k], c = first_dofs[i], k < 2B + 4: the
        rows of the 4 DOFs of an element on their common window."""
        return self._element_windows[first_dofs]
