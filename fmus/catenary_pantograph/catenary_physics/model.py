"""Catenary–pantograph stepper: generalized-α (Newmark average acceleration for
rho_inf = 1) with the seed paper's recursive–iterative correction for slack droppers and
unilateral contact; the run starts in the static contact equilibrium.

Equation of motion (seed paper eq. (2), in FE form, displacements from static
equilibrium)::

    M q'' + C q' + [K_const + K̂_const − (1−κ) K̂_ws(q)] q = f_slack(q) + Σ_i F_i n_i(t)

* ``K_const + K̂_const`` (= ``Catenary.K``): wires, arms, supports and *all*
  droppers with their tension stiffness k_r;
* ``K̂_ws(q)``: droppers identified as slack at the current step; a dropper is slack
  when its total force ``T0 + k_r (w_m − w_c)`` would be compressive, its force is
  then ``κ k_r (δ0 + δ)`` with ``δ0 = T0/k_r``, i.e. the correction force on the
  pair ``b = e_m − e_c`` is ``φ b`` with ``φ = (1−κ) k_r (δ0 + b^T q)``
  (this includes the loss of the static tension, ``f_slack``);
* contact ``i``: penalty ``F_i = F0 + k_c (z_head,i − s(x_i) − n_i(x_i)^T q)`` if
  positive, else 0 (unilateral), ``n_i`` the contact-wire Hermite shape functions at
  the moving contact point ``x_i(t) = x_i0 + v t``, ``s(x)`` the static (form-found)
  height of the contact wire — level at supports and droppers, sagging in between —
  which the head has to follow; ``F0`` the static uplift force (the pantograph
  coordinates are measured from the static contact at design height, see
  pantograph.py).

Newmark (β = 1/4, γ = 1/2) at step h: ``S q_{n+1} = r_n + Σ F_i n_i + Σ φ_l b_l`` with
``S = K + (2/h) C + (4/h²) M`` and ``r_n = M(4/h² q + 4/h q' + q'') + C(2/h q + q')``.
``S`` is banded (half-bandwidth 4, DOFs ordered by x) and factorised once per step
size (LAPACK ``dpbtrf``; the per-step solve uses it as ``S = U^T D^2 U`` with U unit
upper triangular: two unit-diagonal banded triangular solves, BLAS ``dtbsv``, without
dpbtrs's divisions).  Everything that switches is an unknown *force* at a fixed
place, so one banded solve per step suffices:

    q_{n+1} = y0 + Σ_i z_i F_i + Σ_{l∈slack} Z_l φ_l,
    y0 = S⁻¹ r_n,  z_i = S⁻¹ n_i (cached per element, see ``element_columns``),
    Z_l = S⁻¹ b_l (precomputed for every dropper).

The columns ``S⁻¹ e`` decay geometrically away from their DOF (S is dominated by
4M/h²), so ``z_i`` and ``Z_l`` are stored on windows outside which they are below
round-off: all per-step work apart from the one banded solve and the one sparse
product for ``r_n`` is local.

Generalized-α (Chung & Hulbert 1993, ``rho_inf`` < 1; coefficients from the shared
``generalized_alpha`` module): the same structure with ``S = K + (c_C) C + (c_M) M``
(= S_ga / (1 − αf)) and ``r_n = M x1 + C x2 − (αf/(1−αf)) (K d_n − f_n)``, the switching
loads f entering as ``(1−αf) f_{n+1} + αf f_n``; ``K d_n − f_n`` is taken from the last
step's own equation ``S d_n = r_{n−1} + f_n`` (no product with K; explicitly only on the
first step at a step size).  The state is then (u, v, a) and r_{n−1}; u, a and v are
rows of one (4, n) array, so that the history (x1, x2) and the update (a, v) are one small
matrix product each.

The unknown contact forces ``F_a`` and slack corrections ``φ_s`` solve a small dense
system (the pantograph DOFs are condensed: ``z_head = z_free − g F``, a Schur
complement).  The iteration of the seed paper: predict the slack set and the contact
states from the previous step, solve, re-evaluate, repeat until unchanged
(at most ``max_iterations``, else ``SimulationError`` with the time).
"""
from __future__ import annotations

import math
from bisect import bisect_right
from collections import OrderedDict

import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dpbtrf, dpbtrs
from scipy.sparse.linalg import splu

try:    # the sparse product without scipy's Python dispatch (private; fallback below)
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
except ImportError:  # pragma: no cover - other scipy versions
    def _csr_matvec(n_row, n_col, indptr, indices, data, x, y):
        import scipy.sparse as _sp
        y += _sp.csr_matrix((data, indices, indptr), shape=(n_row, n_col)) @ x

from .errors import SimulationError
from .generalized_alpha import GeneralizedAlpha
from .pantograph import ChainPantograph
from .parameters import CatenaryParameters
from .structure import DOFS_PER_NODE, TH_C, W_C, build_catenary
from .unit_cholesky import solve_in_place, unit_diagonal


_EMPTY = np.zeros(0)
_min = np.minimum.reduce
_EMPTY_INT = np.zeros(0, dtype=np.int64)


def _banded_upper(a, kd):
    """LAPACK upper banded storage of the symmetric sparse matrix a."""
    coo = a.tocoo()
    keep = coo.col >= coo.row
    ab = np.zeros((kd + 1, a.shape[0]))
    ab[kd + coo.row[keep] - coo.col[keep], coo.col[keep]] = coo.data[keep]
    return ab


class _Window:
    """S^-1 n of one contact-wire element on its window [lo, hi) (``element_columns``)."""

    __slots__ = ("lo", "hi", "vals", "d0", "d1", "idx", "lidx", "keep", "dml", "dcl")

    def __init__(self, lo, hi, vals, d0, d1, idx, lidx, keep, dml, dcl):
        self.lo, self.hi = lo, hi        # free-DOF window
        self.vals = vals                 # (hi - lo, 4): S^-1 e_d for d = w1, th1, w2, th2
        self.d0, self.d1 = d0, d1        # droppers whose contact-wire end is in the window
        self.idx = idx                   # free DOFs of the element (fixed ones dropped)
        self.lidx = lidx                 # the same, local to the window
        self.keep = keep                 # None, or which of the 4 DOFs are free
        self.dml, self.dcl = dml, dcl    # local messenger/contact DOFs of those droppers


