"""Reference forward dynamics of the Delta in closed form: the mass matrix M(theta), the bias h(theta, omega),
and an accurate integrator of alpha = M^-1 (tau - h).

The reference torques (``study.delta.dynamics.reference_torques``, virtual power in the three arm angles) split
as tau = M(theta) alpha + h(theta, omega): the ``inertia`` part is linear in alpha, the ``gravity`` and
``velocity`` parts do not depend on it. Here M and h are written directly in joint space, in the
Jacobian-transpose form of the same bodies (``_Model``, ``_terms``): every body's velocity is linear in
omega, v = J omega, so M = sum m J'J (plus the arms' I_arm) and h = sum m J' (a at alpha = 0, minus
gravity). This is a second evaluation of the reference's mass model: vectorised over states in numpy
(``mass_matrix``, ``bias``: 0.4 ms for one state, against 2 ms through ``reference_torques``) and the
same formulas compiled for one state (``_state_kernel``, numba, cached on disk: the first run in a fresh
clone compiles for ~30 s), which the RK4 loop calls. The tests check M alpha + h against
``reference_torques`` to roundoff, M against the kinetic energy, the kernel against the numpy form, and
the integration against a power balance.

The state is the arm angles theta and rates omega (minimal coordinates). The platform P follows from the
forward kinematics of theta (the lower assembly of the three spheres, as
``kinematics.forward_kinematics``); the loop closure holds exactly at every state (its gap is
roundoff), so there is no constraint drift to correct. A state that leaves the workspace (no assembly, or
an arm and its forearm aligned: the elbow-out branch's boundary) or where M is not positive definite stops
the integration with one line (``UnreachableError``), no result.

Integrators (``ForwardOptions.method``):

- ``rk4``: the classical fourth-order Runge-Kutta method at a fixed step h that divides every piece
  between output times and breaks (``forward(breaks=...)``: where the torque or its rate jumps, e.g. the
  cycle's segment ends; a step across such a kink loses the method's order: on the 0.5 s cycle the
  error was 1.4e-5 rad with kinks inside steps, 4.6e-10 with the steps ending on them, at 2.5e-4 s); tau
  is asked for at the start (just inside it), middle and end (just inside) of every step, in one
  vectorised call. Its error estimate is step halving: the run is repeated at 2 h and, with a global
  error ~ c h^4, |y_h - y_2h| / 15 estimates the error of y_h (Richardson).
- ``DOP853``: SciPy's eighth-order Dormand-Prince pair (``solve_ivp``) at ``rtol``, ``atol``; tau at any t.
  Its error estimate is the difference to a second run at tolerances ``estimate_factor`` times looser (an
  over-estimate of the tighter run's error when the error scales with the tolerance).

An energy check rides along: the work done by the actuators W(t) = integral tau . omega dt is integrated as
a seventh state (same integrator), and E(t) - E(0) - W(t) with E = T + U (T = omega' M omega / 2, U the
potential of the same mass model) should stay at the integrator's error; a velocity term inconsistent with
M (a wrong h) would show there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields

import numpy as np
from numba import njit

from study.delta.dynamics import reference_torques, require_inertia
from study.errors import ParameterError, UnreachableError
from study.delta.kinematics import SINGULAR_TOLERANCE, arm_accelerations, arm_rates, inverse_kinematics
from study.delta.robot import E_Z, Robot
from study.delta.trajectory import TRAPEZOID_ACCEL_FRACTION, Trajectory, direction, motion_law

#: Integrators of ``forward``.
METHODS = ("rk4", "DOP853")
#: RK4 reads the torque at the start and end of each step this fraction of the step inside it
#: (``_stage_times``: one-sided limits at a jump of the input).
ONE_SIDED = 1e-9


@dataclass(frozen=True)
class ForwardOptions:
    """Settings of the reference forward integration (SI units).

    Attributes
    ----------
    method : str
        ``rk4`` (fixed step) or ``DOP853`` (adaptive, SciPy), see the module docstring.
    step : float
        Longest RK4 step h (s); each piece between output times (and breaks) takes a whole, even number of
        steps. 1.25e-4 s: on the D3S-800's 0.5 s pick-and-place cycle (peak arm accelerations ~220
        rad/s^2) the error is 2.9e-11 rad (2.5e-4 s: 4.6e-10; the global error of RK4 ~ h^4), on a 0.3 s
        cycloidal line 1.6e-14 rad.
    rtol, atol : float
        DOP853 tolerances (atol in rad and rad/s alike: the state is O(1)).
    estimate : bool
        Run the second integration of the error estimate (step halving, or the looser DOP853 run).
    estimate_factor : float
        DOP853: the looser run's tolerances are this many times the given ones.
    max_halvings : int
        The pipelines' forward mode: while the step-halving estimate exceeds the stated accuracy, the run
        is repeated at half the step, at most this many times (a 2 ms rest-to-rest move needs 1/4 of the
        default step; the status reports the last run).
    torque : callable or None
        The pipelines' forward mode (``forward_along``): tau(t) for arrays of times, with ``breaks`` and a
        ``label`` (``TableTorque``, ``PathTorque``); None: the reference torques along the path.
    """

    method: str = "rk4"
    step: float = 1.25e-4
    rtol: float = 1e-12
    atol: float = 1e-12
    estimate: bool = True
    estimate_factor: float = 1e3
    max_halvings: int = 3
    torque: object = None

    def record(self) -> dict:
        """The settings as plain values (the torque source by its label)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "torque"}
        out["torque"] = torque_label(self.torque)
        return out

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ParameterError(f"forward method {self.method!r} unknown; allowed: {', '.join(METHODS)}")
        for name in ("step", "rtol", "atol", "estimate_factor"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0.0:
                raise ParameterError(f"forward option {name} must be a positive number, got {value!r}")
        if isinstance(self.max_halvings, bool) or not isinstance(self.max_halvings, int) or self.max_halvings < 0:
            raise ParameterError(f"forward option max_halvings must be a whole number >= 0, got {self.max_halvings!r}")


@dataclass
class ForwardResult:
    """A forward-dynamics run (SciPy ``OdeResult`` style).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Output times (s).
    theta, omega, alpha : ndarray, shape (n, 3)
        Arm angles (rad), rates (rad/s), accelerations M^-1 (tau - h) (rad/s^2).
    P : ndarray, shape (n, 3)
        Platform centre by forward kinematics of theta (m).
    tau : ndarray, shape (n, 3)
        The applied torques at the output times (N m): the input, recorded.
    success : bool
        The integration reached the end (always True when returned: a failure raises).
    message : str
    n_evaluations : int
        Evaluations of M and h (both runs of the estimate included).
    error_theta, error_omega, error_alpha : ndarray, shape (n, 3)
        Estimated integration error of theta (rad), omega (rad/s) and alpha (rad/s^2, from the two runs'
        states) per sample; NaN without an estimate.
    energy_error : ndarray, shape (n,)
        E(t) - E(0) - W(t) (J): the energy balance of the run (module docstring).
    energy, work : ndarray, shape (n,)
        E = T + U (J) and the actuators' work W (J) since the start.
    options : dict
    """

    t: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    P: np.ndarray
    tau: np.ndarray
    success: bool
    message: str
    n_evaluations: int
    error_theta: np.ndarray
    error_omega: np.ndarray
    error_alpha: np.ndarray
    energy_error: np.ndarray
    energy: np.ndarray
    work: np.ndarray
    options: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------------------
# M(theta) and h(theta, omega)
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Model:
    """The geometry and the mass model reduced to what M and h need, computed once per robot.

    Every moving body but the arms is, per chain, a set of "points" whose velocity is an affine combination
    v = beta_b v_b + beta_c V of the arm tip's and the platform's (``dynamics``): the two forearms' centre
    of mass (mass 2 m_f, beta = (1/2, 1/2)), their rotation (inertia I_t = 2 m_f Lf^2/12 about the
    transverse axes, with the rate of the unit direction n' = (V - v_b)/Lf, beta = (-1/Lf, 1/Lf); n' is
    normal to n, so the rotational energy I_t |n'|^2 / 2 needs no projection) and the rods (m_r at
    lambda = d/Lf, beta = (1 - lambda, lambda)). With J = beta_b db_i e_i' + beta_c G the velocity Jacobian
    of such a point, sum mu J'J over them is

        S_bb |db_i|^2 e_i e_i' + S_bc (e_i db_i' G + G' db_i e_i') + S_cc G'G,
        S_xy = sum mu beta_x beta_y,

    the same three sums for every chain (the chains carry equal masses).
    """

    e_r: np.ndarray
    a: np.ndarray
    r_eff: float
    L: float
    Lf: float
    arm_inertia: float
    arm_moment: float
    gravity: float
    platform_mass: float
    S_bb: float
    S_bc: float
    S_cc: float

    @classmethod
    def of(cls, robot: Robot, rods: bool) -> "_Model":
        inertia = require_inertia(robot)
        points = [(2.0 * inertia.forearm_mass, 0.5, 0.5),
                  (2.0 * inertia.forearm_mass * robot.Lf**2 / 12.0, -1.0 / robot.Lf, 1.0 / robot.Lf)]
        if rods:
            points += [(inertia.rod_mass, 1.0 - d / robot.Lf, d / robot.Lf) for d in (robot.d1, robot.d2)]
        S = lambda f: float(sum(mu * f(b, c) for mu, b, c in points))  # noqa: E731
        return cls(e_r=robot.e_r, a=robot.a, r_eff=robot.r_eff, L=robot.L, Lf=robot.Lf,
                   arm_inertia=inertia.arm_inertia, arm_moment=inertia.arm_mass * inertia.arm_com,
                   gravity=inertia.gravity, platform_mass=inertia.platform_mass,
                   S_bb=S(lambda b, c: b * b), S_bc=S(lambda b, c: b * c), S_cc=S(lambda b, c: c * c))


def _forward_kinematics(model, theta: np.ndarray) -> np.ndarray:
    """P (n, 3) for theta (n, 3) (``model``: a ``_Model`` or a ``Robot``): the lower intersection of the
    spheres |P - k_i| = Lf about k_i = b_i - r cos(delta) e_r,i (``kinematics.forward_kinematics``,
    vectorised over the states). NaN where there is no assembly."""
    c, s = np.cos(theta)[..., None], np.sin(theta)[..., None]
    k = model.a + model.L * (c * model.e_r - s * E_Z) - model.r_eff * model.e_r  # (n, 3, 3)
    # |P - k_i|^2 = Lf^2, pairwise differences: 2 (k_j - k_0) . P = |k_j|^2 - |k_0|^2, j = 1, 2
    rows = 2.0 * (k[:, 1:] - k[:, :1])  # (n, 2, 3)
    sq = np.sum(k * k, axis=-1)
    rhs = sq[:, 1:] - sq[:, :1]
    normal = np.cross(rows[:, 0], rows[:, 1])
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    # the point of the line nearest the origin: p0 = rows' (rows rows')^-1 rhs
    gram = np.einsum("nix,njx->nij", rows, rows)
    p0 = np.einsum("nix,ni->nx", rows, np.linalg.solve(gram, rhs[..., None])[..., 0])
    g = p0 - k[:, 0]
    b = np.einsum("nx,nx->n", g, normal)
    disc = b * b - (np.einsum("nx,nx->n", g, g) - model.Lf**2)
    with np.errstate(invalid="ignore"):
        root = np.sqrt(disc)
    # of p0 + s normal, s = -b -/+ root: the one with the smaller z
    sign = np.where(normal[:, 2] >= 0.0, -1.0, 1.0)
    return p0 + ((-b + sign * root)[:, None]) * normal


def _terms(model: _Model, theta: np.ndarray, omega: np.ndarray | None):
    """M (n, 3, 3), h (n, 3) (None without omega) and P (n, 3) for states (n, 3), with the workspace checks.

    The platform's velocity Jacobian G = J_P^-1 diag(J_theta) (rows of J_P the forearm vectors d_i,
    J_theta,i = d_i . db_i/dtheta_i) and its acceleration at alpha = 0, A_v = J_P^-1 w with
    w_i = omega_i^2 d_i . d2b_i + |db_i omega_i - V|^2 (``dynamics``). Then, with q_i = d2b_i omega_i^2 + g e_z
    and r = A_v + g e_z the accelerations at alpha = 0 of the arm tip and the platform minus gravity
    (``_Model``),

        M = diag(I_arm + S_bb L^2) + S_bc (E + E') + (3 S_cc + m_p) G'G,   row i of E: db_i' G,
        h_i = db_i . (S_bb q_i + S_bc r) - m_arm c_arm g cos(theta_i),   h += G' (S_bc sum_i q_i + (3 S_cc + m_p) r).
    """
    P = _forward_kinematics(model, theta)
    c, s = np.cos(theta)[..., None], np.sin(theta)[..., None]
    db = model.L * (-s * model.e_r - c * E_Z)  # (n, 3, 3) [state, chain, xyz]
    d2b = model.L * (-c * model.e_r + s * E_Z)
    tip = model.a + model.L * (c * model.e_r - s * E_Z)
    d = tip - (P[:, None, :] + model.r_eff * model.e_r)
    J_theta = np.einsum("nix,nix->ni", d, db)
    bad = ~(J_theta < -SINGULAR_TOLERANCE * model.L * model.Lf)  # NaN (no assembly) included
    if bad.any():
        k, i = np.argwhere(bad)[0]
        why = "has no assembly" if not np.isfinite(P[k]).all() else \
            f"puts chain {i + 1} at or past its aligned arm-forearm pose (the elbow-out branch's boundary)"
        raise UnreachableError(f"arm angles ({', '.join(f'{x:.4f}' for x in np.degrees(theta[k]))}) deg leave "
                               f"the workspace: the state {why}")
    try:
        G = np.linalg.solve(d, np.eye(3) * J_theta[:, None, :])  # (n, xyz, chain)
    except np.linalg.LinAlgError:
        raise UnreachableError("the forearms are coplanar (a direct singularity): M is singular") from None
    E = np.einsum("nix,nxk->nik", db, G)
    GtG = np.einsum("nxi,nxk->nik", G, G)
    m_c = 3.0 * model.S_cc + model.platform_mass
    M = (m_c * GtG + model.S_bc * (E + E.transpose(0, 2, 1))
         + (model.arm_inertia + model.S_bb * model.L**2) * np.eye(3))
    if omega is None:
        return M, None, P
    V = np.einsum("nxk,nk->nx", G, omega)
    rel = db * omega[..., None] - V[:, None, :]
    w = omega**2 * np.einsum("nix,nix->ni", d, d2b) + np.einsum("nix,nix->ni", rel, rel)
    up = model.gravity * E_Z
    r = np.linalg.solve(d, w[..., None])[..., 0] + up
    q = d2b * (omega**2)[..., None] + up
    h = (np.einsum("nix,nix->ni", db, model.S_bb * q + model.S_bc * r[:, None, :])
         - model.arm_moment * model.gravity * np.cos(theta)
         + np.einsum("nxk,nx->nk", G, model.S_bc * q.sum(axis=1) + m_c * r))
    return M, h, P


def _states(theta, omega=None):
    theta = np.asarray(theta, dtype=float)
    flat = theta.reshape(-1, 3)
    if omega is None:
        return theta.shape, flat, None
    return theta.shape, flat, np.broadcast_to(np.asarray(omega, dtype=float), theta.shape).reshape(-1, 3)


def mass_matrix(robot: Robot, theta: np.ndarray, rods: bool = True) -> np.ndarray:
    """M(theta), shape (..., 3, 3) (kg m^2): the inertia part of the reference torques is M alpha.

    Parameters
    ----------
    theta : array_like, shape (..., 3)
        Arm angles (rad) inside the workspace (UnreachableError, one line, otherwise).
    rods : bool
        Include the connecting rods' mass (as ``reference_torques``).
    """
    shape, flat, _ = _states(theta)
    M, _, _ = _terms(_Model.of(robot, rods), flat, None)
    return M.reshape(*shape[:-1], 3, 3)


def bias(robot: Robot, theta: np.ndarray, omega: np.ndarray, rods: bool = True) -> np.ndarray:
    """h(theta, omega) = gravity + velocity terms, shape (..., 3) (N m): tau = M(theta) alpha + h.

    The payload is part of ``robot.inertia.platform_mass`` (``params.with_payload``).
    """
    shape, flat, omega = _states(theta, omega)
    _, h, _ = _terms(_Model.of(robot, rods), flat, omega)
    return h.reshape(shape)


def platform_positions(robot: Robot, theta: np.ndarray) -> np.ndarray:
    """P (..., 3) (m) by forward kinematics of theta (..., 3) (rad), the lower assembly; NaN where there
    is none."""
    shape, flat, _ = _states(theta)
    return _forward_kinematics(robot, flat).reshape(shape)


def potential_energy(robot: Robot, theta: np.ndarray, P: np.ndarray, rods: bool = True) -> np.ndarray:
    """U (J), shape (...), of the mass model at arm angles theta and platform P (..., 3), zero at z = 0.

    The bodies as in ``dynamics``: the arm's centre of mass at ``arm_com`` along it, two uniform forearms
    per chain (centre of mass at the middle; both upper ends at the height of the arm tip, both lower ends at
    the platform's: the +/- Lr/2 offsets are horizontal), the rods at d/Lf along the forearms, the platform
    a point mass at P.
    """
    inertia = require_inertia(robot)
    theta = np.asarray(theta, dtype=float)
    z_a = robot.a[:, 2]
    z_b = z_a - robot.L * np.sin(theta)
    z_com = z_a - inertia.arm_com * np.sin(theta)
    z_P = np.asarray(P, dtype=float)[..., 2:3]
    U = inertia.arm_mass * z_com + 2.0 * inertia.forearm_mass * 0.5 * (z_b + z_P)
    if rods:
        for d_rod in (robot.d1, robot.d2):
            lam = d_rod / robot.Lf
            U = U + inertia.rod_mass * ((1.0 - lam) * z_b + lam * z_P)
    return inertia.gravity * (np.sum(U, axis=-1) + inertia.platform_mass * z_P[..., 0])


def kinetic_energy(M: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """T = omega' M omega / 2 (J), shape (...)."""
    return 0.5 * np.einsum("...i,...ij,...j->...", omega, M, omega)


# ---------------------------------------------------------------------------------------------------------
# The same M, h for one state, compiled (the integrator's inner loop)
# ---------------------------------------------------------------------------------------------------------
#: Status codes of the compiled kernels (0: fine).
_NO_ASSEMBLY, _ALIGNED, _COPLANAR, _NOT_DEFINITE, _NON_FINITE = 1, 2, 3, 4, 5
_WHY = {_NO_ASSEMBLY: "the state has no assembly (the arms cannot close the loops)",
        _ALIGNED: "a chain reaches its aligned arm-forearm pose (the elbow-out branch's boundary)",
        _COPLANAR: "the forearms are coplanar (a direct singularity)",
        _NOT_DEFINITE: "the mass matrix is not positive definite",
        _NON_FINITE: "non-finite accelerations"}


def _kernel_parameters(model: _Model) -> tuple:
    """The model in the kernels' order: arrays e_r, a, then the scalars."""
    return (np.ascontiguousarray(model.e_r), np.ascontiguousarray(model.a),
            np.array([model.r_eff, model.L, model.Lf, SINGULAR_TOLERANCE * model.L * model.Lf,
                      model.arm_inertia, model.arm_moment, model.gravity, model.platform_mass,
                      model.S_bb, model.S_bc, model.S_cc]))


@njit(cache=True)
def _inverse3(m, out):
    """out = m^-1 for a 3x3 m by cofactors; returns the determinant (0: singular, out undefined)."""
    c00 = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
    c01 = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
    c02 = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
    det = m[0, 0] * c00 + m[0, 1] * c01 + m[0, 2] * c02
    if det == 0.0 or not np.isfinite(det):
        return 0.0
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]) / det
    out[1, 1] = (m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]) / det
    out[2, 1] = (m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]) / det
    out[0, 2] = (m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]) / det
    out[1, 2] = (m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]) / det
    out[2, 2] = (m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]) / det
    return det


