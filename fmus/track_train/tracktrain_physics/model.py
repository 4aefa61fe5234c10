"""Coupled track-train dynamics (the paper's eq. (1)) and a moving-load track.

Unknowns: the track DOFs q (Hermite beam, see ``track``) and the sprung DOFs y of
every car (see ``vehicle``), y measured from the static equilibrium of the cars on
rigid rails.  The wheelsets are in permanent contact, so wheel i at
x_i(t) = x_i0 + v t has the displacement of the rail under it (a constraint that
eliminates them):

    w_i = N_i q,   w_i' = N_i q' + v N_i,x q,   w_i'' = N_i q'' + 2 v N_i,x q' + v^2 N_i,xx q

(N_i = Hermite row at x_i; zero outside (0, L) where the ground is rigid).  With a random
rail irregularity r(x) (``irregularity``) the wheels ride on N_i q + r(x_i): w_i, w_i',
w_i'' gain r, v r', v^2 r'' at x_i, the exact values of the prescribed profile at t_{n+1},
which enter the step below as a constant matrix times (r, v r', v^2 r'') (``BY_r``).  With the
contact force f_i (rail on wheel, + up, compressive positive) and the static wheel
loads Q0_i (gravity enters through them exactly)

    f_i = m_w w_i'' + c_p w_i' + k_p w_i + [C_wy y' + K_wy y]_i + Q0_i

the equations of motion are

    M q'' + C q' + K q + sum_i N_i^T f_i = 0                        (track)
    M_yy y'' + C_yy y' + K_yy y + C_yw w' + K_yw w = 0               (cars)

i.e. eq. (1), B(t) q1'' + C(t) q1' + K(t) q1 = f(t), with time-varying matrices
including the convective terms of the moving wheel masses (the usual moving-mass
formulation, e.g. Yang, Yau & Wu, "Vehicle-Bridge Interaction Dynamics", 2004).  The run
starts from the static equilibrium of the complete system at the start position
(zero velocities and accelerations), so a train on rigid ground stays at rest.

Integration (``rho_inf`` = 1, the paper's method; for rho_inf < 1 see
``_generalized_alpha_step``: the same algebra with the generalized-alpha weights):
Newmark average acceleration (beta = 1/4, gamma = 1/2), all matrices evaluated at t_{n+1}:  q'' = a0 q - P,  q' = a1 q - Q  with a0 = 4/h^2, a1 = 2/h,
P = a0 q_n + (4/h) q'_n + q''_n,  Q = a1 q_n + q'_n (likewise for y).  This gives

    S q + W^T f = M P + C Q,   S = K + a1 C + a0 M   (constant, banded, SPD)
    f = G q + E y - h_w,       G = alpha W + beta W_x + gamma W_xx
    A_y y + (a1 C_yw + K_yw) W q + v C_yw W_x q = r_y

with alpha = a0 m_w + a1 c_p + k_p, beta = v (2 a1 m_w + c_p), gamma = v^2 m_w,
E = a1 C_wy + K_wy, A_y = a0 M_yy + a1 C_yy + K_yy.  It is solved exactly by a
Schur complement on the contact forces: q = S^-1 (M P + C Q) - S^-1 W^T f, with
(S^-1 (M P + C Q)) at the wheels and W_k S^-1 W^T (k = 0, 1, 2 derivatives) taken
from a precomputed band of S^-1 (``banded``), y eliminated with the constant A_y^-1,
a dense system of size 4 n_cars for f, then y, then one banded solve for q.  Per
step the cost is one banded solve and one sparse product over the active part of the
track (linear in its length: from the end of the wake behind the train to the decay
front ahead of it, see ``_trim_behind`` and ``SOLVE_PAD_FACTOR``) plus work that depends
only on the cars.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Dict, Sequence, Tuple

import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dgesv as _dgesv

from .banded import BandedSPD, InverseBand
from .errors import ParameterError, SimulationError
from .generalized_alpha import GeneralizedAlpha
from .parameters import TrackTrainParameters
from .track import _POWERS, KD, TrackFE

_POWERS_F = _POWERS.astype(float)      # the same powers (the exponents are cast anyway)
from .vehicle import TrainModel
from .irregularity import ProfileFileError, profile_for

try:  # the raw CSR kernels avoid ~3 us of scipy.sparse dispatch per call
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
    from scipy.sparse._sparsetools import csr_matvecs as _csr_matvecs
except ImportError:  # pragma: no cover - other scipy layouts
    def _csr_matvec(n_row, n_col, indptr, indices, data, x, y):
        import scipy.sparse as sp
        y += sp.csr_matrix((data, indices, indptr), shape=(n_row, n_col)) @ x

    def _csr_matvecs(n_row, n_col, n_vecs, indptr, indices, data, x, y):
        import scipy.sparse as sp
        a = sp.csr_matrix((data, indices, indptr), shape=(n_row, n_col))
        y += (a @ x.reshape(n_col, n_vecs)).ravel()


class _CarBlocks:
    """A matrix of the small system that couples only the DOFs of one car (the cars are
    uncoupled: every such matrix is block-sparse, its dense size quadratic in n_cars),
    kept dense for one car and as CSR for several; ``dot`` = A @ x (vector or matrix)."""

    def __init__(self, a):
        self.dense = a
        self.shape = a.shape
        csr = sp.csr_matrix(a) if a.shape[0] >= 16 else None
        if csr is not None and csr.nnz > 0.3 * a.size:
            csr = None
        if csr is not None:
            csr.sort_indices()
            self._csr = (a.shape[0], a.shape[1], csr.indptr, csr.indices, csr.data)
        else:
            self._csr = None

    def dot(self, x):
        if self._csr is None:
            return self.dense.dot(x)
        n_row, n_col, indptr, indices, data = self._csr
        if x.ndim == 1:
            y = np.zeros(n_row)
            _csr_matvec(n_row, n_col, indptr, indices, data, x, y)
            return y
        y = np.zeros((n_row, x.shape[1]))
        _csr_matvecs(n_row, n_col, x.shape[1], indptr, indices, data,
                     np.ascontiguousarray(x).reshape(-1), y.reshape(-1))
        return y


# ---------------------------------------------------------------------- track set-up
def build_track(p: TrackTrainParameters) -> TrackFE:
    """The FE track of the parameters (piecewise-linear k and c, clamped ends)."""
    xs, lt = p.step_position, p.transition_length

    def ramp(v1, v2):
        def value(x):
            x = np.asarray(x, dtype=float)
            if lt > 0.0:
                s = np.clip((x - xs) / lt, 0.0, 1.0)
            else:
                s = (x >= xs).astype(float)
            return v1 + (v2 - v1) * s
        return value

    breakpoints = [xs] + ([xs + lt] if lt > 0.0 else [])
    return TrackFE(p.track_length, p.element_length, p.rail_bending_stiffness,
                   p.rail_mass_per_length, p.rail_retardation_time,
                   ramp(p.k1, p.k2), ramp(p.foundation_damping_1, p.foundation_damping_2),
                   breakpoints, p.track_start_x)


def _probe_dofs(track: TrackFE, p: TrackTrainParameters):
    """DOFs at which the decay of S^-1 is measured: inside each foundation region."""
    x0 = p.track_start_x
    xs, lt, length = p.step_position - x0, p.transition_length, p.track_length
    xs_ = x0 + np.array([0.5 * xs, max(xs - 1.0, 0.5 * xs),
                         min(xs + lt + 1.0, 0.5 * (xs + lt + length)), 0.5 * (xs + lt + length)])
    nodes = np.clip(np.searchsorted(track.nodes, xs_), 1, track.nodes.size - 2)
    return np.unique(np.concatenate([2 * nodes, 2 * nodes + 1]))


class _NewmarkOperator:
    """Everything that depends on the internal step size h (factorised once).

    ``ga`` = None: average-acceleration Newmark (the paper's, rho_inf = 1), the
    original arithmetic.  Otherwise generalized-alpha (``ga``, see the module
    docstring of ``generalized_alpha`` and ``TrackTrainModel``): the same Newmark
    kinematics q'' = a0 q - P, q' = a1 q - Q with beta, gamma of ``ga``, the
    effective matrix S = K + a1 C + mu a0 M (mu = (1 - alpha_m)/(1 - alpha_f)) and the
    right-hand side M P' + C Q' + K R', (P', Q', R') = ``rhs_coefficients`` @ X, as one
    sparse operator acting on X."""

    def __init__(self, track: TrackFE, probes, h: float, with_inverse: bool = True,
                 ga: GeneralizedAlpha | None = None):
        self.h = h
        self.ga = ga
        if ga is None:
            self.a0, self.a1, self.a2 = 4.0 / h ** 2, 2.0 / h, 4.0 / h
            # P = a0 q + a2 q' + q'',  Q = a1 q + q'  from X = (q, q', q'')
            self.pq_coefficients = np.array([[self.a0, self.a2, 1.0], [self.a1, 1.0, 0.0]])
            self.mu = 1.0
            self.factor = BandedSPD(track.effective_banded(self.a0, self.a1))
        else:
            b, g = ga.beta, ga.gamma
            self.a0, self.a1 = 1.0 / (b * h * h), g / (b * h)
            # Newmark: P = a0 q + a0 h q' + (1/(2 beta) - 1) q'',
            #          Q = a1 q + (gamma/beta - 1) q' + h (gamma/(2 beta) - 1) q''
            self.pq_coefficients = np.array(
                [[self.a0, self.a0 * h, 0.5 / b - 1.0],
                 [self.a1, g / b - 1.0, h * (0.5 * g / b - 1.0)]])
            cm, cc, ck = ga.effective_coefficients(h)
            self.mu = (1.0 - ga.alpha_m) / (1.0 - ga.alpha_f)
            self.w_old = ga.alpha_f / ck                  # weight of the step-n forces
            self.w_inertia_old = ga.alpha_m / ck          # weight of the step-n inertia
            # rows P', Q', R' (what M, C, K multiply) from X: ga.history / ck, -alpha_f/ck q
            hist = np.array([ga.history(h, *e) for e in np.eye(3)]).T / ck     # (2, 3)
            self.rhs_coefficients = np.vstack([hist, [-self.w_old, 0.0, 0.0]])
            self.factor = BandedSPD(track.effective_banded(cm / ck, cc / ck))
        self.inverse = None
        if with_inverse:
            try:
                self.inverse = InverseBand(self.factor, probes)
            except MemoryError:
                self.inverse = None    # fall back to explicit columns (exact, slower)
        n = track.n_dof
        if self.inverse is not None:
            self.pad = self.inverse.band
            self.padded, self.windows = self.inverse.padded_buffer()
        else:
            self.pad, self.padded, self.windows = 0, np.zeros(n), None
        self.rhs = self.padded[self.pad:self.pad + n]      # view: M P + C Q - W^T f
        # leading-block solves: DOFs beyond the disturbance front + solve_pad are zero
        self.solve_pad = min(n, SOLVE_PAD_FACTOR * max(self.pad, 8) if self.inverse is not None
                             else SOLVE_PAD_FALLBACK)
        if ga is None:
            mdc = track.mass_damping_csr                   # acts on (P, Q)
        else:
            # M P' + C Q' + K R' with (P', Q', R') = rhs_coefficients @ X: one operator
            # acting on X = (q, q', q'') directly, [sum_k c_k0 A_k, sum_k c_k1 A_k, ...]
            # (A = M, C, K): the same sums, in another order (round-off)
            mats = (track.mass_csr, track.damping_csr, track.stiffness_csr)
            c = self.rhs_coefficients
            mdc = sp.hstack([sum(c[k, l] * mats[k] for k in range(3))
                             for l in range(3)]).tocsr()
            mdc.sort_indices()
        self._csr = (n, mdc.shape[1], mdc.indptr, mdc.indices, mdc.data)

    def mass_damping_product(self, pq_flat, rows=None, first=0):
        """rhs <- M P + C Q (generalized-alpha: M P' + C Q' + K R' from X), written into
        the padded buffer; with ``rows``, only rows first .. rows - 1 are computed (the
        caller knows that P and Q, or X, vanish outside [first + KD, rows - KD - 1), so the
        other rows are exactly 0)."""
        self.rhs[:] = 0.0
        n, n_col, indptr, indices, data = self._csr
        if rows is not None and rows < n:
            n = rows
        if first > 0:
            _csr_matvec(n - first, n_col, indptr[first:], indices, data, pq_flat,
                        self.rhs[first:n])
        else:
            _csr_matvec(n, n_col, indptr, indices, data, pq_flat, self.rhs)

    def blocks(self, dofs, n_dof):
        if self.inverse is not None:
            return self.inverse.blocks(dofs)
        m = dofs.shape[0]
        rhs = np.zeros((n_dof, 4 * m))
        rhs[dofs.ravel(), np.arange(4 * m)] = 1.0
        cols = self.factor.solve(rhs)                      # (n, 4m)
        return cols[dofs.ravel()].reshape(m, 4, m, 4)


#: the track is solved on [lo, front + SOLVE_PAD_FACTOR * B) only, B = band of the
#: inverse (decay of S^-1 to 1e-18), front = last non-zero DOF: beyond the cut the
#: exact solution is below 1e-18 times FLUSH_BELOW (it would be flushed to zero), and
#: the cut changes the solution before it by less than that (the reference runs of
#: tests/test_track_reference.py and the whole pass of the shipped paper track are
#: bit-identical with factors 1, 2 and 8).  Without the inverse band (explicit-column
#: fallback) the pad is SOLVE_PAD_FALLBACK DOFs.  (lo: see ``_trim_behind``.)
SOLVE_PAD_FACTOR = 1
SOLVE_PAD_FALLBACK = 64
#: |q| below this (m, rad) is set to 0 after every solve.  Ahead of the train the
#: solution decays exponentially into the subnormal range (< 2.2e-308), where
#: floating-point arithmetic is ~100x slower.  1e-24 m is 1e-21 of the mm-level
#: deflections, far below the round-off of double precision near the train (a rail
#: acceleration of a0 1e-24 ~ 4e-18 m/s^2).
#: Together with the leading-block solve this keeps the zero region ahead of the
#: train exactly zero and the arithmetic free of subnormal numbers; behind the train
#: the same level ends the active window (``_trim_behind``).  (1e-30 before: the
#: shipped paper run's outputs move by <= 2.3e-10 of their ranges, the round-off
#: sensitivity of body_bounce_acc, and its mean solve length drops 1890 -> 1602 DOFs.)
FLUSH_BELOW = 1e-24
_sum = np.add.reduce
try:  # np.einsum without its Python wrapper (the same computation, optimize=False)
    from numpy._core.multiarray import c_einsum as _einsum
except ImportError:  # pragma: no cover - other numpy layouts
    _einsum = np.einsum
#: largest distance (in elements) the wheels may travel in one Newmark step
MAX_TRAVEL_PER_STEP = 0.5
#: a step size within this relative distance of a cached one reuses its operator
STEP_REUSE_RTOL = 1e-9


def _flush_tiny(q):
    np.putmask(q, np.abs(q) < FLUSH_BELOW, 0.0)


def _check_step(t, h):
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"step size h = {h!r} s is not allowed: must be finite and > 0")
    if not math.isfinite(t):
        raise ValueError(f"time t = {t!r} s is not finite")


# ---------------------------------------------------------------------- moving load
class MovingLoadTrack:
    """The track of ``params`` loaded by constant point loads moving at ``params.speed``.

    ``loads`` is a sequence of (x at t = 0 in m, force in N, downward positive).  Starts
    from the static deflection under the loads at t = 0, or, with ``ramp_time`` > 0,
    from the unloaded track with the forces raised smoothly,
    F(t) = F (1 - cos(pi t / ramp_time)) / 2 for t < ramp_time, which launches almost
    no free waves (for the undamped steady-state tests).  Used as the oracle harness
    for the moving-load tests (no vehicle).  Attributes: ``q``, ``qd``, ``qdd``, ``time``.
    """

    def __init__(self, params: TrackTrainParameters, loads: Sequence[Tuple[float, float]],
                 ramp_time: float = 0.0):
        self.params = p = dataclasses.replace(params).validate()
        self.track = build_track(p)
        self.x0 = np.array([x for x, _ in loads], dtype=float)
        self.force = np.array([f for _, f in loads], dtype=float)
        self.speed = p.speed
        if not (np.isfinite(ramp_time) and ramp_time >= 0.0):
            raise ParameterError(f"ramp_time = {ramp_time!r} s is not allowed: must be >= 0")
        self.ramp_time = float(ramp_time)
        self._probes = _probe_dofs(self.track, p)
        self._ops: Dict[float, _NewmarkOperator] = {}
        n = self.track.n_dof
        self.time = 0.0
        static = BandedSPD(self.track.effective_banded(0.0, 0.0))
        self.q = static.solve(self._load_vector(0.0))
        _flush_tiny(self.q)
        self.qd = np.zeros(n)
        self.qdd = np.zeros(n)

    def load_positions(self, t):
        return self.x0 + self.speed * t

    def load_factor(self, t):
        if t >= self.ramp_time:
            return 1.0
        return 0.5 * (1.0 - np.cos(np.pi * t / self.ramp_time))

    def _load_vector(self, t):
        dofs, shapes, _ = self.track.locate(self.load_positions(t))
        f = np.zeros(self.track.n_dof)
        np.add.at(f, dofs, -self.load_factor(t) * self.force[:, None] * shapes[:, 0])
        return f

    def step(self, t: float, h: float) -> None:
        _check_step(t, h)
        hi = h / self.params.substeps
        op = self._ops.get(hi)
        if op is None:
            op = self._ops[hi] = _NewmarkOperator(self.track, self._probes, hi,
                                                  with_inverse=False)
        for k in range(self.params.substeps):
            t_new = t + (k + 1) * hi
            P = op.a0 * self.q + op.a2 * self.qd + self.qdd
            Q = op.a1 * self.q + self.qd
            rhs = (self.track.mass_damping_csr @ np.concatenate((P, Q))
                   + self._load_vector(t_new))
            q = op.factor.solve(rhs)
            if not np.isfinite(q.sum()):
                raise SimulationError(f"non-finite track state at t = {t_new:.6f} s")
            _flush_tiny(q)
            self.qdd = op.a0 * q - P
            self.qd = op.a1 * q - Q
            self.q = q
        self.time = t + h

    def deflection(self, x):
        """Rail deflection (m, +up) at positions x."""
        return self.track.deflection(self.q, x)

    def get_state(self):
        return {"time": float(self.time), "q": self.q.copy(), "qd": self.qd.copy(),
                "qdd": self.qdd.copy()}

    def set_state(self, state):
        self.time = float(state["time"])
        for key in ("q", "qd", "qdd"):
            setattr(self, key, np.array(state[key], dtype=float, copy=True))


# ---------------------------------------------------------------------- coupled model
class TrackTrainModel:
    """Track with a stiffness step + train of 10-DOF cars (generalized-alpha / Newmark).

    Construct from :class:`TrackTrainParameters` (validated first: ParameterError).
    ``step(t, h)`` advances from t to t + h.  Outputs after every step (and at t = 0):

    * ``pan_base_z``, ``pan_base_vz``, ``pan_base_az`` - arrays (one per pantograph):
      displacement (m), velocity, acceleration of the pantograph base points, + up,
      from their static-equilibrium position on rigid track;
    * ``pan_x`` - position of the pantograph base points along the track (m);
    * ``contact_forces`` - wheel-rail contact forces of all wheels (N, compressive
      positive, static load included), car-major, leading wheel first;
    * ``rail_deflection_leading_wheel`` (m, + up), ``body_bounce_acc`` (m/s^2, car 1);
    * ``rail_monitor_deflection`` (m, + up) and ``rail_monitor_acc`` (m/s^2, + up, the raw
      integrator state) of the rail at ``rail_monitor_x`` = step_position +
      rail_monitor_offset (a fixed point of the track: default, the step);
    * ``end_time`` - time at which the leading axle is ``end_clearance`` before the clamped
      right end of the track (0 if never).

    Internally the car DOFs are ``y~ = y - y_ref`` with ``y_ref`` the static
    equilibrium of the cars on rigid rails (``K_yy y_ref = F_y``): gravity and the
    static suspension forces then cancel exactly and the wheels press on the rail
    with their static loads ``Q0 = K_wy y_ref + m_w g``.  State: ``X = (q, q', q'')``
    of the track and ``Y = (y~, y~', y~'')`` of the cars.
    """

    def __init__(self, params: TrackTrainParameters):
        self.params = p = dataclasses.replace(params).validate()
        self.track = build_track(p)
        self.train = tr = TrainModel(p)
        self.speed = p.speed
        self.x_axles0 = p.leading_axle_start_x + tr.axle_offsets
        self._probes = _probe_dofs(self.track, p)
        self._ops: Dict[float, _NewmarkOperator] = {}
        self._ga = (None if p.rho_inf == 1.0 else GeneralizedAlpha.from_rho_inf(p.rho_inf))
        self._C_wy = tr.C_yw.T.copy()
        self._K_wy = tr.K_yw.T.copy()
        self.y_ref = tr.y_rigid_static
        self.static_wheel_loads = self._K_wy @ self.y_ref + tr.wheel_weight      # Q0 (N)
        ny = tr.n_sprung
        # pantograph base points: z = z_body + a phi_body (phi + nose-up, a + forward)
        self.n_pantographs = p.n_pantographs
        cars = [p.pan1_car, p.pan2_car][: p.n_pantographs]
        offsets = [p.pan1_offset, p.pan2_offset][: p.n_pantographs]
        self._pan_select = np.zeros((p.n_pantographs, ny))
        for j, (car, a) in enumerate(zip(cars, offsets)):
            self._pan_select[j, 6 * (car - 1)] = 1.0
            self._pan_select[j, 6 * (car - 1) + 1] = a
        self._pan_x0 = np.array([p.leading_axle_start_x + tr.body_centre_offsets[car - 1] + a
                                 for car, a in zip(cars, offsets)])
        self.end_time = (max(0.0, (self.track.x_end - p.end_clearance
                                   - p.leading_axle_start_x) / p.speed)
                         if p.speed > 0.0 else 0.0)
        self.critical_speed = p.critical_speed()
        # random rail irregularity r(x) (None: smooth track, and none of its code runs)
        # (a measured one must cover the x range the wheels run over: the rearmost axle's
        # start to the end of the track)
        try:
            self.profile = profile_for(p, p.track_length + p.n_cars * p.car_length,
                                       cover=(float(self.x_axles0.min()), self.track.x_end))
        except ProfileFileError as exc:
            raise ParameterError(f"irregularity_file = {p.irregularity_file!r} is not "
                                 f"allowed: {exc}") from None
        self.min_contact_force = math.inf            # smallest wheel force so far (N)
        self.wheel_lift_time = None                  # first time a wheel force was < 0
        self._rail_r = None                          # r under the wheels at the last step
        self._output_buffer = np.zeros(len(self.OUTPUT_NAMES))
        # the monitored rail point (fixed in x): rail deflection and acceleration there
        self.rail_monitor_x = p.step_position + p.rail_monitor_offset
        mdofs, mshapes, _ = self.track.locate(np.array([self.rail_monitor_x]))
        self._monitor_dofs, self._monitor_N = mdofs[0], mshapes[0, 0].copy()
        # outputs that are linear in Y = (y, y', y''): pantograph z, vz, az; body bounce acc
        omap = np.zeros((len(self.OUTPUT_NAMES), 3, ny))
        for j in range(p.n_pantographs):
            for r in range(3):
                omap[3 * j + r, r] = self._pan_select[j]
        omap[13, 2, 0] = 1.0
        self._output_map = omap.reshape(len(self.OUTPUT_NAMES), 3 * ny)
        # the wheel kinematics (w, w', w'') from g[k, l] = N_k . X_l (k: N, N_x, N_xx)
        v = self.speed
        self._kin_of_g = np.zeros((3, 9))
        self._kin_of_g[0, 0] = 1.0
        self._kin_of_g[1, [1, 3]] = 1.0, v
        self._kin_of_g[2, [2, 4, 6]] = 1.0, 2.0 * v, v * v
        # the contact force of the wheelset equation from (w, w', w'') and Y
        m, eye = tr.n_wheels, np.eye(tr.n_wheels)
        self._force_of_kin = _CarBlocks(np.hstack([tr.k_wheel * eye, tr.c_wheel * eye,
                                                   tr.wheel_mass * eye]))
        self._force_of_Y = _CarBlocks(np.hstack([self._K_wy, self._C_wy, np.zeros((m, ny))]))
        self._static_start()

    # ------------------------------------------------------------------ helpers
    def axle_positions(self, t):
        """x of every axle at time t (car-major, leading axle first)."""
        return self.x_axles0 + self.speed * t

    # state views: X = (q, q', q'') of the track, Y = (y~, y~', y~'') of the cars
    q = property(lambda self: self.X[0])
    qd = property(lambda self: self.X[1])
    qdd = property(lambda self: self.X[2])
    y = property(lambda self: self.Y[0])
    yd = property(lambda self: self.Y[1])
    ydd = property(lambda self: self.Y[2])

    @property
    def car_displacements(self):
        """Sprung DOFs from the spring-unstretched state (y_ref + y~), car-major."""
        return self.y_ref + self.Y[0]

    def wheel_displacements(self):
        """Wheelset displacements (m, + up) = rail deflection under every wheel now."""
        dofs, shapes, _ = self._wheel_rows(self.time)
        return np.einsum("ma,ma->m", shapes[:, 0], self.X[0][dofs])

    def _wheel_rows(self, t):
        m = self.train.n_wheels
        if self.params.rigid_track:
            return np.zeros((m, 4), dtype=int), np.zeros((m, 3, 4)), np.zeros(m, dtype=int)
        return self.track.locate(self.axle_positions(t))

    def _static_start(self):
        """Static equilibrium of track + train under gravity at t = 0 (exact, once).

        K q + W^T f = 0,  f = k_p W q + K_wy y~ + Q0,  K_yy y~ + K_yw W q = 0,
        solved with K^-1 W^T (m banded solves) and a dense (4 + 6) n_cars system.
        """
        tr, track = self.train, self.track
        n, m, ny = track.n_dof, tr.n_wheels, tr.n_sprung
        dofs, shapes, _ = self._wheel_rows(0.0)
        N = shapes[:, 0]
        self.X = np.zeros((3, n))
        self.Y = np.zeros((3, ny))
        if self.params.rigid_track or not N.any():
            lam = self.static_wheel_loads.copy()      # nothing on the track: y~ = 0, q = 0
        else:
            static = BandedSPD(track.effective_banded(0.0, 0.0))
            wt = np.zeros((n, m))
            np.add.at(wt, (dofs, np.arange(m)[:, None]), N)
            cols = static.solve(wt)                                   # K^-1 W^T
            T0 = np.einsum("ia,iaj->ij", N, cols[dofs])
            A = np.zeros((m + ny, m + ny))
            A[:m, :m] = np.eye(m) + tr.k_wheel * T0
            A[:m, m:] = -self._K_wy
            A[m:, :m] = -tr.K_yw @ T0
            A[m:, m:] = tr.K_yy
            b = np.concatenate((self.static_wheel_loads, np.zeros(ny)))
            sol = np.linalg.solve(A, b)
            lam = sol[:m]
            self.Y[0] = sol[m:]
            self.X[0] = -(cols @ lam)
        self.contact_forces = lam
        self.time = 0.0
        _flush_tiny(self.X[0])
        self._front = self._last_nonzero(self.X)
        self._solved = self._front + 1           # X is exactly zero from here on
        self._lo = 0                             # ... and below here (the active window)
        self._flush_count = 0
        self._set_outputs(dofs, N)
        self._ga_started = False
        if self._ga is not None:
            self._multiplier = self.contact_forces.copy()
            self._store_history(dofs, shapes, self._start_rho())

    @staticmethod
    def _last_nonzero(X):
        nz = np.flatnonzero(np.any(X != 0.0, axis=0))
        return int(nz[-1]) if nz.size else 0

    def _operator(self, h, newmark=False):
        """Step-size dependent matrices (built once per internal step size and kind:
        ``newmark`` = the average-acceleration operator whatever rho_inf, for the first
        step of a generalized-alpha run).

        With the per-step vector u = (Py, Qy, N P, N Q, N_x P, N_x Q, W_k S^-1 r)
        (sizes 6n, 6n, 4n, 4n, 4n, 4n, 3 x 4n for n cars) everything the small
        system needs is a constant matrix times u:
            b = B_u u + Q0,    y = Y_u u + Lambda [T0; T1] f.
        """
        ga = None if newmark else self._ga
        key = (h, ga is None)
        op = self._ops.get(key)
        if op is None:
            # a step within STEP_REUSE_RTOL of a cached one reuses it (C hosts pass the
            # step as (k+1)h - kh, a few ulps off h): no refactorisation, no drift
            for (_, kind), cached in self._ops.items():
                if kind == key[1] and abs(cached.h - h) <= STEP_REUSE_RTOL * cached.h:
                    return cached
        if op is None:
            self._check_travel_per_step(h)
            if len(self._ops) >= 3:
                self._ops.pop(next(iter(self._ops)))
            # the band of S^-1 (~25 ms to compute for the shipped track) pays off over many
            # steps; the average-acceleration operator of a generalized-alpha run takes one
            # step (the first) and uses the exact explicit columns instead
            op = _NewmarkOperator(self.track, self._probes, h,
                                  with_inverse=not (self.params.rigid_track
                                                    or (newmark and self._ga is not None)),
                                  ga=ga)
            tr = self.train
            m, ny = tr.n_wheels, tr.n_sprung
            v, cp, kp = self.speed, tr.c_wheel, tr.k_wheel
            mw = op.mu * tr.wheel_mass              # generalized-alpha: inertia weight mu
            eye = np.eye(m)
            A_y = (op.mu * op.a0) * tr.M_yy + op.a1 * tr.C_yy + tr.K_yy
            E = op.a1 * self._C_wy + self._K_wy            # f depends on y~ through E
            Kc = op.a1 * tr.C_yw + tr.K_yw                 # car rows depend on W q, W_x q
            alpha = op.a0 * mw + op.a1 * cp + kp
            beta = v * (2.0 * op.a1 * mw + cp)
            gamma = v * v * mw
            A_inv = np.linalg.inv(A_y)
            Psi = E @ A_inv
            op.A_inv, op.Psi = A_inv, Psi
            # f = sum_k Gamma_k (W_k q) + Psi r_y - h_w,  W_k = W, W_x, W_xx
            op.Gamma = np.hstack([alpha * eye - Psi @ Kc, beta * eye - v * (Psi @ tr.C_yw),
                                  gamma * eye])                            # (m, 3m)
            Lam = np.hstack([A_inv @ Kc, v * (A_inv @ tr.C_yw)])           # (ny, 2m)
            # r_y = M Py + C_yy Qy + C_yw (N Q);  h_w = C_wy Qy + m_w N P + c_p N Q
            #       + 2 v m_w N_x Q - Q0   (u order: Py, Qy, NP, NQ, NxP, NxQ)
            # wheel products come as g[k, l, i] = (N_k . G_l)_i, k = N, N_x, N_xx and
            # l = P, Q, S^-1 r: place the terms of r_y, h_w and Gamma on that layout
            Wu = np.zeros((m, 3, 3, m))              # (row, k, l, wheel) for h_w
            Ru = np.zeros((ny, 3, 3, m))
            Ru[:, 0, 1] = tr.C_yw                                          # N Q
            Wu[:, 0, 0] = mw * eye                                         # N P
            Wu[:, 0, 1] = cp * eye                                         # N Q
            Wu[:, 1, 1] = 2.0 * v * mw * eye                               # N_x Q
            Gam = op.Gamma.reshape(m, 3, m)
            Gs = np.zeros((m, 3, 3, m))
            Gs[:, :, 2] = Gam                                              # W_k S^-1 r
            R_y = np.hstack([tr.M_yy, tr.C_yy])                            # on (Py, Qy)
            Wy = np.hstack([np.zeros((m, ny)), self._C_wy])
            op.B_u = np.hstack([Psi @ R_y - Wy,
                                (Psi @ Ru.reshape(ny, -1) - Wu.reshape(m, -1)
                                 + Gs.reshape(m, -1))])
            Ls = np.zeros((ny, 3, 3, m))
            Ls[:, :2, 2] = -Lam.reshape(ny, 2, m)
            op.Y_u = np.hstack([A_inv @ R_y, (A_inv @ Ru.reshape(ny, -1) + Ls.reshape(ny, -1))])
            # T comes as Tb[j, k, l] = (W_k S^-1 W^T)[j, l]: Gamma and Lam on (j, k)
            op.Gamma = Gam.transpose(0, 2, 1).reshape(m, 3 * m).copy()
            op.Lam = Lam.reshape(ny, 2, m).transpose(0, 2, 1).reshape(ny, 2 * m).copy()
            op.n_py = 2 * ny
            op.gather = np.empty((3, m, 4))
            op.BY_u = np.vstack((op.B_u, op.Y_u))
            if self.profile is not None:
                # the wheels ride on N q + r(x): w, w', w'' gain r, v r', v^2 r'' (exact
                # values of the prescribed profile at t_{n+1}); on the per-step vector
                # rho = (r, v r', v^2 r'') at the wheels:  b += B_r rho,  y += Y_r rho
                # from  r_y -= K_yw r + C_yw v r'  and  h_w -= k_p r + c_p v r' + m_w v^2 r''
                B_r = np.hstack([kp * eye - Psi @ tr.K_yw, cp * eye - Psi @ tr.C_yw, mw * eye])
                Y_r = np.hstack([-A_inv @ tr.K_yw, -A_inv @ tr.C_yw, np.zeros((ny, m))])
                op.BY_r = np.vstack((B_r, Y_r))
            op.u = np.zeros(2 * ny + 9 * m)                 # the per-step vector u
            op.u_wheels = op.u[2 * ny:].reshape(3, 3, m)
            op.u_py = op.u[:2 * ny].reshape(2, ny)
            if ga is not None and not self.params.rigid_track:
                self._fused_small_system(op)
            op.pq = np.zeros((2, self.track.n_dof))
            op.pq_start = op.pq_end = 0
            op.trim_abs = np.empty((3, self.track.n_dof))
            op.trim_scale = np.array([[1.0], [h], [h * h]])   # q, q', q'' in m
            op.eye = eye
            op.y_coefficients = np.array([[1.0], [op.a1], [op.a0]])
            op.x_coefficients = np.array([[op.a1], [op.a0]])
            op.block_key = None
            op.block_dofs = None
            op.last_j = None
            op.locate_cache = None
            op.flush_abs = np.empty(self.track.n_dof)
            op.flush_mask = np.empty(self.track.n_dof, dtype=bool)
            self._ops[key] = op
        return op

    def _fused_small_system(self, op):
        """Generalized-alpha, flexible track: [b; y] = BY_u u + (step-n terms) + BY_r rho
        + const as one matrix op.BYZ times op.uz = (Y (3 ny), the wheel products u_wheels
        (9 m), w_n, w'_n, w''_n, f_n (4 m), rho (3 m, rough track only), 1), with
            r_y += -w_old (K_yy y_n + C_yw w'_n + K_yw w_n)   (b += Psi r_y, y += A^-1 r_y)
            b   += w_in m_w w''_n + w_old (c_p w'_n + k_p w_n + K_wy y_n + Q0 - f_n) + Q0
        (see ``_generalized_alpha_step``) and (P'_y, Q'_y) = rhs_coefficients[:2] @ Y: the
        same terms summed in another order (round-off)."""
        tr = self.train
        m, ny = tr.n_wheels, tr.n_sprung
        eye = np.eye(m)
        w_old, w_in = op.w_old, op.w_inertia_old
        zero_w = np.zeros((ny, m))
        r_y = [-w_old * tr.K_yy, -w_old * tr.K_yw, -w_old * tr.C_yw, zero_w, zero_w]
        known = [w_old * self._K_wy, w_old * tr.k_wheel * eye, w_old * tr.c_wheel * eye,
                 w_in * tr.wheel_mass * eye, -w_old * eye]
        Hb = [op.Psi @ r + k for r, k in zip(r_y, known)]         # on y_n, w, w', w'', f
        Hy = [op.A_inv @ r for r in r_y]
        H = [np.vstack((b, y)) for b, y in zip(Hb, Hy)]
        on_Y = op.BY_u[:, :2 * ny] @ np.kron(op.rhs_coefficients[:2], np.eye(ny))
        on_Y[:, :ny] += H[0]
        const = np.concatenate(((1.0 + w_old) * self.static_wheel_loads, np.zeros(ny)))
        parts = [on_Y, op.BY_u[:, 2 * ny:], *H[1:]]
        if self.profile is not None:
            parts.append(op.BY_r)
        parts.append(const[:, None])
        op.BYZ = np.hstack(parts)
        op.BYZ_blocks = _CarBlocks(op.BYZ)
        op.Gamma_blocks = _CarBlocks(op.Gamma)
        op.uz = np.zeros(op.BYZ.shape[1])
        op.uz[-1] = 1.0
        k = 3 * ny
        op.uz_y = op.uz[:k].reshape(3, ny)
        op.u_wheels = op.uz[k:k + 9 * m].reshape(3, 3, m)
        k += 9 * m
        op.uz_kin = op.uz[k:k + 3 * m].reshape(3, m)
        op.uz_f = op.uz[k + 3 * m:k + 4 * m]
        op.uz_rho = op.uz[k + 4 * m:k + 7 * m] if self.profile is not None else None

    @staticmethod
    def _wheel_coupling(op, shapes, N):
        """T[(j, k), l] = (W_k S^-1 W^T)[j, l] from the blocks of S^-1 at the wheel DOFs.
        The inverse band's blocks are exactly symmetric (blk[i, a, l, b] = blk[l, b, i, a]),
        so R[i, a, l] = sum_b blk[i, a, l, b] N[l, b] is one batched matrix product
        N[l] @ blk[l] (4 m per wheel, not a reduction over a length-4 axis)."""
        m = N.shape[0]
        if op.inverse is not None:
            Rt = np.matmul(N[:, None, :], op.blk.reshape(m, 4, 4 * m))   # Rt[l, 0, (i, a)]
            R = Rt.reshape(m, m, 4).transpose(1, 2, 0)
        else:
            R = (op.blk * N).sum(-1)                        # (m, 4, m): S^-1 W^T at DOFs
        return np.matmul(shapes, R).reshape(3 * m, m)       # rows (j, k): W_k S^-1 W^T

    #: names of the entries of ``output_values`` (the FMU's outputs, in this order);
    #: pantograph 2 entries are 0 when there is one pantograph
    OUTPUT_NAMES = ("pan1_base_z", "pan1_base_vz", "pan1_base_az",
                    "pan2_base_z", "pan2_base_vz", "pan2_base_az", "pan1_x", "pan2_x",
                    "wheel1_contact_force", "wheel2_contact_force", "wheel3_contact_force",
                    "wheel4_contact_force", "rail_deflection_leading_wheel", "body_bounce_acc",
                    "rail_irregularity_wheel1", "min_wheel_contact_force",
                    "rail_monitor_deflection", "rail_monitor_acc")

    def _check_travel_per_step(self, h):
        """Refuse internal steps in which the wheels cross more than MAX_TRAVEL_PER_STEP
        elements: beyond that the average-acceleration rule with moving masses gives
        wrong contact forces and pantograph motion (measured: fine at 0.5, contact
        forces off by +-50 % at 0.6)."""
        if self.params.rigid_track or self.speed == 0.0:
            return
        travel = self.speed * h / float(self.track.element_lengths.min())
        if travel > MAX_TRAVEL_PER_STEP:
            sub = self.params.substeps
            need = math.ceil(sub * travel / MAX_TRAVEL_PER_STEP)
            raise ParameterError(
                f"substeps = {sub} is not allowed with speed = {self.speed:g} m/s, "
                f"element_length = {self.params.element_length:g} m and a communication "
                f"step of {h * sub:g} s: the wheels would cross {travel:.2f} elements per "
                f"Newmark step (allowed <= {MAX_TRAVEL_PER_STEP}): use substeps >= {need}")

    def _set_outputs(self, dofs, N):
        self._leading_dofs, self._leading_N = dofs[0], N[0]
        values = self._output_buffer
        np.matmul(self._output_map, self.Y.reshape(-1), out=values)   # pan z/vz/az, body acc
        values[6: 6 + self.n_pantographs] = self._pan_x0 + self.speed * self.time
        values[8:12] = self.contact_forces[:4]
        values[12] = N[0].dot(self.X[0][dofs[0]])
        if self.profile is not None:
            values[14] = (self._rail_r[0] if self._rail_r is not None
                          else self.rail_irregularity()[0])
        values[15] = min(self.min_contact_force, float(self.contact_forces.min()))
        mon = self.X[::2, self._monitor_dofs].dot(self._monitor_N)      # (w, w'') there
        values[16], values[17] = mon
        #: every output as a Python float, in the order of OUTPUT_NAMES
        self.output_values = values.tolist()

    @property
    def _pan_motion(self):
        """(n_pan, 3): z, vz, az of the pantograph bases."""
        return self._pan_select @ self.Y.T

    pan_base_z = property(lambda self: self._pan_motion[:, 0])
    pan_base_vz = property(lambda self: self._pan_motion[:, 1])
    pan_base_az = property(lambda self: self._pan_motion[:, 2])
    body_bounce_acc = property(lambda self: float(self.Y[2, 0]))

    @property
    def pan_x(self):
        return self._pan_x0 + self.speed * self.time

    @property
    def rail_deflection_leading_wheel(self):
        return float(self._leading_N @ self.X[0, self._leading_dofs])

    def _update_wheel_blocks(self, op, key, j, dofs):
        """S^-1 at the wheel DOFs (op.blk) and the rows of S^-1 on the wheel windows
        (op.rows) after some wheels entered new elements: only the rows and columns of
        those wheels are recomputed when there are many wheels."""
        inv = op.inverse
        changed = (np.flatnonzero(j != op.last_j)
                   if inv is not None and op.block_key is not None else None)
        on = (j > 0) & (j <= self.track.n_elements)            # wheels on the track
        if inv is not None and j.size >= 8 and on.any() and not on.all():
            # wheels on the rigid ground beyond the track ends have N = 0: their blocks
            # only ever multiply zeros (left 0 here), and those of the wheels on the track
            # keep the cached pattern of InverseBand._pair_blocks
            idx = np.flatnonzero(on)
            blk = np.zeros((j.size, 4, j.size, 4))
            if idx[-1] - idx[0] + 1 == idx.size:      # a contiguous run (the usual case)
                on = slice(int(idx[0]), int(idx[-1]) + 1)
                blk[on, :, on, :] = inv.blocks(dofs[on])
            else:
                blk[idx[:, None], :, idx[None, :], :] = (
                    inv.blocks(dofs[idx]).transpose(0, 2, 1, 3))
            op.blk = blk
            op.rows = inv.element_rows(dofs[:, 0])
        elif changed is None or 2 * changed.size > j.size or j.size < 8:
            op.blk = op.blocks(dofs, self.track.n_dof)
            op.rows = inv.element_rows(dofs[:, 0]) if inv is not None else None
        else:
            blk = op.blk.copy()
            blk[changed] = inv.blocks(dofs[changed], dofs)
            blk[:, :, changed] = inv.blocks(dofs, dofs[changed])
            op.blk = blk
            rows = op.rows.copy()
            rows[changed] = inv.element_rows(dofs[changed, 0])
            op.rows = rows
        op.block_key, op.last_j, op.block_dofs = key, j, dofs
        # W^T f scatter: a plain fancy-index update when no two wheels share a DOF
        # (the same additions as np.add.at, which is needed only with repeated DOFs)
        c = dofs[:, 0]                          # an element's DOFs are c .. c + 3
        distinct = np.count_nonzero(np.abs(c[:, None] - c[None, :]) < 4) == c.size
        op.dofs_flat = dofs.ravel().copy() if distinct else None
        op.first_dofs = c.copy()

    # ------------------------------------------------------------------ stepping
    def step(self, t: float, h: float) -> None:
        """Advance from t to t + h with ``substeps`` Newmark steps."""
        _check_step(t, h)
        sub = self.params.substeps
        hi = h / sub
        first = 0
        if self._ga is not None and not self._ga_started:
            # the first step of a generalized-alpha run is an average-acceleration step:
            # it satisfies the equations at t_1, so the history (the accelerations, the
            # contact forces) is consistent; from the static start (accelerations 0 while
            # the moving wheels' v^2 w'' already act) a generalized-alpha first step
            # overshoots (wheel forces -11 kN in the first ms against -3 kN)
            dofs, N = self._newmark_step(self._operator(hi, newmark=True), t + hi)
            self._multiplier = self.contact_forces.copy()
            hdofs, hshapes, _ = self._wheel_rows(t + hi)
            rho = None
            if self.profile is not None:
                v = self.speed
                r, r1, r2 = self.profile.evaluate(self.axle_positions(t + hi))
                rho = np.concatenate((r, v * r1, (v * v) * r2))
            self._store_history(hdofs, hshapes, rho)
            self._ga_started = True
            first = 1
        op = self._operator(hi)
        advance = self._newmark_step if op.ga is None else self._generalized_alpha_step
        for k in range(first, sub):
            dofs, N = advance(op, t + (k + 1) * hi)
        self.time = t + h
        self._set_outputs(dofs, N)

    def _locate(self, op, t_new):
        """``track.locate`` at the axle positions of t_new, with the per-element data
        (DOFs, polynomial coefficients, element start and 1/length) cached until a
        wheel enters another element."""
        track = self.track
        x = self.x_axles0 + self.speed * t_new
        j = track.nodes.searchsorted(x, side="right")
        key = j.tobytes()
        cache = op.locate_cache
        if cache is None or cache[0] != key:
            cache = op.locate_cache = (key, j, track._dofs_ext[j], track._coef_ext[j],
                                       track._xa_ext[j], track._inv_l_ext[j])
        _, j, dofs, coef, xa, inv_l = cache
        xi = (x - xa) * inv_l
        powers = xi[:, None, None] ** _POWERS_F              # (m, 1, 4): 1, xi, xi^2, xi^3
        shapes = np.matmul(powers, coef).reshape(-1, 3, 4)
        return dofs, shapes, j, key

    @staticmethod
    def _pq(op, X, ns, lo):
        """(P, Q) = pq_coefficients @ X on the active window [lo, ns) into op.pq, whose
        columns outside it are zero (X is zero there)."""
        PQ = op.pq
        if op.pq_end > ns:                             # stale columns (set_state)
            PQ[:, ns:op.pq_end] = 0.0
        if op.pq_start < lo:                           # the window's start moved up
            PQ[:, op.pq_start:lo] = 0.0
        op.pq_start, op.pq_end = lo, ns
        np.matmul(op.pq_coefficients, X[:, lo:ns], out=PQ[:, lo:ns])
        return PQ

    def _solve_track(self, op, lam, N, dofs, PQ, t_new):
        """The track solve and state update both integrators share: the wheel forces
        ``lam`` scattered onto the right-hand side through the shape functions ``N``, the
        leading-block solve in place, the cut of round-off ahead of (and every 64 steps
        behind) the train, the solved front, and X = (q, q', q'') from (P, Q)."""
        rq = op.rhs
        if op.dofs_flat is not None:
            rq[op.dofs_flat] += (-lam[:, None] * N).ravel()
        else:
            np.add.at(rq, dofs, -lam[:, None] * N)
        front, lo = self._front, self._lo
        n = rq.shape[0]
        hi = max(front, int(dofs[-1, 0]), int(dofs[0, 3])) + op.solve_pad
        # in place, zero beyond hi; solved on [lo, hi) (the rhs is zero below lo)
        q_new = op.factor.solve_leading_inplace(rq, hi, lo)
        # a non-finite entry anywhere spreads over [lo, hi) in the two sweeps
        if not math.isfinite(q_new[dofs[0, 0]]):
            raise SimulationError(f"non-finite track state at t = {t_new:.6f} s")
        hi = min(hi, n)
        self._solved = max(self._solved, hi)
        # values decay towards zero ahead of the train: cut them (see FLUSH_BELOW);
        # the whole active window is cut every 64 steps (slow decay behind the train),
        # and its start moved up to the wake's end (see _trim_behind)
        self._flush_count += 1
        trim = self._flush_count % 64 == 0
        start = lo if trim else front
        cut = q_new[start:hi]
        size = hi - start
        small = op.flush_abs[:size]
        mask = op.flush_mask[:size]
        np.abs(cut, out=small)
        np.less(small, FLUSH_BELOW, out=mask)
        np.putmask(cut, mask, 0.0)
        # the non-zero region ahead is contiguous: its end is front + count
        self._front = max(front, front + int(np.count_nonzero(q_new[front:hi])) - 1)
        ns = self._solved                              # X_new is zero beyond, and below lo
        X = self.X                                     # updated in place
        X[0, lo:ns] = q_new[lo:ns]
        Xd = X[1:, lo:ns]
        np.multiply(op.x_coefficients, q_new[lo:ns], out=Xd)
        np.subtract(Xd, PQ[::-1, lo:ns], out=Xd)       # q' = a1 q - Q, q'' = a0 q - P
        if trim:
            self._trim_behind(op, dofs)

    def _trim_behind(self, op, dofs):
        """Move the start of the active window (``_lo``) up to the end of the wake: the
        DOFs behind it where q, h q' and h^2 q'' are all below FLUSH_BELOW (m) are set to
        0 and held there (clamped: the solve is on S[lo:hi, lo:hi], see
        ``BandedSPD.solve_leading_inplace``; products and updates skip them).  This is the
        leading-block cut ahead of the train (a clamp at hi) mirrored behind it: behind
        the train the track's motion dies out (the foundation damping, c / 2m ~ 1e3 1/s
        on the paper's track, and the static deflection relaxing after the wheels have
        passed), and the clamp's reaction is the coupling to a state below FLUSH_BELOW, the
        level at which every DOF is cut anyway (and >= 1.5 inverse bands away from the
        wheels, so the wheel blocks of S^-1 are unchanged to < 1e-18).  If the state at the
        window's start rises above the cut (a wave running backwards), the window moves
        back by the band of the inverse."""
        lo, ns = self._lo, self._solved
        if ns - lo <= 2 * KD:
            return
        X = self.X
        s = op.trim_abs[:, :ns - lo]
        np.abs(X[:, lo:ns], out=s)
        np.multiply(s, op.trim_scale, out=s)
        big = np.flatnonzero(s.max(0) >= FLUSH_BELOW)
        if big.size == 0:
            return
        first = lo + int(big[0])
        if first <= lo + KD:
            if lo > 0:                                 # a disturbance at the window start
                self._lo = max(0, lo - max(op.pad, SOLVE_PAD_FALLBACK))
            return
        new = min(first - KD - 1, int(dofs[:, 0].min()))
        if new > lo:
            X[:, lo:new] = 0.0
            self._lo = new

    def _newmark_step(self, op, t_new):
        """One Newmark step to t_new (see the module docstring for the algebra)."""
        m = self.train.n_wheels
        if self.params.rigid_track:
            PQy = op.pq_coefficients @ self.Y              # (Py, Qy)
            dofs, N = np.zeros((m, 4), dtype=int), np.zeros((m, 4))
            u = np.concatenate((PQy.ravel(), np.zeros(9 * m)))
            lam = op.B_u @ u + self.static_wheel_loads
            y_new = op.Y_u @ u
            if self.profile is not None:
                by_r = op.BY_r @ self._irregularity_rho(t_new)
                lam = lam + by_r[:m]
                y_new = y_new + by_r[m:]
        else:
            dofs, shapes, j, key = self._locate(op, t_new)
            N = shapes[:, 0]
            # X vanishes from self._solved on (the end of the solves so far), so do
            # P and Q, and the rows of M P + C Q beyond self._solved + KD
            ns, lo = self._solved, self._lo
            PQ = self._pq(op, self.X, ns, lo)
            op.mass_damping_product(PQ.reshape(-1), ns + KD + 1, lo)
            if key != op.block_key:                        # wheels entered new elements
                self._update_wheel_blocks(op, key, j, dofs)
            u = op.u
            PQy = op.u_py                                  # (Py, Qy), a view of u
            np.matmul(op.pq_coefficients, self.Y, out=PQy)
            G = op.gather                                  # P, Q, S^-1 r at wheel DOFs
            G[:2] = PQ[:, dofs]
            if op.rows is not None:
                G[2] = np.matmul(op.rows, op.windows[op.first_dofs][:, :, None])[:, :, 0]
            else:
                G[2] = op.factor.solve(op.rhs)[dofs]
            _einsum("mka,lma->klm", shapes, G, out=op.u_wheels)
            R = (op.blk * N).sum(-1)                        # (m, 4, m): S^-1 W^T at DOFs
            T = (shapes @ R).reshape(3 * m, m)              # rows (j, k): W_k S^-1 W^T
            by = op.BY_u.dot(u)
            if self.profile is not None:
                by += op.BY_r.dot(self._irregularity_rho(t_new))
            lam, info = _dgesv(op.eye + op.Gamma.dot(T), by[:m] + self.static_wheel_loads)[2:]
            if info != 0:
                raise SimulationError(f"singular contact system at t = {t_new:.6f} s")
            y_new = by[m:] + op.Lam.dot((T.reshape(m, 3, m)[:, :2] @ lam).ravel())
            self._solve_track(op, lam, N, dofs, PQ, t_new)
        if not math.isfinite(_sum(lam) + _sum(y_new)):
            raise SimulationError(f"non-finite vehicle state at t = {t_new:.6f} s")
        Y = op.y_coefficients * y_new
        Y[1:] -= PQy[::-1]
        self.Y = Y
        self.contact_forces = lam
        low = float(lam.min())
        if low < self.min_contact_force:
            self.min_contact_force = low
            if low < 0.0 and self.wheel_lift_time is None:
                self.wheel_lift_time = t_new
        return dofs, N

    def _start_rho(self):
        """(r, v r', v^2 r'') under the wheels now (None on smooth track), for the history."""
        if self.profile is None:
            return None
        v = self.speed
        r, r1, r2 = self.profile.evaluate(self.x_axles0 + v * self.time)
        return np.concatenate((r, v * r1, (v * v) * r2))

    def _irregularity_rho(self, t):
        """(r, v r', v^2 r'') of the rail profile under every wheel at time t (3 m,)."""
        v = self.speed
        r, r1, r2 = self.profile.evaluate(self.x_axles0 + v * t)
        self._rail_r = r
        return np.concatenate((r, v * r1, (v * v) * r2))

    def rail_irregularity(self, t=None):
        """r(x) (m) under every wheel at time t (default: now); zeros on smooth track."""
        t = self.time if t is None else t
        if self.profile is None:
            return np.zeros(self.train.n_wheels)
        return self.profile.evaluate(self.x_axles0 + self.speed * t)[0]
    def _store_history(self, dofs, shapes, rho=None):
        """Generalized-alpha: what the next step needs of step n (the wheel kinematics
        w, w', w'' under every wheel, the rows N at the wheels and their DOFs); ``rho`` =
        (r, v r', v^2 r'') of the rail irregularity under the wheels, which the wheels
        ride on (None: smooth track)."""
        g = _einsum("mka,lma->klm", shapes, self.X[:, dofs])   # N_k . X_l at each wheel
        # w = N q,  w' = N q' + v N_x q,  w'' = N q'' + 2 v N_x q' + v^2 N_xx q
        kin = np.matmul(self._kin_of_g, g.reshape(9, -1))
        if rho is not None:                                     # + (r, v r', v^2 r'')
            kin += rho.reshape(3, -1)
        # (dofs and shapes are fresh arrays of this step, never written to again)
        self._history = (dofs, shapes[:, 0], kin)

    def _generalized_alpha_step(self, op, t_new):
        """One generalized-alpha step to t_new (Chung & Hulbert 1993; ``ga``).

        Every equation of the coupled system is taken at the generalized mid-points:
        (1 - alpha_m) [inertia]_{n+1} + alpha_m [inertia]_n + (1 - alpha_f) [rest]_{n+1}
        + alpha_f [rest]_n = 0, divided by 1 - alpha_f (track, cars and the wheelsets
        whose equation defines the contact force f).  With the Newmark kinematics of
        ``ga`` this is the algebra of ``_newmark_step`` with the inertia weight mu =
        (1 - alpha_m)/(1 - alpha_f) on M, M_yy and m_w, the rhs M P' + C Q' + K R'
        (``op.rhs_coefficients``) - w_old W_n^T f_n on the track, and known step-n
        terms on the car and wheel rows:
            r_y += -w_old (K_yy y_n + C_yw w'_n + K_yw w_n)
            f   += w_in m_w w''_n + w_old (c_p w'_n + k_p w_n + K_wy y_n + Q0 - f_n)
        (w_old = alpha_f/(1 - alpha_f), w_in = alpha_m/(1 - alpha_f); the C_wy y'_n
        term of the wheel rows is carried by Q'_y, which replaces Q_y in u).
        """
        m = self.train.n_wheels
        tr = self.train
        if self.params.rigid_track:
            hist_dofs, hist_N, (w_n, wd_n, wdd_n) = self._history
            f_n, y_n = self._multiplier, self.Y[0]
            r_extra = -op.w_old * (tr.K_yy @ y_n + tr.C_yw @ wd_n + tr.K_yw @ w_n)
            known = (op.w_inertia_old * tr.wheel_mass * wdd_n
                     + op.w_old * (tr.c_wheel * wd_n + tr.k_wheel * w_n + self._K_wy @ y_n
                                   + self.static_wheel_loads - f_n))
            b_extra = op.Psi @ r_extra + known + self.static_wheel_loads
            y_extra = op.A_inv @ r_extra
            rho = None
            if self.profile is not None:          # the wheels ride on N q + r at t_{n+1}
                rho = self._irregularity_rho(t_new)
                by_r = op.BY_r @ rho
                b_extra = b_extra + by_r[:m]
                y_extra = y_extra + by_r[m:]
            PQy_newmark = op.pq_coefficients @ self.Y                 # kinematics of y
            dofs, shapes = np.zeros((m, 4), dtype=int), np.zeros((m, 3, 4))
            N = shapes[:, 0]
            u = np.concatenate(((op.rhs_coefficients[:2] @ self.Y).ravel(), np.zeros(9 * m)))
            lam = op.B_u @ u + b_extra
            y_new = op.Y_u @ u + y_extra
        else:
            # everything the small system needs is one constant matrix (op.BYZ) times
            # uz = (Y, the wheel products, the step-n wheel kinematics and forces, rho, 1)
            hist_dofs, hist_N, kin_n = self._history
            f_n = self._multiplier
            op.uz_y[...] = self.Y
            op.uz_kin[...] = kin_n
            op.uz_f[...] = f_n
            rho = None
            if self.profile is not None:          # the wheels ride on N q + r at t_{n+1}
                rho = self._irregularity_rho(t_new)
                op.uz_rho[...] = rho
            PQy_newmark = op.pq_coefficients @ self.Y                 # kinematics of y
            dofs, shapes, j, key = self._locate(op, t_new)
            N = shapes[:, 0]
            ns, lo = self._solved, self._lo
            PQ = self._pq(op, self.X, ns, lo)
            op.mass_damping_product(self.X.reshape(-1), ns + KD + 1, lo)   # M P' + C Q' + K R'
            fh = (-op.w_old * f_n)[:, None] * hist_N                      # -w_old W_n^T f_n
            if hist_dofs is op.block_dofs and op.dofs_flat is not None:
                op.rhs[op.dofs_flat] += fh.ravel()
            else:
                np.add.at(op.rhs, hist_dofs, fh)
            if key != op.block_key:
                self._update_wheel_blocks(op, key, j, dofs)
            G = op.gather
            G[:2] = PQ[:, dofs]
            if op.rows is not None:
                G[2] = np.matmul(op.rows, op.windows[op.first_dofs][:, :, None])[:, :, 0]
            else:
                G[2] = op.factor.solve(op.rhs)[dofs]
            _einsum("mka,lma->klm", shapes, G, out=op.u_wheels)
            T = self._wheel_coupling(op, shapes, N)
            by = op.BYZ_blocks.dot(op.uz)
            lam, info = _dgesv(op.eye + op.Gamma_blocks.dot(T), by[:m])[2:]
            if info != 0:
                raise SimulationError(f"singular contact system at t = {t_new:.6f} s")
            y_new = by[m:] + op.Lam.dot((T.reshape(m, 3, m)[:, :2] @ lam).ravel())
            self._solve_track(op, lam, N, dofs, PQ, t_new)
        if not math.isfinite(_sum(lam) + _sum(y_new)):
            raise SimulationError(f"non-finite vehicle state at t = {t_new:.6f} s")
        Y = op.y_coefficients * y_new
        Y[1:] -= PQy_newmark[::-1]
        self.Y = Y
        self._multiplier = lam
        self._store_history(dofs, shapes, rho)
        # the contact force reported: the wheelset equation at t_{n+1} with the new state
        # (lam satisfies it only in the generalized-alpha weighted form; Newmark: equal)
        lam = (self._force_of_kin.dot(self._history[2].reshape(-1))
               + self._force_of_Y.dot(Y.reshape(-1)) + self.static_wheel_loads)
        self.contact_forces = lam
        low = float(lam.min())
        if low < self.min_contact_force:
            self.min_contact_force = low
            if low < 0.0 and self.wheel_lift_time is None:
                self.wheel_lift_time = t_new
        return dofs, N

    # ------------------------------------------------------------------ state
    def get_state(self):
        """Everything needed for a bit-identical continuation (copies)."""
        return {"time": float(self.time), "track_state": self.X.copy(),
                "car_state": self.Y.copy(), "contact_forces": self.contact_forces.copy(),
                "disturbance_front": int(self._front),
                "flush_count": int(self._flush_count),
                "active_start": int(self._lo),
                "min_contact_force": float(self.min_contact_force),
                "wheel_lift_time": (-1.0 if self.wheel_lift_time is None
                                    else float(self.wheel_lift_time)),
                **({} if self._ga is None else {
                    "wheel_history_dofs": self._history[0].copy(),
                    "wheel_history_N": self._history[1].copy(),
                    "wheel_history": self._history[2].copy(),
                    "multiplier": self._multiplier.copy(),
                    "ga_started": bool(self._ga_started)})}

    def set_state(self, state):
        """Restore a state from :meth:`get_state` (caches are rebuilt on demand)."""
        for key, attr in (("track_state", "X"), ("car_state", "Y"),
                          ("contact_forces", "contact_forces")):
            value = np.array(state[key], dtype=float, copy=True)
            if value.shape != getattr(self, attr).shape:
                raise ValueError(f"state entry {key} has shape {value.shape}, expected "
                                 f"{getattr(self, attr).shape}")
            setattr(self, attr, value)
        self.time = float(state["time"])
        self._front = int(state["disturbance_front"])
        self._flush_count = int(state.get("flush_count", 0))
        self._rail_r = None
        self.min_contact_force = float(state.get("min_contact_force", math.inf))
        lift = float(state.get("wheel_lift_time", -1.0))
        self.wheel_lift_time = None if lift < 0.0 else lift
        self._solved = self._last_nonzero(self.X) + 1
        nz = np.flatnonzero(np.any(self.X != 0.0, axis=0))
        lo = int(state.get("active_start", 0))
        if not 0 <= lo <= (int(nz[0]) if nz.size else self.X.shape[1]):
            raise ValueError(f"state entry active_start = {lo} is not allowed: the track "
                             "state must be zero below it")
        self._lo = lo
        dofs, shapes, _ = self._wheel_rows(self.time)
        self._set_outputs(dofs, shapes[:, 0])
        self._ga_started = bool(state.get("ga_started", self.time > 0.0))
        if self._ga is not None:
            self._multiplier = np.array(state.get("multiplier", self.contact_forces),
                                        dtype=float, copy=True)
            if "wheel_history" in state:      # exactly as stored (bit-identical replay)
                self._history = (np.array(state["wheel_history_dofs"], dtype=int),
                                 np.array(state["wheel_history_N"], dtype=float),
                                 np.array(state["wheel_history"], dtype=float))
            else:
                self._store_history(dofs, shapes, self._start_rho())

    # ------------------------------------------------------------------ diagnostics
    def car_natural_frequencies(self):
        """Natural frequencies (Hz) of the sprung car with the wheelsets fixed."""
        return self.train.car.natural_frequencies()