class _StepOperators:
    """Everything that depends on the step size h (built once per h)."""

    def __init__(self, model, h):
        cat = model.catenary
        self.h = h
        ga = model.ga
        if ga.is_average_acceleration:
            self.c0, self.c1, self.c2 = 4.0 / h ** 2, 4.0 / h, 2.0 / h
        else:       # generalized-alpha: S / ck = K + (cc/ck) C + (cm/ck) M
            cm, cc, ck = ga.effective_coefficients(h)
            self.c0, self.c1, self.c2 = cm / ck, 0.0, cc / ck
            self.cf = cf = ga.alpha_f / ck     # weight of the old load and of -K d_n
            am, af, b, g = ga.alpha_m, ga.alpha_f, ga.beta, ga.gamma
            # history (GeneralizedAlpha.history / ck) as x1 = M-part, x2 = C-part:
            # x1 = c0 (u + h v) + ka a,  x2 = c2 u - kv v - kb a
            self.ga_ka = ((1.0 - am) * (0.5 / b - 1.0) - am) / ck
            self.ga_kv = ((1.0 - af) * (1.0 - g / b) + af) / ck
            self.ga_kb = (1.0 - af) * h * (1.0 - 0.5 * g / b) / ck
            # with the last step's equation S d_n = r_{n-1} + f_n, the term
            # -cf (K d_n - f_n) = cf (c2 C + c0 M) d_n - cf r_{n-1}: no product with K
            self.ga_x1u, self.ga_x2u = (1.0 + cf) * self.c0, (1.0 + cf) * self.c2
            # Newmark's relations (GeneralizedAlpha.update)
            self.ga_ib, self.ga_aa = 1.0 / (b * h * h), -(0.5 / b - 1.0)
            self.ga_v1, self.ga_v2 = h * (1.0 - g), h * g
            self.K = cat.K.tocsr()
            # the same as (2, 3) and (2, 4) matrices on the stacked state rows
            # [u_{n+1},] u_n, a_n, v_n: one matrix product each (model._substep)
            self.ga_history = np.array([[self.ga_x1u, self.ga_ka, self.c0 * h],
                                        [self.ga_x2u, -self.ga_kb, -self.ga_kv]])
            self.ga_history_first = np.array([[self.c0, self.ga_ka, self.c0 * h],
                                              [self.c2, -self.ga_kb, -self.ga_kv]])
            ib, aa, v1, v2 = self.ga_ib, self.ga_aa, self.ga_v1, self.ga_v2
            self.ga_update = np.array([[ib, -ib, aa, -ib * h],
                                       [v2 * ib, -v2 * ib, v1 + v2 * aa, 1.0 - v2 * ib * h]])
            # the pantographs' GeneralizedAlpha.history and .update coefficients (floats)
            self.pan_history = ((1.0 - am) / (b * h * h), (1.0 - am) * (0.5 / b - 1.0) - am,
                                (1.0 - af) * g / (b * h), (1.0 - af) * (1.0 - g / b) + af,
                                (1.0 - af) * h * (1.0 - 0.5 * g / b))
            self.pan_update = (b * h * h, 0.5 / b - 1.0, 1.0 - g, g)
        s = (cat.K + self.c2 * cat.C + self.c0 * cat.M).tocsr()
        coo = s.tocoo()
        kd = int(np.max(np.abs(coo.row - coo.col)))
        self.ab = _banded_upper(s, kd)
        chol, info = dpbtrf(self.ab, lower=0)
        if info != 0:
            raise SimulationError(f"effective Newmark matrix not positive definite (info {info})"
                                  f" for step size h = {h} s")
        self.chol = chol
        self.kd = kd
        # the per-step solve: S = U1^T D^2 U1, two unit-diagonal sweeps (unit_cholesky)
        self.unit, self.inv_d2 = unit_diagonal(chol)
        self.MC = sp.hstack([cat.M, cat.C]).tocsr()      # r = [M C] [x1; x2] (+ ...)
        self.MC.sort_indices()
        self.MC_ncols = self.MC.shape[1]
        self.MC_indptr, self.MC_indices, self.MC_data = (self.MC.indptr, self.MC.indices,
                                                          self.MC.data)
        n = cat.n_free
        nd = len(cat.dropper_c)
        b = np.zeros((n, nd))
        b[cat.dropper_m, np.arange(nd)] += 1.0
        b[cat.dropper_c, np.arange(nd)] -= 1.0
        z, info = dpbtrs(chol, b, lower=0)
        self.BtZ = z[cat.dropper_m] - z[cat.dropper_c]   # b_l^T S^-1 b_m (nd, nd)
        # S^-1 b_l decays like exp(-2|x|/(c h)): keep each column on the window where it
        # exceeds 1e-17 of its peak (the rest is below round-off of any sum it enters)
        self.Zwin = []
        for l in range(nd):
            col = z[:, l]
            big = np.flatnonzero(np.abs(col) > 1e-17 * np.abs(col).max())
            lo, hi = int(big[0]), int(big[-1]) + 1
            self.Zwin.append((lo, hi, col[lo:hi].copy()))
        self.slack_blocks = OrderedDict()                # slack set -> (Qinv, BtZ[:, s])
        self._last_slack = (None, None)                  # (index array, its block)
        self.columns = OrderedDict()                     # element -> window columns
        self.windows = None                              # element -> (lo, hi)
        self.pan = []
        self.pan_ga = []
        for pan in model.pantographs:
            pinv = np.linalg.inv(pan.K + self.c2 * pan.C + self.c0 * pan.M)
            # p_free = PM x1 + PC x2 + pb (k_b z_b + c_b v_b); head column for the force
            self.pan.append(((pinv @ pan.M).tolist(), (pinv @ pan.C).tolist(),
                             pinv[:, -1].tolist(), pinv[:, 0].tolist(), float(pinv[0, 0]),
                             float(pan.stiffnesses[-1]), float(pan.dampings[-1]),
                             (pinv @ pan.K).tolist()))
            if not ga.is_average_acceleration:
                # generalized-alpha: the free response p = PM p_m/ck + PC p_c/ck - cf PK z
                # (+ the loads) with GeneralizedAlpha.history's (p_m, p_c) written out:
                # p = Az z + Av v + Aa a + ...
                m1, m2, c1, c2, c3 = self.pan_history
                pm, pc = pinv @ pan.M / ck, pinv @ pan.C / ck
                self.pan_ga.append(((m1 * pm + c1 * pc - self.cf * (pinv @ pan.K)).tolist(),
                                    (m1 * h * pm - c2 * pc).tolist(),
                                    (m2 * pm - c3 * pc).tolist()))

    def solve(self, r):
        """S^-1 r (a new array)."""
        return self.solve_in_place(np.array(r, dtype=float))

    def solve_in_place(self, r):
        """S^-1 r written into r (contiguous float64, 1-D); returns r."""
        return solve_in_place(self.kd, self.unit, self.inv_d2, r)

    def slack_block(self, sl, kr1):
        """(Q^-1, BtZ[:, sl]) with Q = BtZ[sl, sl] - I/((1-kappa) k_r), cached per set."""
        if sl is self._last_slack[0]:            # the same set as in the last call
            return self._last_slack[1]
        key = sl.tobytes()
        hit = self.slack_blocks.get(key)
        if hit is None:
            q = self.BtZ[np.ix_(sl, sl)] - np.eye(len(sl)) / kr1
            hit = (np.linalg.inv(q), np.ascontiguousarray(self.BtZ[:, sl]))
            self.slack_blocks[key] = hit
            if len(self.slack_blocks) > 256:
                self.slack_blocks.popitem(last=False)
        self._last_slack = (sl, hit)
        return hit

    def add_slack_corrections(self, u, sl, phi):
        """u += sum_l Z_l phi_l (windows of the dropper columns)."""
        for l, f in zip(sl.tolist(), phi.tolist()):
            lo, hi, col = self.Zwin[l]
            u[lo:hi] += f * col

    def element_columns(self, model, e):
        """S^-1 n for the 4 contact-wire DOFs of element e, as a local window.

        The columns of S^-1 decay geometrically away from the load: with the
        consistent mass dominating S (4M/h^2) the decay per element tends to
        2 - sqrt(3) = 0.268 (the inverse of a tridiagonal [1 4 1]), and over a length
        ~ c h/2 in the continuum limit.  The window [lo, hi) spans 32 elements plus
        25 c h on each side (0.268^32 < 1e-18); values outside are zero: the
        truncation is below round-off.  The columns are the two triangular solves
        with the window's part of the global Cholesky factor U (``S = U^T U``): the
        forward solve ``U^T y = e_d`` is exact on the window (y vanishes before d),
        the backward one drops only the tail of y beyond hi.

        Returns a ``_Window`` (the last 16 are cached)."""
        hit = self.columns.get(e)
        if hit is not None:
            return hit
        cat = model.catenary
        if self.windows is None:                     # all element windows, vectorised
            xs = cat.x
            ne = len(xs) - 1
            el = np.arange(ne)
            reach = 25.0 * model.max_wave_speed * self.h
            n0 = np.maximum(0, np.minimum(np.searchsorted(xs, xs[:-1] - reach), el) - 32)
            n1 = np.minimum(len(xs), np.maximum(np.searchsorted(xs, xs[1:] + reach,
                                                                side="right"), el + 2) + 32)
            # free DOFs are numbered in the order of the full ones: the window's first
            # free index = number of free DOFs before full DOF 3 n0, etc.
            lo = np.searchsorted(cat.free, DOFS_PER_NODE * n0)
            hi = np.searchsorted(cat.free, DOFS_PER_NODE * n1)
            full = (DOFS_PER_NODE * np.stack([el, el, el + 1, el + 1], axis=1)
                    + np.array([W_C, TH_C, W_C, TH_C]))
            self.windows = list(zip(lo.tolist(), hi.tolist(),
                                    np.searchsorted(cat.dropper_c, lo).tolist(),
                                    np.searchsorted(cat.dropper_c, hi).tolist(),
                                    cat.full_to_free[full]))
        lo, hi, d0, d1, idx = self.windows[e]
        keep = idx >= 0
        rhs = np.zeros((hi - lo, 4), order="F")
        rhs[idx[keep] - lo, np.flatnonzero(keep)] = 1.0
        vals, info = dpbtrs(self.chol[:, lo:hi], rhs, lower=0, overwrite_b=1)
        entry = _Window(lo, hi, np.ascontiguousarray(vals), d0, d1, idx[keep], idx[keep] - lo,
                        None if keep.all() else keep,
                        cat.dropper_m[d0:d1] - lo, cat.dropper_c[d0:d1] - lo)
        self.columns[e] = entry
        if len(self.columns) > 16:
            self.columns.popitem(last=False)
        return entry