@njit(cache=True)
def _state_kernel(e_r, a, par, theta, omega, M, h, P):
    """M (3, 3), h (3,), P (3,) of one state into the given arrays, as ``_terms``; returns a status code."""
    r_eff, L, Lf, tol = par[0], par[1], par[2], par[3]
    I_arm, moment, g, m_p, S_bb, S_bc, S_cc = par[4], par[5], par[6], par[7], par[8], par[9], par[10]
    tip = np.empty((3, 3))
    db = np.empty((3, 3))
    d2b = np.empty((3, 3))
    k = np.empty((3, 3))
    for i in range(3):
        c, s = np.cos(theta[i]), np.sin(theta[i])
        for x in range(3):
            ez = 1.0 if x == 2 else 0.0
            tip[i, x] = a[i, x] + L * (c * e_r[i, x] - s * ez)
            db[i, x] = L * (-s * e_r[i, x] - c * ez)
            d2b[i, x] = L * (-c * e_r[i, x] + s * ez)
            k[i, x] = tip[i, x] - r_eff * e_r[i, x]
    # forward kinematics: the lower intersection of the spheres |P - k_i| = Lf
    r1 = 2.0 * (k[1] - k[0])
    r2 = 2.0 * (k[2] - k[0])
    q0 = k[0, 0] ** 2 + k[0, 1] ** 2 + k[0, 2] ** 2
    b1 = k[1, 0] ** 2 + k[1, 1] ** 2 + k[1, 2] ** 2 - q0
    b2 = k[2, 0] ** 2 + k[2, 1] ** 2 + k[2, 2] ** 2 - q0
    nrm = np.array([r1[1] * r2[2] - r1[2] * r2[1], r1[2] * r2[0] - r1[0] * r2[2], r1[0] * r2[1] - r1[1] * r2[0]])
    nrm /= np.sqrt(nrm[0] ** 2 + nrm[1] ** 2 + nrm[2] ** 2)
    g11, g12, g22 = r1 @ r1, r1 @ r2, r2 @ r2
    det = g11 * g22 - g12 * g12
    l1 = (g22 * b1 - g12 * b2) / det
    l2 = (g11 * b2 - g12 * b1) / det
    p0 = l1 * r1 + l2 * r2
    gv = p0 - k[0]
    bb = gv @ nrm
    disc = bb * bb - (gv @ gv - Lf * Lf)
    if not disc >= 0.0:
        return _NO_ASSEMBLY
    sign = -1.0 if nrm[2] >= 0.0 else 1.0
    sroot = -bb + sign * np.sqrt(disc)
    for x in range(3):
        P[x] = p0[x] + sroot * nrm[x]
    d = np.empty((3, 3))
    J_theta = np.empty(3)
    for i in range(3):
        for x in range(3):
            d[i, x] = tip[i, x] - (P[x] + r_eff * e_r[i, x])
        J_theta[i] = d[i] @ db[i]
        if not J_theta[i] < -tol:
            return _ALIGNED
    d_inv = np.empty((3, 3))
    if _inverse3(d, d_inv) == 0.0:
        return _COPLANAR
    G = np.empty((3, 3))  # [xyz, chain]
    for x in range(3):
        for j in range(3):
            G[x, j] = d_inv[x, j] * J_theta[j]
    m_c = 3.0 * S_cc + m_p
    for i in range(3):
        for j in range(3):
            gtg = G[0, i] * G[0, j] + G[1, i] * G[1, j] + G[2, i] * G[2, j]
            e_ij = db[i, 0] * G[0, j] + db[i, 1] * G[1, j] + db[i, 2] * G[2, j]
            e_ji = db[j, 0] * G[0, i] + db[j, 1] * G[1, i] + db[j, 2] * G[2, i]
            M[i, j] = m_c * gtg + S_bc * (e_ij + e_ji)
        M[i, i] += I_arm + S_bb * L * L
    V = G @ omega
    w = np.empty(3)
    for i in range(3):
        rel = db[i] * omega[i] - V
        w[i] = omega[i] ** 2 * (d[i] @ d2b[i]) + rel @ rel
    r = d_inv @ w
    r[2] += g
    q_sum = np.zeros(3)
    for i in range(3):
        q = d2b[i] * omega[i] ** 2
        q[2] += g
        q_sum += q
        h[i] = db[i] @ (S_bb * q + S_bc * r) - moment * g * np.cos(theta[i])
    force = S_bc * q_sum + m_c * r
    for j in range(3):
        h[j] += G[0, j] * force[0] + G[1, j] * force[1] + G[2, j] * force[2]
    return 0


