"""Finite-element model of the catenary (messenger wire, contact wire, droppers,
steady arms, supports) and its static form-finding.

Equations (vertical motion, small displacements w from static equilibrium, x along
the line; the wires' tensions are constant — weight-tensioned section):

* contact wire, tensioned Euler–Bernoulli beam
  ``rho_c w_tt + EI w_xxxx - T_c w_xx = f``  — Hermite-cubic elements, consistent
  mass ``rho l/420 [156 22l 54 -13l; ...]``, bending stiffness ``EI/l^3 [12 6l ...]``
  and geometric stiffness ``T/(30 l) [36 3l -36 3l; ...]`` (Przemieniecki, *Theory
  of Matrix Structural Analysis*, 1968, ch. 11; Cook et al., *Concepts and
  Applications of FEA*, 4th ed., §18.7);
* messenger wire, tensioned string ``rho_m w_tt - T_m w_xx = f`` — linear elements,
  ``K = T/l [1 -1; -1 1]``, ``M = rho l/6 [2 1; 1 2]``;
* droppers: springs ``k_r b b^T`` with ``b = e_messenger - e_contact`` at their node
  pair (the constant part ``K̂_const`` of the seed paper's equation (2)); their
  slackness is handled by the stepper (``model.py``);
* steady arms: spring + lumped mass on the contact wire at every support;
  messenger supports: fixed (default) or spring + mass;
* both wires are anchored (w = 0) at the two ends of the section; the section is the
  ``n_spans`` analysed spans (global x from 0) plus ``lead_in_spans`` before x = 0 and
  ``lead_out_spans`` after them, so that the analysed spans are free of the anchors;
* damping: Rayleigh ``C = a M_w + b K_w`` of the wires (``M_w``, ``K_w`` without
  droppers/arms), the two coefficients fitted to the damping ratio at
  ``damping_frequency_low`` and ``damping_frequency_high``
  (Chopra, *Dynamics of Structures*, §11.4).

DOFs are ordered by node (nodes sorted by x): ``[w_m, w_c, theta_c]`` per node, so
every matrix is banded with half-bandwidth 4.  Nodes lie at every support, every
dropper and subdivide each interval into equal elements no longer than
``element_length``.

Form-finding (static equilibrium under gravity): the contact wire's height is
prescribed at the supports and droppers (design profile: level, or a parabolic
presag in every span); the FE statics of the contact wire alone then gives the
dropper tensions and steady-arm forces as reactions.  The messenger, fixed at the
supports at the encumbrance height, is loaded by its weight and the dropper
tensions; the contact wire's static profile between the prescribed points (its sag
under its own weight between droppers) is kept: the contact gap is measured to the
static profile plus the dynamic displacement, so the pantograph follows it; its nodal heights (piecewise parabolic between droppers, parabolic over
the span to within the dropper loads) give the dropper lengths.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import ParameterError
from .parameters import CatenaryParameters

DOFS_PER_NODE = 3
W_M, W_C, TH_C = 0, 1, 2      # per-node order giving half-bandwidth 4


# ---------------------------------------------------------------------------- elements
def beam_element(length, mass_per_length, tension, bending_stiffness):
    """(K, M) 4x4 of a tensioned Hermite beam element, DOFs [w1, th1, w2, th2]."""
    l = length
    kb = bending_stiffness / l ** 3 * np.array([
        [12, 6 * l, -12, 6 * l], [6 * l, 4 * l * l, -6 * l, 2 * l * l],
        [-12, -6 * l, 12, -6 * l], [6 * l, 2 * l * l, -6 * l, 4 * l * l]])
    kg = tension / (30 * l) * np.array([
        [36, 3 * l, -36, 3 * l], [3 * l, 4 * l * l, -3 * l, -l * l],
        [-36, -3 * l, 36, -3 * l], [3 * l, -l * l, -3 * l, 4 * l * l]])
    m = mass_per_length * l / 420 * np.array([
        [156, 22 * l, 54, -13 * l], [22 * l, 4 * l * l, 13 * l, -3 * l * l],
        [54, 13 * l, 156, -22 * l], [-13 * l, -3 * l * l, -22 * l, 4 * l * l]])
    return kb + kg, m


def string_element(length, mass_per_length, tension):
    """(K, M) 2x2 of a tensioned linear string element, DOFs [w1, w2]."""
    k = tension / length * np.array([[1.0, -1.0], [-1.0, 1.0]])
    m = mass_per_length * length / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    return k, m


def hermite_shape(xi, length):
    """Hermite shape functions at local coordinate xi in [0, 1] (w, th, w, th)."""
    return np.array([1 - 3 * xi ** 2 + 2 * xi ** 3, length * (xi - 2 * xi ** 2 + xi ** 3),
                     3 * xi ** 2 - 2 * xi ** 3, length * (-xi ** 2 + xi ** 3)])


def rayleigh_coefficients(damping_ratio, f_low, f_high):
    """(a, b) of C = a M + b K with the given ratio at both frequencies (Chopra 11.4)."""
    w1, w2 = 2 * np.pi * f_low, 2 * np.pi * f_high
    a = 2 * damping_ratio * w1 * w2 / (w1 + w2)
    b = 2 * damping_ratio / (w1 + w2)
    return a, b


def node_positions(breakpoints, element_length):
    """Sorted node x: the breakpoints plus equal subdivisions (<= element_length)."""
    pts = np.unique(np.round(np.asarray(breakpoints, float), 9))
    nodes = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(1, int(np.ceil((b - a) / element_length - 1e-9)))
        nodes.append(a + (b - a) * np.arange(1, n + 1) / n)
    x = np.concatenate(nodes)
    x[np.searchsorted(x, pts)] = pts            # exact breakpoints
    return x


def assemble_wires(x, rho_c, t_c, ei_c, rho_m, t_m):
    """Sparse (K, M) of both wires on nodes x, DOFs [w_m, w_c, th_c] per node."""
    n_el = len(x) - 1
    lengths = np.diff(x)
    rows, cols, kv, mv = [], [], [], []
    base = DOFS_PER_NODE * np.arange(n_el)
    beam_dofs = np.stack([base + W_C, base + TH_C, base + DOFS_PER_NODE + W_C,
                          base + DOFS_PER_NODE + TH_C], axis=1)
    string_dofs = np.stack([base + W_M, base + DOFS_PER_NODE + W_M], axis=1)
    for dofs, maker in ((beam_dofs, lambda l: beam_element(l, rho_c, t_c, ei_c)),
                        (string_dofs, lambda l: string_element(l, rho_m, t_m))):
        ke = np.empty((n_el, dofs.shape[1], dofs.shape[1]))
        me = np.empty_like(ke)
        for length in np.unique(np.round(lengths, 12)):
            sel = np.isclose(lengths, length, rtol=0, atol=1e-11)
            k, m = maker(length)
            ke[sel], me[sel] = k, m
        rows.append(np.repeat(dofs, dofs.shape[1], axis=1).ravel())
        cols.append(np.tile(dofs, (1, dofs.shape[1])).ravel())
        kv.append(ke.ravel())
        mv.append(me.ravel())
    n = DOFS_PER_NODE * len(x)
    r, c = np.concatenate(rows), np.concatenate(cols)
    k = sp.coo_matrix((np.concatenate(kv), (r, c)), shape=(n, n)).tocsr()
    m = sp.coo_matrix((np.concatenate(mv), (r, c)), shape=(n, n)).tocsr()
    return k, m


@dataclass
class Catenary:
    """Assembled catenary: mesh, matrices on the free DOFs, droppers, statics."""

    params: CatenaryParameters
    x: np.ndarray                    # node positions (m)
    support_x: np.ndarray            # support positions (m)
    support_nodes: np.ndarray        # node index of every support
    dropper_x: np.ndarray            # dropper positions (m)
    dropper_nodes: np.ndarray        # node index of every dropper
    free: np.ndarray                 # full DOF index of each free DOF
    full_to_free: np.ndarray         # free index of each full DOF (-1 if fixed)
    K: sp.csr_matrix                 # stiffness, all droppers taut (free DOFs)
    M: sp.csr_matrix                 # mass (free DOFs)
    C: sp.csr_matrix                 # damping (free DOFs)
    dropper_c: np.ndarray            # free DOF of the contact-wire end of each dropper
    dropper_m: np.ndarray            # free DOF of the messenger end of each dropper
    dropper_tension: np.ndarray      # static tension T0 (N)
    dropper_length: np.ndarray       # static length (m)
    steady_arm_force: np.ndarray     # static vertical force of the steady arms (N, up)
    contact_height: np.ndarray       # static contact-wire height per node (m)
    contact_slope: np.ndarray        # static contact-wire slope per node (-)
    messenger_height: np.ndarray     # static messenger height per node (m)

    @property
    def n_free(self) -> int:
        return len(self.free)

    def contact_dof(self, node):
        """Free index of w_c at node (or -1)."""
        return self.full_to_free[DOFS_PER_NODE * node + W_C]

    def static_contact_height(self, xc):
        """Static height of the contact wire at xc (m; Hermite interpolation of the
        form-found profile, 0 = design height at the supports): between droppers the
        wire sags under its weight, which the pantograph has to follow."""
        x = self.x
        e = min(int(np.searchsorted(x, xc, side="right")) - 1, len(x) - 2)
        length = x[e + 1] - x[e]
        n = hermite_shape((xc - x[e]) / length, length)
        return float(n @ np.array([self.contact_height[e], self.contact_slope[e],
                                   self.contact_height[e + 1], self.contact_slope[e + 1]]))

    def contact_vector(self, xc):
        """(free DOF indices, weights) giving the contact-wire displacement at xc."""
        x = self.x
        if not x[0] <= xc <= x[-1]:
            raise ValueError(f"contact point x = {xc} m is outside the wire [{x[0]}, {x[-1]}] m")
        e = min(int(np.searchsorted(x, xc, side="right")) - 1, len(x) - 2)
        length = x[e + 1] - x[e]
        n = hermite_shape((xc - x[e]) / length, length)
        full = DOFS_PER_NODE * np.array([e, e, e + 1, e + 1]) + np.array([W_C, TH_C, W_C, TH_C])
        idx = self.full_to_free[full]
        keep = idx >= 0
        return idx[keep], n[keep], e


def build_catenary(p: CatenaryParameters) -> Catenary:
    """Mesh, assemble and form-find the catenary described by ``p`` (validated)."""
    ls = p.span_length
    # global x: 0 at the start of the analysed spans; lead-in spans at negative x
    support_x = ls * np.arange(-p.lead_in_spans, p.n_spans + p.lead_out_spans + 1)
    drop_local = np.asarray(p.droppers)
    dropper_x = (support_x[:-1, None] + drop_local[None, :]).ravel()
    x = node_positions(np.concatenate([support_x, dropper_x]), p.element_length)
    support_nodes = np.searchsorted(x, support_x - 1e-9)
    dropper_nodes = np.searchsorted(x, dropper_x - 1e-9)
    nn = len(x)
    n = DOFS_PER_NODE * nn
    k_w, m_w = assemble_wires(x, p.contact_mass_per_length, p.contact_tension,
                              p.contact_bending_stiffness, p.messenger_mass_per_length,
                              p.messenger_tension)
    a_r, b_r = rayleigh_coefficients(p.damping_ratio, p.damping_frequency_low,
                                     p.damping_frequency_high)
    c_w = a_r * m_w + b_r * k_w

    # discrete elements (full DOFs)
    dc = DOFS_PER_NODE * dropper_nodes + W_C
    dm = DOFS_PER_NODE * dropper_nodes + W_M
    kr = p.dropper_stiffness
    rows = np.concatenate([dc, dm, dc, dm])
    cols = np.concatenate([dc, dm, dm, dc])
    vals = np.concatenate([np.full(len(dc), kr)] * 2 + [np.full(len(dc), -kr)] * 2)
    sc = DOFS_PER_NODE * support_nodes + W_C
    sm = DOFS_PER_NODE * support_nodes + W_M
    diag_k = np.zeros(n)
    diag_m = np.zeros(n)
    diag_k[sc] += p.steady_arm_stiffness
    diag_m[sc] += p.steady_arm_mass
    diag_m[dc] += p.dropper_clamp_mass_contact
    diag_m[dm] += p.dropper_clamp_mass_messenger
    if p.messenger_support_stiffness > 0:
        diag_k[sm] += p.messenger_support_stiffness
        diag_m[sm] += p.messenger_support_mass
    k_full = (k_w + sp.coo_matrix((vals, (rows, cols)), shape=(n, n)) + sp.diags(diag_k)).tocsr()
    m_full = (m_w + sp.diags(diag_m)).tocsr()

    fixed = {DOFS_PER_NODE * 0 + W_C, DOFS_PER_NODE * 0 + W_M,
             DOFS_PER_NODE * (nn - 1) + W_C, DOFS_PER_NODE * (nn - 1) + W_M}
    if p.messenger_support_stiffness <= 0:
        fixed.update(sm.tolist())
    free = np.array(sorted(set(range(n)) - fixed))
    full_to_free = -np.ones(n, dtype=np.int64)
    full_to_free[free] = np.arange(len(free))

    def reduce(a):
        return a[free][:, free].tocsr()

    statics = _form_find(p, x, support_nodes, dropper_nodes)
    return Catenary(
        params=p, x=x, support_x=support_x, support_nodes=support_nodes,
        dropper_x=dropper_x, dropper_nodes=dropper_nodes, free=free,
        full_to_free=full_to_free, K=reduce(k_full), M=reduce(m_full), C=reduce(c_w),
        dropper_c=full_to_free[dc], dropper_m=full_to_free[dm], **statics)


def design_contact_height(p: CatenaryParameters, x):
    """Design height of the contact wire (m, 0 at supports; presag parabolic per span)."""
    xi = np.mod(x, p.span_length) / p.span_length
    return -4.0 * p.contact_presag * xi * (1.0 - xi)


def contact_height_errors(p: CatenaryParameters, n_droppers: int) -> np.ndarray:
    """Random installed-height errors (m) of the contact wire at the droppers, in the order
    of increasing x: independent Gaussian, standard deviation ``contact_height_deviation``,
    from ``numpy.random.Generator(PCG64(contact_height_seed)).standard_normal`` (a fixed
    algorithm: the same numbers on every machine).  The form-finding then holds the wire at
    design height + error at every dropper (the dropper lengths absorb it, as a wrongly
    cut dropper does); the supports stay at design height."""
    rng = np.random.Generator(np.random.PCG64(p.contact_height_seed))
    return p.contact_height_deviation * rng.standard_normal(n_droppers)


def _form_find(p, x, support_nodes, dropper_nodes):
    """Static equilibrium under gravity with the contact wire at its design profile."""
    g = p.gravity
    nn = len(x)
    # --- contact wire alone: DOFs [w, th] per node
    k_c_full, m_c = single_beam_matrices(x, p.contact_mass_per_length, p.contact_tension,
                                 p.contact_bending_stiffness)
    # consistent weight: the mass matrix times the unit vertical translation (w = 1, w' = 0
    # at every node, i.e. w = 1 everywhere since N1 + N3 = 1), moments included
    f = -g * (m_c @ np.tile([1.0, 0.0], nn))
    f[2 * dropper_nodes] -= g * p.dropper_clamp_mass_contact
    f[2 * support_nodes] -= g * p.steady_arm_mass
    prescribed = np.unique(np.concatenate([2 * support_nodes, 2 * dropper_nodes]))
    z = np.zeros(2 * nn)
    z[prescribed] = design_contact_height(p, x[prescribed // 2])
    if p.contact_height_deviation > 0.0:
        z[2 * dropper_nodes] += contact_height_errors(p, len(dropper_nodes))
    rest = np.setdiff1d(np.arange(2 * nn), prescribed)
    kff = k_c_full[rest][:, rest].tocsc()
    from scipy.sparse.linalg import spsolve
    z[rest] = spsolve(kff, f[rest] - k_c_full[rest][:, prescribed] @ z[prescribed])
    reaction = k_c_full @ z - f                                     # upward force needed
    dropper_tension = reaction[2 * dropper_nodes]
    steady_arm_force = reaction[2 * support_nodes]
    contact_height = z[0::2]
    contact_slope = z[1::2]
    if np.any(dropper_tension <= 0):
        j = int(np.argmin(dropper_tension))
        raise ParameterError(
            f"dropper{j % p.droppers_per_span + 1}_x = {p.droppers[j % p.droppers_per_span]} m "
            f"is not allowed: the form-finding gives a non-positive static dropper tension "
            f"({dropper_tension[j]:.3g} N); choose dropper positions/presag (or a smaller "
            f"contact_height_deviation) giving tension")
    # --- messenger: string fixed at the supports at the encumbrance height
    k_m, m_m = single_string_matrices(x, p.messenger_mass_per_length, p.messenger_tension)
    fm = -g * (m_m @ np.ones(nn))
    fm[dropper_nodes] -= dropper_tension + g * p.dropper_clamp_mass_messenger
    zm = np.zeros(nn)
    fixed_m = support_nodes
    zm[fixed_m] = p.encumbrance
    rest_m = np.setdiff1d(np.arange(nn), fixed_m)
    zm[rest_m] = spsolve(k_m[rest_m][:, rest_m].tocsc(),
                         fm[rest_m] - k_m[rest_m][:, fixed_m] @ zm[fixed_m])
    dropper_length = zm[dropper_nodes] - contact_height[dropper_nodes]
    if np.any(dropper_length <= 0):
        j = int(np.argmin(dropper_length))
        raise ParameterError(
            f"encumbrance = {p.encumbrance} m is not allowed: the messenger sags below the "
            f"contact wire at dropper {j + 1} (length {dropper_length[j]:.3g} m); "
            f"increase the encumbrance or the messenger_tension")
    return dict(dropper_tension=dropper_tension, dropper_length=dropper_length,
                steady_arm_force=steady_arm_force, contact_height=contact_height,
                contact_slope=contact_slope,
                messenger_height=zm)


def single_beam_matrices(x, rho, tension, ei):
    """(K, M) sparse of a single tensioned beam on nodes x, DOFs [w, th] per node."""
    n_el = len(x) - 1
    n = 2 * len(x)
    # one element matrix per distinct length (a mesh has a few), the same numbers as
    # element by element
    lengths, which = np.unique(x[1:] - x[:-1], return_inverse=True)
    pairs = [beam_element(length, rho, tension, ei) for length in lengths]
    ke = np.array([k for k, _ in pairs])[which]
    me = np.array([m for _, m in pairs])[which]
    d = 2 * np.arange(n_el)[:, None] + np.arange(4)[None, :]
    r = np.repeat(d, 4, axis=1).ravel()
    c = np.tile(d, (1, 4)).ravel()
    return (sp.coo_matrix((ke.ravel(), (r, c)), shape=(n, n)).tocsr(),
            sp.coo_matrix((me.ravel(), (r, c)), shape=(n, n)).tocsr())


def single_string_matrices(x, rho, tension):
    """(K, M) sparse of a single tensioned string on nodes x."""
    n_el = len(x) - 1
    l = np.diff(x)
    i = np.arange(n_el)
    rows = np.concatenate([i, i + 1, i, i + 1])
    cols = np.concatenate([i, i + 1, i + 1, i])
    kv = np.concatenate([tension / l, tension / l, -tension / l, -tension / l])
    mv = np.concatenate([rho * l / 3, rho * l / 3, rho * l / 6, rho * l / 6])
    n = len(x)
    return (sp.coo_matrix((kv, (rows, cols)), shape=(n, n)).tocsr(),
            sp.coo_matrix((mv, (rows, cols)), shape=(n, n)).tocsr())