def _float_list_property(attribute: str):
    """A property stored as nested float lists in ``attribute`` and read/written as an
    array (the pantograph chains' state: Python arithmetic on floats beats numpy calls)."""
    def get(self):
        return np.array(getattr(self, attribute))

    def put(self, value):
        setattr(self, attribute, np.asarray(value, float).tolist())

    return property(get, put)


class CatenaryPantographModel:
    """The catenary–pantograph physics object (see the module docstring).

    Inputs (attributes, set before ``step``): ``pan_base_z[i]`` (m), ``pan_base_vz[i]``
    (m/s) of pantograph i = 0, 1 — taken as the values at the *end* of the step
    (a forward-coupled master that steps the vehicle first provides exactly that);
    with substeps they are interpolated linearly from the previous step's values.

    Integrator state: displacements ``u`` plus the Newmark history vectors
    ``x1 = 4/h² u + 4/h u' + u''`` and ``x2 = 2/h u + u'`` of the last step size
    ``h_state`` (so that ``r_n = M x1 + C x2`` and the update is
    ``x1 ← 16/h² u_{n+1} − 4/h x2 − x1``, ``x2 ← 4/h u_{n+1} − x2``); velocities and
    accelerations are derived from them (``velocity()``, ``acceleration()``).
    """

    def __init__(self, params: CatenaryParameters):
        self.params = params.validate()
        p = self.params
        self.catenary = build_catenary(p)
        cat = self.catenary
        masses, stiffnesses, dampings = p.pantograph_chain()
        self.pantographs = [ChainPantograph(masses, stiffnesses, dampings,
                                            p.static_uplift_force)
                            for _ in range(p.n_pantographs)]
        self.n_pan = p.n_pantographs
        self.ga = GeneralizedAlpha.from_rho_inf(p.rho_inf)
        self._newmark = self.ga.is_average_acceleration
        self.start_x = np.array([p.pan1_start_x - i * p.pantograph_spacing
                                 for i in range(self.n_pan)])
        self.kappa = p.dropper_compression_ratio
        self.delta0 = cat.dropper_tension / p.dropper_stiffness
        self.f0 = p.static_uplift_force
        self.kc = p.contact_stiffness
        # monitoring
        # monitored support: the support nearest monitor_x (paper's Fig. 6a by default)
        self.monitor_node = int(cat.support_nodes[np.argmin(np.abs(cat.support_x
                                                                   - p.monitor_position))])
        self.monitor_support_x = float(cat.x[self.monitor_node])
        self.analysis_section = tuple(float(v) for v in p.analysis_section)
        self.monitor_dof = int(cat.contact_dof(self.monitor_node))
        a0, a1 = p.analysis_section
        sup = cat.support_nodes[(cat.support_x >= a0 - 1e-9) & (cat.support_x <= a1 + 1e-9)]
        dofs = np.array([cat.contact_dof(s) for s in sup], dtype=np.int64)
        self.analysis_support_dofs = dofs[dofs >= 0]
        # results free of end effects until pantograph 1 reaches the end of the analysed
        # spans (at least one span before the right anchor); a start beyond: the wire end
        end_x = p.end_x if self.start_x[0] < p.end_x else float(cat.x[-1])
        self.end_x = float(end_x)
        self.end_time = float((end_x - self.start_x[0]) / p.speed)
        self.contact_wave_speed = p.contact_wave_speed
        self.max_wave_speed = max(p.contact_wave_speed, p.messenger_wave_speed)
        self._support_dofs = np.array([cat.contact_dof(s) for s in cat.support_nodes])
        self._n_free = cat.n_free
        self._dropper_m, self._dropper_c = cat.dropper_m, cat.dropper_c
        self._x_list = cat.x.tolist()
        self._zs = cat.contact_height.tolist()         # static profile (contact gap)
        self._ts = cat.contact_slope.tolist()
        self._start_x_list = self.start_x.tolist()
        self._speed = float(p.speed)
        self._substeps = int(p.substeps)
        self._max_iterations = int(p.max_iterations)
        self._with_slack = self.kappa < 1.0
        self._kr1 = (1.0 - self.kappa) * p.dropper_stiffness
        self._last_element = len(cat.x) - 2
        self._analysis_support_list = self.analysis_support_dofs.tolist()
        self._operators = OrderedDict()
        self.pan_base_z = np.zeros(self.n_pan)
        self.pan_base_vz = np.zeros(self.n_pan)
        self._mass_lu = None
        self._ga_state = self._ga_u = self._ga_X = None   # generalized-alpha state buffer
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self):
        """Static contact equilibrium at t = 0 (a settled start): the pantographs press
        the form-found wire with their static uplift force; the wire's static deflection
        under the contact forces, the droppers that this makes slack and the pantographs'
        static positions are solved together (``static_contact_state``); velocities and
        accelerations are zero."""
        cat = self.catenary
        n = cat.n_free
        self.t = 0.0
        u, pan_z, force, slack = self.static_contact_state()
        self.u = u
        self.contact_force = force
        npd = self.pantographs[0].n
        self.h_state = 0.0                    # 0: X holds [a; v] (no step taken yet)
        self.X = np.zeros(2 * n)              # static: a = v = 0
        self.pan_z = pan_z
        self.pan_x1 = np.zeros((self.n_pan, npd))
        self.pan_x2 = np.zeros((self.n_pan, npd))
        self.slack = slack
        self.slack_idx = np.flatnonzero(slack)
        # generalized-alpha: the switching loads of the last step (contact forces and slack
        # corrections on the wire; contact and base forces on the pantographs)
        self.f_old = self._switching_load(
            [cat.contact_vector(x)[:2] for x in self.start_x], force, self.slack_idx,
            self._kr1 * (self.delta0[self.slack_idx] + u[cat.dropper_m[self.slack_idx]]
                         - u[cat.dropper_c[self.slack_idx]]))
        self.r_prev = np.zeros(n)             # generalized-alpha: the last step's r ...
        self.r_prev_h = 0.0                   # ... and its h (0: none yet)
        g_old = np.zeros((self.n_pan, npd))
        for i, pan in enumerate(self.pantographs):
            g_old[i, 0] = self.f0 - force[i]
            g_old[i, -1] = pan.stiffnesses[-1] * float(self.pan_base_z[i])
        self.pan_g_old = g_old
        self.contact_active = np.ones(self.n_pan, dtype=bool)
        self.base_prev_z = self.pan_base_z.copy()
        self.base_prev_vz = self.pan_base_vz.copy()
        self.max_support_uplift = 0.0
        self.steps = 0
        self.iterations_last = 0
        self.iterations_max = 0
        self.iterations_total = 0
        self._publish()

    def static_contact_state(self):
        """(u, pantograph z, contact forces, slack set) of the static equilibrium with the
        pantographs at their start positions and base offsets ``pan_base_z``.

        Unknowns: the wire displacements u (from the form-found state) and the pantograph
        coordinates z_i; contact i in contact with F_i = F0 + k_c (z_i0 - s(x_i) - n_i^T u)
        (compressive positive, up on the wire), slack droppers (total stretch
        delta0 + b^T u < 0) carry kappa k_r of their stretch:

            (K - (1-kappa) k_r B_s B_s^T + k_c sum n_i n_i^T) u - k_c sum n_i z_i0
                = (1-kappa) k_r B_s delta0_s + sum n_i (F0 - k_c s_i)
            (K_p + k_c e0 e0^T) z_i - k_c e0 n_i^T u = k_c s_i e0 + k_b z_b,i e_last

        one sparse solve per trial slack set, repeated until the set is unchanged."""
        cat = self.catenary
        n = cat.n_free
        npd = self.pantographs[0].n
        kc, f0, kr1 = self.kc, self.f0, self._kr1
        nd = len(self.delta0)
        rows, cols, vals = [], [], []
        rhs = np.zeros(n + self.n_pan * npd)
        for i in range(self.n_pan):
            pan = self.pantographs[i]
            idx, w, _ = cat.contact_vector(self.start_x[i])
            s0 = cat.static_contact_height(self.start_x[i])
            off = n + i * npd
            kp = pan.K.copy()
            kp[0, 0] += kc
            r, c = np.nonzero(np.ones((npd, npd)))
            rows += [off + r, idx.repeat(len(idx)), np.full(len(idx), off), idx]
            cols += [off + c, np.tile(idx, len(idx)), idx, np.full(len(idx), off)]
            vals += [kp[r, c], kc * np.outer(w, w).ravel(), -kc * w, -kc * w]
            rhs[idx] += (f0 - kc * s0) * w
            rhs[off] += kc * s0
            rhs[off + npd - 1] += pan.stiffnesses[-1] * float(self.pan_base_z[i])
        n_all = len(rhs)
        coupled = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                        np.concatenate(cols))),
                                shape=(n_all, n_all))
        kw = sp.block_diag((cat.K, sp.csr_matrix((n_all - n, n_all - n))))
        base = (kw + coupled).tocsc()
        dm, dc = cat.dropper_m, cat.dropper_c
        slack = np.zeros(nd, dtype=bool)
        for _ in range(max(50, self._max_iterations)):
            sl = np.flatnonzero(slack)
            a = base
            r = rhs.copy()
            if len(sl) and self._with_slack:
                bm = sp.coo_matrix((np.concatenate([np.ones(len(sl)), -np.ones(len(sl))]),
                                    (np.concatenate([dm[sl], dc[sl]]),
                                     np.concatenate([np.arange(len(sl))] * 2))),
                                   shape=(n_all, len(sl))).tocsc()
                a = (base - kr1 * (bm @ bm.T)).tocsc()
                r += kr1 * (bm @ self.delta0[sl])
            sol = splu(a).solve(r)
            u = sol[:n]
            new = (self.delta0 + u[dm] - u[dc] < 0.0) if self._with_slack else slack
            if np.array_equal(new, slack):
                break
            slack = new
        else:
            raise SimulationError("the static contact equilibrium at t = 0 did not settle "
                                  f"({int(slack.sum())} slack droppers)")
        pan_z = sol[n:].reshape(self.n_pan, npd)
        force = np.empty(self.n_pan)
        for i in range(self.n_pan):
            idx, w, _ = cat.contact_vector(self.start_x[i])
            s0 = cat.static_contact_height(self.start_x[i])
            force[i] = f0 + kc * (pan_z[i, 0] - s0 - w @ u[idx])
        if np.any(force <= 0.0):
            raise SimulationError(f"no static contact at t = 0: contact forces {force} N")
        return u, pan_z, force, slack

    def _switching_load(self, contacts, force, sl, phi):
        """Wire load of the contact forces (contacts: (free DOFs, weights) per pantograph)
        and of the slack corrections phi of droppers sl (dense, free DOFs)."""
        f = np.zeros(self.catenary.n_free)
        for (idx, w), fi in zip(contacts, force):
            f[idx] += fi * w
        if len(sl):                      # distinct droppers: distinct DOFs
            f[self._dropper_m[sl]] += phi
            f[self._dropper_c[sl]] -= phi
        return f

    _STATE_KEYS = ("t", "u", "X", "h_state", "pan_z", "pan_x1", "pan_x2", "slack", "f_old",
                   "pan_g_old", "r_prev", "r_prev_h",
                   "contact_active", "contact_force", "base_prev_z", "base_prev_vz",
                   "pan_base_z", "pan_base_vz", "max_support_uplift", "steps",
                   "iterations_last", "iterations_max", "iterations_total")

    def get_state(self):
        """Flat dict of copies: everything needed for a bit-identical continuation."""
        out = {}
        for key in self._STATE_KEYS:
            value = getattr(self, key)
            out[key] = value.copy() if isinstance(value, np.ndarray) else value
        return out

    def set_state(self, state):
        """Restore a ``get_state`` dict (derived caches are rebuilt lazily)."""
        for key in self._STATE_KEYS:
            value = state[key]
            current = getattr(self, key)
            if isinstance(current, np.ndarray):
                arr = np.array(value, dtype=current.dtype, copy=True).reshape(current.shape)
                setattr(self, key, arr)
            elif isinstance(current, bool):
                setattr(self, key, bool(value))
            elif isinstance(current, int):
                setattr(self, key, int(value))
            else:
                setattr(self, key, float(value))
        self.slack_idx = np.flatnonzero(self.slack)
        self._publish()

    # pantograph state: plain float lists (the chains are tiny: Python arithmetic is
    # faster than numpy calls); exposed as (n_pan, n_dof) arrays
    pan_z = _float_list_property("_pz")
    pan_x1 = _float_list_property("_px1")
    pan_x2 = _float_list_property("_px2")
    pan_g_old = _float_list_property("_pg")

    # generalized-alpha: the last step's switching loads, kept as their pieces (contact
    # forces and slack corrections) and made a dense vector only when read (the first
    # step at a new step size, get_state)
    @property
    def f_old(self):
        if self._f_old is None:
            self._f_old = self._switching_load(*self._f_old_parts)
        return self._f_old

    @f_old.setter
    def f_old(self, value):
        self._f_old = value
        self._f_old_parts = None

    @property
    def x1(self):
        return self.X[:self._n_free]

    @property
    def x2(self):
        return self.X[self._n_free:]

    def _velocity_acceleration(self, u, x1, x2, h):
        if h == 0.0:
            return x2, x1
        v = x2 - (2.0 / h) * u
        return v, x1 - (4.0 / h ** 2) * u - (4.0 / h) * v

    def velocity(self):
        """Catenary velocities (free DOFs, m/s)."""
        return self._velocity_acceleration(self.u, self.x1, self.x2, self.h_state)[0]

    def acceleration(self):
        """Catenary accelerations (free DOFs, m/s²)."""
        return self._velocity_acceleration(self.u, self.x1, self.x2, self.h_state)[1]

    def _rebase(self, h):
        """Convert the Newmark history vectors to the step size h."""
        c0, c1, c2 = 4.0 / h ** 2, 4.0 / h, 2.0 / h
        v, a = self._velocity_acceleration(self.u, self.x1, self.x2, self.h_state)
        self.X = np.concatenate((c0 * self.u + c1 * v + a, c2 * self.u + v))
        pz, px1, px2 = self.pan_z, self.pan_x1, self.pan_x2
        for i in range(self.n_pan):
            pv, pa = self._velocity_acceleration(pz[i], px1[i], px2[i], self.h_state)
            px1[i] = c0 * pz[i] + c1 * pv + pa
            px2[i] = c2 * pz[i] + pv
        self.pan_x1, self.pan_x2 = px1, px2
        self.h_state = h

    # ------------------------------------------------------------------ outputs
    def contact_x(self, i=0, t=None):
        return float(self.start_x[i] + self.params.speed * (self.t if t is None else t))

    @property
    def head_z(self):
        return np.array([z[0] for z in self._pz])

    @property
    def frame_z(self):
        return np.array([z[-1] for z in self._pz])

    @property
    def contact_lost(self):
        return ~self.contact_active

    @property
    def n_slack_droppers(self):
        """Droppers whose total force is compressive (with kappa = 1 they stay linear)."""
        if self.kappa >= 1.0:
            return int(np.count_nonzero(self.delta0 + self.dropper_elongation() < 0))
        return len(self.slack_idx)

    @property
    def monitor_uplift(self):
        return float(self.u[self.monitor_dof]) if self.monitor_dof >= 0 else 0.0

    def dropper_elongation(self):
        cat = self.catenary
        return self.u[cat.dropper_m] - self.u[cat.dropper_c]

    def dropper_force(self):
        """Total dropper forces (N, tension positive)."""
        kr = self.params.dropper_stiffness
        stretch = self.delta0 + self.dropper_elongation()
        return np.where(stretch >= 0, kr * stretch, self.kappa * kr * stretch)

    def contact_wire_displacement(self, x):
        """Contact-wire displacement (m, +up) at positions x (shape functions)."""
        cat = self.catenary
        out = []
        for xi in np.atleast_1d(x):
            idx, w, _ = cat.contact_vector(float(xi))
            out.append(float(w @ self.u[idx]))
        return np.array(out)

    def support_uplift(self):
        """Contact-wire displacement at every support (m)."""
        dofs = self._support_dofs
        return np.where(dofs >= 0, self.u[np.maximum(dofs, 0)], 0.0)

    # ------------------------------------------------------------------ stepping
    def operators(self, h):
        key = float(h)
        ops = self._operators.get(key)
        if ops is None:
            ops = _StepOperators(self, key)
            self._operators[key] = ops
            if len(self._operators) > 4:
                self._operators.popitem(last=False)
        return ops

    #: a step size within this relative distance of one already used is that one: a C
    #: host passes (k+1)h - kh, which wobbles by round-off; its operators are reused
    STEP_REUSE_TOLERANCE = 1e-9

    def _known_step(self, hs):
        """hs, or the step size already used/factorised that it equals within
        STEP_REUSE_TOLERANCE (relative)."""
        tol = self.STEP_REUSE_TOLERANCE
        last = self.h_state
        if last > 0.0 and abs(hs - last) <= tol * last:
            return last
        for key in self._operators:
            if abs(hs - key) <= tol * key:
                return key
        return hs

    def step(self, t, h):
        """Advance from t to t + h (``substeps`` integration steps)."""
        if not h > 0 or not math.isfinite(h):
            raise SimulationError(f"step size h = {h} s at t = {t} s must be > 0")
        ns = self._substeps
        hs = h / ns
        if hs != self.h_state and (self._newmark or hs not in self._operators):
            hs = self._known_step(hs)
        z_end = self.pan_base_z.copy()
        vz_end = self.pan_base_vz.copy()
        zl, vl = z_end.tolist(), vz_end.tolist()
        if not math.isfinite(sum(zl) + sum(vl)):
            raise SimulationError(f"non-finite pantograph base input at t = {t:.6f} s: "
                                  f"z = {z_end}, vz = {vz_end}")
        ops = self._operators.get(hs) or self.operators(hs)
        if self.h_state != hs and self._newmark:
            self._rebase(hs)       # (generalized-alpha keeps [a; v]: nothing to convert)
        if ns == 1:
            self._substep(ops, t, zl, vl)
        else:
            z0, vz0 = self.base_prev_z.tolist(), self.base_prev_vz.tolist()
            for k in range(ns):
                s = (k + 1) / ns
                self._substep(ops, t + k * hs, [a + s * (b - a) for a, b in zip(z0, zl)],
                              [a + s * (b - a) for a, b in zip(vz0, vl)])
        self.t = t + h
        self.base_prev_z = z_end
        self.base_prev_vz = vz_end
        self._publish()

    def _publish(self):
        """Plain-float copies of the outputs for cheap FMI getters; per-pantograph lists
        are padded to two entries (0 / False for an absent pantograph 2)."""
        pz = self._pz
        x = self._speed * self.t
        if self.n_pan == 1:
            self.out_force = [self.contact_force.item(0), 0.0]
            self.out_head_z = [pz[0][0], 0.0]
            self.out_frame_z = [pz[0][-1], 0.0]
            self.out_lost = [not self.contact_active.item(0), False]
            self.out_x = [self._start_x_list[0] + x, 0.0]
        else:
            self.out_force = self.contact_force.tolist()
            self.out_head_z = [z[0] for z in pz]
            self.out_frame_z = [z[-1] for z in pz]
            self.out_lost = [not a for a in self.contact_active.tolist()]
            self.out_x = [x0 + x for x0 in self._start_x_list]
        self.out_monitor = self.u.item(self.monitor_dof) if self.monitor_dof >= 0 else 0.0

    def _substep(self, ops, t0, base_z, base_vz):
        """One Newmark step from t0 (base_z, base_vz: lists, values at its end)."""
        t1 = t0 + ops.h
        c1, c2 = ops.c1, ops.c2
        X = self.X
        n = self._n_free
        if self._newmark:
            r = np.zeros(n)
            _csr_matvec(n, ops.MC_ncols, ops.MC_indptr, ops.MC_indices, ops.MC_data, X, r)
        else:
            # the state rows [., u_n, a_n, v_n] of one (4, n) array (u and X are views of
            # rows 1 and 2-3); row 0 takes r and then, solved in place, u_{n+1}
            h, cf = ops.h, ops.cf
            W = self._ga_state
            if W is None or self.u is not self._ga_u or self.X is not self._ga_X:
                W = np.empty((4, n))             # u or X were replaced (reset, set_state)
                W[1] = self.u
                W[2:] = self.X.reshape(2, n)
            r = W[0]
            fast = self.r_prev_h == h            # the last step's equation holds at this h
            X2 = np.empty((2, n))                # history x1 (M part), x2 (C part)
            np.matmul(ops.ga_history if fast else ops.ga_history_first, W[1:], out=X2)
            if fast:
                np.multiply(self.r_prev, -cf, out=r)
            else:                                # first step at this h: K d_n explicitly
                r[:] = 0.0
            _csr_matvec(n, ops.MC_ncols, ops.MC_indptr, ops.MC_indices, ops.MC_data,
                        X2.reshape(2 * n), r)
            if not fast:
                r -= cf * (ops.K @ W[1])
                r += cf * self.f_old
            self.r_prev = r.copy()
            self.r_prev_h = h
        y0 = ops.solve_in_place(r)
        by0 = y0.take(self._dropper_m)           # dropper elongations without the contact
        by0 -= y0.take(self._dropper_c)          # forces and slack corrections
        npan = self.n_pan
        f0, kc = self.f0, self.kc
        xs = self._x_list
        zs, ts = self._zs, self._ts
        geo = []
        for i in range(npan):
            xc = self._start_x_list[i] + self._speed * t1
            if not xs[0] <= xc <= xs[-1]:
                # start + v (t0 + h) may pass the wire's end by rounding on the last step
                # the master takes to end_time: within 1 nm it is the end
                if xs[0] - 1e-9 <= xc <= xs[-1] + 1e-9:
                    xc = min(max(xc, xs[0]), xs[-1])
                else:
                    raise SimulationError(f"pantograph {i + 1} contact point x = {xc:.3f} m "
                                          f"left the wire [{xs[0]:.1f}, {xs[-1]:.1f}] m at "
                                          f"t = {t1:.6f} s")
            e = min(bisect_right(xs, xc) - 1, self._last_element)
            xe = xs[e]
            length = xs[e + 1] - xe
            xi = (xc - xe) / length
            xi2 = xi * xi
            xi3 = xi2 * xi
            w0 = 1.0 - 3.0 * xi2 + 2.0 * xi3
            w1 = length * (xi - 2.0 * xi2 + xi3)
            w2 = 3.0 * xi2 - 2.0 * xi3
            w3 = length * (xi3 - xi2)
            win = ops.columns.get(e) or ops.element_columns(self, e)
            w = np.array((w0, w1, w2, w3))
            wk = w if win.keep is None else w[win.keep]
            ny0 = wk.dot(y0.take(win.idx)) + (zs[e] * w0 + ts[e] * w1 + zs[e + 1] * w2
                                           + ts[e + 1] * w3)
            pm, pc, pb, ph, g, kb, cbase, pk = ops.pan[i]
            x1p, x2p = self._px1[i], self._px2[i]
            fb = kb * base_z[i] + cbase * base_vz[i]
            if not self._newmark:
                # the free response from (z, v, a) (pan_x2, pan_x1 hold v, a; see pan_ga)
                az, av, aa = ops.pan_ga[i]
                zo = self._pz[i]
                g_old = self._pg[i]
                load0 = cf * g_old[0]
                load1 = cf * g_old[-1] + fb
                if len(zo) == 2:
                    z0, z1 = zo
                    v0, v1 = x2p
                    a0, a1 = x1p
                    pf = [az[0][0] * z0 + az[0][1] * z1 + (av[0][0] * v0 + av[0][1] * v1)
                          + (aa[0][0] * a0 + aa[0][1] * a1) + ph[0] * load0 + pb[0] * load1,
                          az[1][0] * z0 + az[1][1] * z1 + (av[1][0] * v0 + av[1][1] * v1)
                          + (aa[1][0] * a0 + aa[1][1] * a1) + ph[1] * load0 + pb[1] * load1]
                else:
                    if len(zo) == 1:             # head = frame: one load
                        load0, load1 = load1, 0.0
                    pf = [sum(a * b for a, b in zip(az[j], zo))
                          + sum(a * b for a, b in zip(av[j], x2p))
                          + sum(a * b for a, b in zip(aa[j], x1p))
                          + ph[j] * load0 + pb[j] * load1 for j in range(len(zo))]
            elif len(x1p) == 2:
                a, b = x1p
                c, d = x2p
                pf = [pm[0][0] * a + pm[0][1] * b + (pc[0][0] * c + pc[0][1] * d) + pb[0] * fb,
                      pm[1][0] * a + pm[1][1] * b + (pc[1][0] * c + pc[1][1] * d) + pb[1] * fb]
            else:
                pf = [sum(a * b for a, b in zip(pm[j], x1p))
                      + sum(a * b for a, b in zip(pc[j], x2p)) + pb[j] * fb
                      for j in range(len(x1p))]
            zfree = pf[0] + g * f0
            # per pantograph: window, S^-1 n on it, free weights, n^T y0 + s(x), z_free,
            # right-hand side and diagonal of the contact equation, free pantograph state
            geo.append((win, win.vals.dot(w), wk, ny0, zfree, f0 / kc + zfree - ny0, 1.0 / kc + g,
                        pf))
        res = None
        if npan == 1 and self.contact_active.item(0):
            res = self._single_contact(ops, t1, geo[0], by0)
        if res is not None:
            f, slack, sl, phi, it = res
            force = np.array((f,))
            active = self.contact_active
        else:
            force, active, slack, sl, phi, it = self._general(ops, t1, geo, by0)
        un = y0
        if len(sl):
            ops.add_slack_corrections(un, sl, phi)
        for i in range(npan):
            fi = force.item(i)
            if fi != 0.0:
                win = geo[i][0]
                un[win.lo:win.hi] += geo[i][1] * fi
        if not math.isfinite(np.add.reduce(un)):
            raise SimulationError(f"non-finite catenary state at t = {t1:.6f} s")
        if self._newmark:
            # Newmark update of the history vectors (see class docstring):
            # x2' = 4/h u' - x2, x1' = 4/h x2' - x1   (identities of beta = 1/4, gamma = 1/2)
            Xn = np.empty_like(X)
            xn1, xn2 = Xn[:n], Xn[n:]
            np.multiply(un, 2.0 * c2, out=xn2)
            xn2 -= X[n:]
            np.multiply(xn2, c1, out=xn1)
            xn1 -= X[:n]
            self.u, self.X = un, Xn
        else:
            # generalized-alpha: Newmark's relations give (a, v) at the end of the step,
            # one product with the stacked rows [u_{n+1}, u_n, a_n, v_n]; the switching
            # loads of this step are the old loads of the next one
            Wn = np.empty((4, n))
            np.matmul(ops.ga_update, W, out=Wn[2:])
            Wn[1] = un
            self._ga_state = Wn
            self.u = self._ga_u = Wn[1]
            self.X = self._ga_X = Wn[2:].reshape(2 * n)
            self._f_old = None
            self._f_old_parts = ([(geo[i][0].idx, geo[i][2]) for i in range(npan)],
                                 force.tolist(), sl, phi)
        c22 = 2.0 * c2
        for i in range(npan):
            ph = ops.pan[i][3]
            df = f0 - force.item(i)
            zn = [a + b * df for a, b in zip(geo[i][7], ph)]
            if self._newmark:
                x2p = [c22 * a - b for a, b in zip(zn, self._px2[i])]
                self._px1[i] = [c1 * a - b for a, b in zip(x2p, self._px1[i])]
                self._px2[i] = x2p
            else:       # pan_x1, pan_x2 hold (a, v): GeneralizedAlpha.update
                bh2, ka, g1, g2 = ops.pan_update
                ap = [(d1 - d0 - h * v0) / bh2 - ka * a0
                      for d1, d0, v0, a0 in zip(zn, self._pz[i], self._px2[i], self._px1[i])]
                self._px2[i] = [v0 + h * (g1 * a0 + g2 * a1)
                                for v0, a0, a1 in zip(self._px2[i], self._px1[i], ap)]
                self._px1[i] = ap
                g_old = [0.0] * len(zn)
                g_old[0] = df
                g_old[-1] += ops.pan[i][5] * base_z[i] + ops.pan[i][6] * base_vz[i]
                self._pg[i] = g_old
            self._pz[i] = zn
            if not math.isfinite(sum(zn)):
                raise SimulationError(f"non-finite pantograph state at t = {t1:.6f} s")
        self.contact_force = force
        if active is not self.contact_active:
            self.contact_active = np.array(active, dtype=bool)
        if slack is not self.slack:
            self.slack = np.array(slack, dtype=bool)
            self.slack_idx = np.flatnonzero(self.slack)
        if self._analysis_support_list:
            m = max(map(un.item, self._analysis_support_list))
            if m > self.max_support_uplift:
                self.max_support_uplift = m
        self.steps += 1
        self.iterations_last = it
        self.iterations_total += it
        if it > self.iterations_max:
            self.iterations_max = it

    def _single_contact(self, ops, t1, geo, by0):
        """Fast path of the iteration for one pantograph predicted in contact: the
        slack corrections are condensed onto the contact force with the cached
        Q^-1 of the current slack set.  Returns (force, slack, slack indices, phi,
        iterations), or None if the contact opens (the general path then takes over)."""
        win, z, wk, ny0, zfree, rhs, diag, pf = geo
        a00 = diag + float(wk.dot(z.take(win.lidx)))
        if not self._with_slack:
            f = rhs / a00
            if f <= 0.0:
                return None
            return f, self.slack, _EMPTY_INT, _EMPTY, 1
        delta0 = self.delta0
        slack = self.slack
        sl = self.slack_idx
        d0, d1 = win.d0, win.d1
        bz = z[win.dml] - z[win.dcl]             # b_l^T S^-1 n of the droppers nearby
        if len(sl) == 0:                         # most steps: no slack dropper predicted
            f = rhs / a00
            if f <= 0.0:
                return None
            stretch0 = delta0 + by0              # total stretch without contact force
            if _min(stretch0) >= 0.0 and (d0 == d1 or _min(stretch0[d0:d1] + bz * f) >= 0.0):
                return f, slack, sl, _EMPTY, 1
        kr1 = self._kr1
        bzfull = np.zeros(len(by0))
        bzfull[d0:d1] = bz
        for it in range(1, self._max_iterations + 1):
            if len(sl) == 0:
                f = rhs / a00
                phi = _EMPTY
                delta = by0 + bzfull * f
            else:
                qinv, btz_s = ops.slack_block(sl, kr1)
                bzs = bzfull[sl]
                q = qinv.dot(bzs)                # ndarray.dot: the same BLAS call
                qs = qinv.dot(-(delta0[sl] + by0[sl]))   # as @, less dispatch
                f = (rhs - bzs.dot(qs)) / (a00 - bzs.dot(q))
                phi = qs - q * f
                delta = by0 + bzfull * f + btz_s.dot(phi)
            if f <= 0.0:
                return None
            new = delta0 + delta < 0.0
            if not (new != slack).any():
                return f, slack, sl, phi, it
            slack = new
            sl = np.flatnonzero(new)
        raise SimulationError(
            f"slack-dropper iteration did not settle in {self._max_iterations} "
            f"iterations at t = {t1:.6f} s ({len(sl)} slack droppers)")

    def _general(self, ops, t1, geo, by0):
        """Several pantographs or a predicted loss of contact: ``_iterate`` with the
        contact data in its form."""
        contacts = []
        ny0, zfree, rhs_c, diag_c = (np.empty(self.n_pan) for _ in range(4))
        for i, (win, z, wk, ny, zf, rhs, diag, pf) in enumerate(geo):
            contacts.append((win.lo, win.hi, z, win.idx, wk, win.d0, win.d1,
                             z[win.dml] - z[win.dcl]))
            ny0[i], zfree[i], rhs_c[i], diag_c[i] = ny, zf, rhs, diag
        return self._iterate(ops, t1, contacts, by0, ny0, rhs_c, diag_c, zfree)

    def _iterate(self, ops, t1, contacts, by0, ny0, rhs_c, diag_c, zfree):
        """The recursive–iterative correction (general case): returns the contact
        forces, contact and slack states, slack indices, their corrections φ and the
        iteration count."""
        p = self.params
        npan = self.n_pan
        nd = len(by0)
        f0, kc = self.f0, self.kc
        Bz = np.zeros((npan, nd))                          # n_i^T Z_l = b_l^T z_i
        G = np.zeros((npan, npan))
        for i, (lo, hi, z, idx, w, d0, d1, bz) in enumerate(contacts):
            Bz[i, d0:d1] = bz
        for i in range(npan):
            ii, wi = contacts[i][3], contacts[i][4]
            for j in range(npan):
                lo, hi, z = contacts[j][:3]
                if ii.min() >= lo and ii.max() < hi:
                    G[i, j] = wi @ z[ii - lo]
        with_slack = self.kappa < 1.0
        kr1 = (1.0 - self.kappa) * p.dropper_stiffness
        active = self.contact_active.copy()
        slack = self.slack.copy() if with_slack else np.zeros(nd, dtype=bool)
        delta0 = self.delta0
        BtZ = ops.BtZ
        for it in range(1, p.max_iterations + 1):
            ia = np.flatnonzero(active)
            sl = np.flatnonzero(slack)
            na, nsl = len(ia), len(sl)
            if nsl == 0:
                if na == 1:
                    i0 = ia[0]
                    fa = np.array([rhs_c[i0] / (diag_c[i0] + G[i0, i0])])
                elif na == 0:
                    fa = np.zeros(0)
                else:
                    A = G[np.ix_(ia, ia)] + np.diag(diag_c[ia])
                    fa = np.linalg.solve(A, rhs_c[ia])
                phi = np.zeros(0)
                delta = by0 + Bz[ia].T @ fa
            else:
                A = np.empty((na + nsl, na + nsl))
                A[:na, :na] = G[np.ix_(ia, ia)] + np.diag(diag_c[ia])
                hs = Bz[np.ix_(ia, sl)]
                A[:na, na:] = hs
                A[na:, :na] = hs.T
                A[na:, na:] = BtZ[np.ix_(sl, sl)] - np.eye(nsl) / kr1
                sol = np.linalg.solve(A, np.concatenate((rhs_c[ia], -(delta0[sl] + by0[sl]))))
                fa, phi = sol[:na], sol[na:]
                delta = by0 + Bz[ia].T @ fa + BtZ[:, sl] @ phi
            force = np.zeros(npan)
            force[ia] = fa
            wc = ny0 + G[:, ia] @ fa + (Bz[:, sl] @ phi if nsl else 0.0)
            new_active = np.where(active, force > 0.0, zfree + f0 / kc - wc > 0.0)
            new_slack = (delta0 + delta < 0.0) if with_slack else slack
            if np.array_equal(new_active, active) and np.array_equal(new_slack, slack):
                return force, active, slack, sl, phi, it
            active, slack = new_active, new_slack
        raise SimulationError(
            f"slack-dropper/contact iteration did not settle in {p.max_iterations} "
            f"iterations at t = {t1:.6f} s ({int(np.count_nonzero(slack))} slack droppers)")