@njit(cache=True)
def _rate_kernel(e_r, a, par, y, tau, dy, M, h, P, M_inv):
    """dy = (omega, alpha, tau . omega) for y = (theta, omega, W); returns a status code."""
    theta, omega = y[0:3], y[3:6]
    status = _state_kernel(e_r, a, par, theta, omega, M, h, P)
    if status != 0:
        return status
    # positive definite (Sylvester: the leading minors) before the solve
    if not (M[0, 0] > 0.0 and M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0] > 0.0 and _inverse3(M, M_inv) > 0.0):
        return _NOT_DEFINITE
    alpha = M_inv @ (tau - h)
    for i in range(3):
        dy[i] = omega[i]
        dy[3 + i] = alpha[i]
    dy[6] = tau @ omega
    if not np.isfinite(dy).all():
        return _NON_FINITE
    return 0


@njit(cache=True)
def _rk4_kernel(e_r, a, par, nodes, steps, tau, y0, out):
    """Classical RK4 over the pieces between ``nodes``, ``steps[k]`` equal steps on piece k, the torque at
    every step's start, middle and end given in ``tau`` (n_steps, 3, 3). States at the nodes into ``out``.
    Returns (status, index of the failing step or -1, evaluations)."""
    M, M_inv = np.empty((3, 3)), np.empty((3, 3))
    h_, P = np.empty(3), np.empty(3)
    k1, k2, k3, k4 = np.empty(7), np.empty(7), np.empty(7), np.empty(7)
    y = y0.copy()
    out[0] = y
    j = 0
    count = 0
    for piece in range(len(steps)):
        hstep = (nodes[piece + 1] - nodes[piece]) / steps[piece]
        for _ in range(steps[piece]):
            s = _rate_kernel(e_r, a, par, y, tau[j, 0], k1, M, h_, P, M_inv)
            if s == 0:
                s = _rate_kernel(e_r, a, par, y + 0.5 * hstep * k1, tau[j, 1], k2, M, h_, P, M_inv)
            if s == 0:
                s = _rate_kernel(e_r, a, par, y + 0.5 * hstep * k2, tau[j, 1], k3, M, h_, P, M_inv)
            if s == 0:
                s = _rate_kernel(e_r, a, par, y + hstep * k3, tau[j, 2], k4, M, h_, P, M_inv)
            count += 4
            if s != 0:
                return s, j, count
            y = y + (hstep / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            j += 1
        out[piece + 1] = y
    return 0, -1, count


# ---------------------------------------------------------------------------------------------------------
# The integrator
# ---------------------------------------------------------------------------------------------------------
class _Dynamics:
    """The accelerations of a state, alpha = M^-1 (tau - h), counting the evaluations of M and h."""

    def __init__(self, robot: Robot, rods: bool):
        self.model = _Model.of(robot, rods)
        self.count = 0

    def accelerations(self, t: float, theta: np.ndarray, omega: np.ndarray, tau: np.ndarray):
        """alpha (3,), M (3, 3), P (3,) at one state under torque tau (3,)."""
        self.count += 1
        M, h, P = _terms(self.model, theta[None], omega[None])
        try:
            factor = np.linalg.cholesky(M[0])
        except np.linalg.LinAlgError:
            raise UnreachableError(f"mass matrix not positive definite at t = {t:.6f} s, theta = "
                                   f"({', '.join(f'{x:.4f}' for x in np.degrees(theta))}) deg") from None
        alpha = np.linalg.solve(factor.T, np.linalg.solve(factor, tau - h[0]))
        if not np.isfinite(alpha).all():
            raise UnreachableError(f"non-finite arm accelerations at t = {t:.6f} s (torque {tau.tolist()} N m)")
        return alpha, M[0], P[0]

    def rate(self, t: float, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """y' for y = (theta, omega, W): (omega, alpha, tau . omega)."""
        theta, omega = y[:3], y[3:6]
        alpha, _, _ = self.accelerations(t, theta, omega, tau)
        return np.concatenate([omega, alpha, [tau @ omega]])


def _nodes(t_out: np.ndarray, breaks) -> np.ndarray:
    """The output times and the breaks strictly inside them, sorted (a break within 1e-12 s of an output
    time is that time)."""
    inner = [b for b in np.asarray(breaks if breaks is not None else [], dtype=float).ravel()
             if t_out[0] < b < t_out[-1] and np.min(np.abs(t_out - b)) > 1e-12]
    return np.unique(np.concatenate([t_out, inner]))


def _steps_per_piece(nodes: np.ndarray, step: float, even: bool) -> np.ndarray:
    """Whole number of RK4 steps of each piece between nodes, the step shortened to fit (even: a number
    divisible by 2, so that the coarse run of the estimate takes exactly twice the step)."""
    lengths = np.diff(nodes)
    if even:
        return 2 * np.maximum(1, np.ceil(lengths / (2.0 * step) - 1e-9).astype(int))
    return np.maximum(1, np.ceil(lengths / step - 1e-9).astype(int))


def _stage_times(nodes: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Where every RK4 step reads the torque, shape (n_steps, 3) (s): its start, middle and end, the start
    and end moved inward by ``ONE_SIDED`` of the step, so that a torque that jumps at a node (a corner of
    the trapezoid law) is read from the side of the step that is integrated (a one-sided limit; the shift
    changes a smooth torque by tau' 1e-9 h, far below the method's error)."""
    times = []
    for t_a, t_b, m in zip(nodes[:-1], nodes[1:], steps, strict=True):
        h = (t_b - t_a) / m
        start = t_a + h * np.arange(m)
        times.append(np.stack([start + ONE_SIDED * h, start + 0.5 * h, start + (1.0 - ONE_SIDED) * h], axis=1))
    return np.concatenate(times)


def _rk4(f: _Dynamics, nodes: np.ndarray, steps: np.ndarray, y0: np.ndarray, tau_of_t) -> np.ndarray:
    """States at ``nodes`` by classical RK4 with ``steps[k]`` equal steps on piece k (compiled,
    ``_rk4_kernel``). The torque is asked for once, at every stage time, in one vectorised call."""
    times = _stage_times(nodes, steps)
    tau = np.ascontiguousarray(np.asarray(tau_of_t(times.ravel()), dtype=float).reshape(len(times), 3, 3))
    if not np.isfinite(tau).all():
        raise ParameterError("the applied torques are not finite")
    out = np.empty((len(nodes), len(y0)))
    status, j, count = _rk4_kernel(*_kernel_parameters(f.model), np.asarray(nodes, dtype=float),
                                   np.asarray(steps, dtype=np.int64), tau, np.asarray(y0, dtype=float), out)
    f.count += count
    if status != 0:
        raise UnreachableError(f"forward dynamics stopped at t = {times[j, 0]:.6f} s: {_WHY[status]}")
    return out


def _dop853(f: _Dynamics, nodes: np.ndarray, pieces: np.ndarray, y0: np.ndarray, tau_of_t, rtol: float,
            atol: float) -> np.ndarray:
    """States at ``nodes`` by DOP853, restarted at every break (``pieces``: the node indices of the breaks
    and the two ends), so that no step straddles a kink of the torque."""
    from scipy.integrate import solve_ivp

    def rate(t, y):
        return f.rate(t, y, np.asarray(tau_of_t(np.array([t])), dtype=float).reshape(3))

    out = np.empty((len(nodes), len(y0)))
    out[0] = y = np.array(y0, dtype=float)
    for a, b in zip(pieces[:-1], pieces[1:], strict=True):
        solution = solve_ivp(rate, (nodes[a], nodes[b]), y, method="DOP853", t_eval=nodes[a:b + 1],
                             rtol=rtol, atol=atol)
        if not solution.success:
            raise UnreachableError(f"DOP853 failed between t = {nodes[a]:.6f} and {nodes[b]:.6f} s: "
                                   f"{solution.message}")
        out[a:b + 1] = solution.y.T
        y = out[b]
    return out


def forward(robot: Robot, tau_of_t: Callable[[np.ndarray], np.ndarray], t_span: tuple[float, float],
            theta0: np.ndarray, omega0: np.ndarray, options: ForwardOptions | None = None,
            t_eval: np.ndarray | None = None, breaks=None, rods: bool = True) -> ForwardResult:
    """Integrate M(theta) alpha + h(theta, omega) = tau(t) from (theta0, omega0) over ``t_span``.

    Parameters
    ----------
    robot : Robot
        With a mass model.
    tau_of_t : callable
        tau(t) for an array of times t (m,) (s), returning (m, 3) actuator torques (N m). ``rk4`` calls it
        once with every stage time; ``DOP853`` with one time at a time.
    t_span : (float, float)
        Start and end time (s).
    theta0, omega0 : array_like, shape (3,)
        Initial arm angles (rad) and rates (rad/s).
    options : ForwardOptions, optional
    t_eval : array_like, shape (n,), optional
        Output times, increasing, from t_span[0] to t_span[1] (default: the two ends).
    breaks : array_like, optional
        Times where tau(t) is not smooth (a segment end of a path, a corner of a trapezoidal law): every
        step ends on them (a step across a kink of the input would lose the method's order there).
    rods : bool
        Include the connecting rods' mass.

    Returns
    -------
    ForwardResult
        Raises UnreachableError (one line) if a state leaves the workspace or M is singular.
    """
    options = options or ForwardOptions()
    require_inertia(robot)
    t0, t1 = (float(x) for x in t_span)
    t_out = np.array([t0, t1] if t_eval is None else t_eval, dtype=float)
    if not (np.isfinite(t_out).all() and t1 > t0 and np.all(np.diff(t_out) > 0)
            and t_out[0] == t0 and t_out[-1] == t1):
        raise ParameterError(f"forward: output times must increase from {t0} to {t1} s")
    theta0 = np.asarray(theta0, dtype=float).reshape(3)
    omega0 = np.asarray(omega0, dtype=float).reshape(3)
    y0 = np.concatenate([theta0, omega0, [0.0]])
    f = _Dynamics(robot, rods)
    nodes = _nodes(t_out, breaks)
    is_output = np.isin(nodes, t_out)
    if options.method == "rk4":
        steps = _steps_per_piece(nodes, options.step, even=options.estimate)
        y = _rk4(f, nodes, steps, y0, tau_of_t)
        y_coarse = _rk4(f, nodes, steps // 2, y0, tau_of_t) if options.estimate else None
        divisor = 15.0  # step halving: the error of y_h is (y_h - y_2h) / (2^4 - 1) for a global h^4 error
        solver = {"steps": int(steps.sum()), "max_step": float(np.max(np.diff(nodes) / steps))}
    else:
        inner = np.asarray(breaks if breaks is not None else [], dtype=float).ravel()
        at_break = np.array([np.min(np.abs(inner - t), initial=np.inf) <= 1e-12 for t in nodes])
        pieces = np.union1d(np.flatnonzero(at_break), [0, len(nodes) - 1])
        y = _dop853(f, nodes, pieces, y0, tau_of_t, options.rtol, options.atol)
        y_coarse = (_dop853(f, nodes, pieces, y0, tau_of_t, options.rtol * options.estimate_factor,
                            options.atol * options.estimate_factor) if options.estimate else None)
        divisor = 1.0  # the looser run's difference as it is: an over-estimate
        solver = {}
    y = y[is_output]
    theta, omega, work = y[:, :3], y[:, 3:6], y[:, 6]
    tau = np.asarray(tau_of_t(t_out), dtype=float).reshape(len(t_out), 3)
    alpha, M, P = _outputs(f.model, theta, omega, tau)
    f.count += len(t_out) * (2 if y_coarse is not None else 1)  # the outputs' evaluations
    if y_coarse is not None:
        y_coarse = y_coarse[is_output]
        error = np.abs(y - y_coarse) / divisor
        error_theta, error_omega = error[:, :3], error[:, 3:6]
        error_alpha = np.abs(alpha - _outputs(f.model, y_coarse[:, :3], y_coarse[:, 3:6], tau)[0]) / divisor
    else:
        error_theta = error_omega = error_alpha = np.full((len(t_out), 3), np.nan)
    energy = kinetic_energy(M, omega) + potential_energy(robot, theta, P, rods)
    return ForwardResult(t=t_out, theta=theta, omega=omega, alpha=alpha, P=P, tau=tau, success=True,
                         message="", n_evaluations=f.count, error_theta=error_theta, error_omega=error_omega,
                         error_alpha=error_alpha, energy_error=energy - energy[0] - work, energy=energy,
                         work=work, options={**options.record(), **solver})


def _outputs(model: _Model, theta: np.ndarray, omega: np.ndarray, tau: np.ndarray):
    """alpha = M^-1 (tau - h), M and P at states (n, 3), vectorised."""
    M, h, P = _terms(model, theta, omega)
    return np.linalg.solve(M, (tau - h)[..., None])[..., 0], M, P


# ---------------------------------------------------------------------------------------------------------
# A path's motion at any time, and the reference torques along it
# ---------------------------------------------------------------------------------------------------------
def _trapezoid_corners(label: dict) -> list[float]:
    f = float(label.get("accel_fraction", 0.0))
    return [f, 1.0 - f] if label.get("law") == "trapezoid" else []


def path_motion(trajectory: Trajectory):
    """The motion law of a generated path, evaluable at any time, and its breaks.

    Rebuilt from the trajectory's label (its kind and parameters) with the same laws as
    ``study.delta.trajectory`` (``motion_law``, ``direction``); the tests check that it reproduces the sampled
    path. A ``csv`` path (a spline through the user's samples) is refused: its law is not in the label.

    Returns
    -------
    motion : callable
        motion(t) for times t (m,) (s) -> P, V, A, each (m, 3) (m, m/s, m/s^2).
    breaks : list of float
        Times where the acceleration or its rate jumps (segment ends, trapezoid corners) (s).
    """
    label = trajectory.label
    kind = label.get("kind")
    if kind == "straight_line":
        p0 = np.asarray(label["start"], dtype=float)
        v = label["speed"] * direction(label["plan"], label["elevation"])

        def motion(t):
            t = np.asarray(t, dtype=float)[:, None]
            return p0 + t * v, np.broadcast_to(v, (len(t), 3)).copy(), np.zeros((len(t), 3))
        return motion, []
    if kind == "line":
        p0 = np.asarray(label["start"], dtype=float)
        u = direction(label["plan"], label["elevation"])
        D, T, law = label["distance"], label["duration"], label["law"]
        f = label.get("accel_fraction", TRAPEZOID_ACCEL_FRACTION)

        def motion(t):
            s, ds, dds = motion_law(law, np.asarray(t, dtype=float) / T, f)
            return p0 + (D * s)[:, None] * u, (D / T * ds)[:, None] * u, (D / T**2 * dds)[:, None] * u
        return motion, [c * T for c in _trapezoid_corners(label)]
    if kind == "cycle":
        p0 = np.asarray(label["start"], dtype=float)
        plan, height, width = label["plan"], label["cycle_height"], label["cycle_width"]
        law, f = label["law"], label.get("accel_fraction", TRAPEZOID_ACCEL_FRACTION)
        u = np.array([math.cos(plan), math.sin(plan), 0.0])
        moves = np.array([height * E_Z, width * u, -height * E_Z, height * E_Z, -width * u, -height * E_Z])
        lengths = np.array([height, width, height, height, width, height])
        seg_T = np.asarray(label["segment_durations"], dtype=float)
        seg_start = np.concatenate([[0.0], np.cumsum(seg_T)[:-1]])
        corners = p0 + np.concatenate([np.zeros((1, 3)), np.cumsum(moves, axis=0)[:-1]])

        def motion(t):
            t = np.asarray(t, dtype=float)
            k = np.clip(np.searchsorted(seg_start, t, side="right") - 1, 0, 5)
            s, ds, dds = motion_law(law, (t - seg_start[k]) / seg_T[k], f)
            unit = moves[k] / lengths[k, None]
            return (corners[k] + (lengths[k] * s)[:, None] * unit, (lengths[k] / seg_T[k] * ds)[:, None] * unit,
                    (lengths[k] / seg_T[k] ** 2 * dds)[:, None] * unit)
        breaks = [float(x) for x in seg_start[1:]]
        breaks += [float(a + c * T) for a, T in zip(seg_start, seg_T, strict=True) for c in _trapezoid_corners(label)]
        return motion, sorted(breaks)
    raise ParameterError(f"forward dynamics needs a path whose law can be evaluated at any time (a line or the "
                         f"cycle), not a {kind or 'unlabelled'} path")


def reference_motion(robot: Robot, P: np.ndarray, V: np.ndarray, A: np.ndarray):
    """theta, omega, alpha (n, 3) of platform motion P, V, A (n, 3) in closed form (the elbow-out branch)."""
    theta = inverse_kinematics(robot, P)
    omega = arm_rates(robot, P, theta, V)
    return theta, omega, arm_accelerations(robot, P, theta, omega, V, A)


class PathTorque:
    """tau(t): the reference torques of the mass model along a path's motion law, at any times (the
    ``--torque reference`` of ``delta-study simulate``).

    ``tau = reference_torques(P(t), V(t), A(t), theta, omega, alpha)`` with theta, omega, alpha in closed
    form from the law evaluated at t (``path_motion``): no interpolation between samples. ``breaks`` are
    the law's.
    """

    label = "reference"

    def __init__(self, robot: Robot, trajectory: Trajectory, rods: bool = True):
        self.robot, self.rods = robot, rods
        self.motion, self.breaks = path_motion(trajectory)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        P, V, A = self.motion(np.atleast_1d(np.asarray(t, dtype=float)))
        theta, omega, alpha = reference_motion(self.robot, P, V, A)
        return reference_torques(self.robot, P, V, A, theta, omega, alpha, rods=self.rods).tau


def start_state(robot: Robot, trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """theta0, omega0 (3,) of a path's first sample, in closed form (the forward runs' initial state)."""
    theta, omega, _ = reference_motion(robot, trajectory.position[:1], trajectory.velocity[:1],
                                       trajectory.acceleration[:1])
    return theta[0], omega[0]


def forward_along(robot: Robot, trajectory: Trajectory, options: ForwardOptions | None = None,
                  rods: bool = True) -> ForwardResult:
    """The reference forward dynamics driven by the reference torques along a path (``PathTorque``: the
    law evaluated at every stage time, no interpolation) or by ``options.torque``, from the path's start at
    its initial rates, output at the path's samples."""
    options = options or ForwardOptions()
    torque = options.torque if options.torque is not None else PathTorque(robot, trajectory, rods=rods)
    theta0, omega0 = start_state(robot, trajectory)
    t = trajectory.t
    return forward(robot, torque, (t[0], t[-1]), theta0, omega0, options, t_eval=t, breaks=torque.breaks,
                   rods=rods)


def estimate_status(error_theta: np.ndarray, error_omega: np.ndarray, error_alpha: np.ndarray,
                    omega: np.ndarray, alpha: np.ndarray, accuracy, what: str) -> tuple[str, str]:
    """Status and one-line message of a forward run from its own error estimate against the stated
    ``accuracy`` (``Accuracy``: abs_theta, rel_omega, rel_alpha; the peaks are the run's own)."""
    def of_peak(error, value):
        # per chain: the largest error over the run's own peak (a chain at rest with no error: 0)
        error, peak = np.max(error, axis=0), np.max(np.abs(value), axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return float(np.max(np.where(error == 0.0, 0.0, error / peak)))

    checks = []
    if accuracy.abs_theta is not None:
        checks.append(("theta", float(np.max(error_theta)), accuracy.abs_theta, "rad"))
    if accuracy.rel_omega is not None:
        checks.append(("omega", of_peak(error_omega, omega), accuracy.rel_omega, "of peak"))
    if accuracy.rel_alpha is not None:
        checks.append(("alpha", of_peak(error_alpha, alpha), accuracy.rel_alpha, "of peak"))
    for name, value, bound, unit in checks:
        if not np.isfinite(value):
            return "non-finite", f"{what}: the error estimate of {name} is not finite"
        if value > bound:
            return "inaccurate", f"{what}: estimated {name} error {value:.2g} {unit} > the stated {bound:g}"
    return "ok", ""


def torque_label(torque) -> str:
    """How a forward run's torque source names itself (``reference`` when none is given)."""
    return "reference" if torque is None else str(getattr(torque, "label", type(torque).__name__))


#: Largest torque file read (bytes): a row "t,tau1,tau2,tau3" of full-precision floats is ~80 bytes, so
#: 32 MiB holds ~400 000 rows (a tidy run output, one row per chain, ~130 000 samples).
TORQUE_MAX_BYTES = 32 * 2**20


class TableTorque:
    """tau(t) from samples (t_k, tau_k): linear between them (a torque file gives nothing finer), every
    sample time a break (the steps end there, so each step integrates one linear piece), refused outside
    [t_0, t_last] (no extrapolation)."""

    def __init__(self, t: np.ndarray, tau: np.ndarray, label: str = "table"):
        self.t = np.asarray(t, dtype=float)
        self.tau = np.asarray(tau, dtype=float)
        self.breaks = list(self.t[1:-1])
        self.label = label

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        slack = 1e-9 * (self.t[-1] - self.t[0])
        if t.min() < self.t[0] - slack or t.max() > self.t[-1] + slack:
            raise ParameterError(f"torque {self.label} covers t = {self.t[0]:g} .. {self.t[-1]:g} s, not "
                                 f"{t.min():g} .. {t.max():g} s (no extrapolation)")
        return np.stack([np.interp(t, self.t, self.tau[:, i]) for i in range(3)], axis=1)


def read_torque_csv(path: str, max_bytes: int = TORQUE_MAX_BYTES) -> TableTorque:
    """A torque file: a CSV with a header and either the columns t, tau1, tau2, tau3 (s, N m; one row per
    sample) or the columns t, chain, tau of a ``delta-study run`` output (one row per sample and chain
    1..3). t strictly increasing, every value finite, at least 2 samples; a one-line ParameterError naming
    the file otherwise."""
    import csv
    import io as _io

    from study.io import read_bounded_text

    text = read_bounded_text(path, "torque file", max_bytes)
    rows = [row for row in csv.reader(_io.StringIO(text)) if row and any(cell.strip() for cell in row)]
    if not rows:
        raise ParameterError(f"torque file {path!r} is empty (need a header t,tau1,tau2,tau3 and samples)")
    header = [cell.strip().lower() for cell in rows[0]]
    wide = all(c in header for c in ("t", "tau1", "tau2", "tau3"))
    tidy = all(c in header for c in ("t", "chain", "tau"))
    if not (wide or tidy):
        raise ParameterError(f"torque file {path!r} needs the columns t,tau1,tau2,tau3 or t,chain,tau (a run "
                             f"output), got {','.join(header)}")
    names = ("t", "tau1", "tau2", "tau3") if wide else ("t", "chain", "tau")
    columns = [header.index(c) for c in names]
    values = np.empty((len(rows) - 1, len(names)))
    for k, row in enumerate(rows[1:]):
        try:
            values[k] = [float(row[j]) for j in columns]
        except (IndexError, ValueError):
            raise ParameterError(f"torque file {path!r} line {k + 2}: a value is missing or not a number") from None
        if not np.isfinite(values[k]).all():
            raise ParameterError(f"torque file {path!r} line {k + 2} has a NaN or infinite value")
    if wide:
        t, tau = values[:, 0], values[:, 1:4]
    else:
        chains = np.tile([1.0, 2.0, 3.0], len(values) // 3)
        ordered = len(values) % 3 == 0 and np.array_equal(values[:, 1], chains)
        same_t = np.all(values[0::3, 0] == values[1::3, 0]) and np.all(values[0::3, 0] == values[2::3, 0])
        if not (ordered and same_t):
            raise ParameterError(f"torque file {path!r}: a run output needs chains 1, 2, 3 at every t, in order")
        t, tau = values[0::3, 0], values[:, 2].reshape(-1, 3)
    if len(t) < 2:
        raise ParameterError(f"torque file {path!r} has {len(t)} samples, fewer than 2")
    if not np.all(np.diff(t) > 0):
        k = int(np.argmax(~(np.diff(t) > 0)))
        raise ParameterError(f"torque file {path!r}: t is not strictly increasing after t = {t[k]:g} s")
    return TableTorque(t, tau, label=f"file {path}")