def run(params: CatenaryParameters, h=1e-3, t_end=None, record_supports=False):
    """Convenience driver (tests, benchmark): run from 0 to t_end (default: end_time
    minus one step) with the base fixed; returns a dict of time histories."""
    model = CatenaryPantographModel(params)
    if t_end is None:
        t_end = model.end_time - 2 * h
    n = int(math.floor(t_end / h + 1e-9))
    out = {k: np.empty((n + 1, model.n_pan)) for k in ("force", "x", "head_z", "frame_z")}
    out["t"] = h * np.arange(n + 1)
    out["n_slack"] = np.zeros(n + 1, dtype=int)
    out["iterations"] = np.zeros(n + 1, dtype=int)
    sup = np.zeros((n + 1, len(model.catenary.support_x))) if record_supports else None

    def store(k):
        out["force"][k] = model.contact_force
        out["x"][k] = model.start_x + params.speed * model.t
        out["head_z"][k] = model.head_z
        out["frame_z"][k] = model.frame_z
        out["n_slack"][k] = model.n_slack_droppers
        out["iterations"][k] = model.iterations_last
        if sup is not None:
            sup[k] = model.support_uplift()

    store(0)
    for k in range(1, n + 1):
        model.step((k - 1) * h, h)
        store(k)
    out["support_uplift"] = sup
    out["support_x"] = model.catenary.support_x
    out["model"] = model
    return out
