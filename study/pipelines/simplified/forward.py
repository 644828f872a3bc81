"""``simplified:mode=forward``: the paper's absolute-coordinate model with its masses, used as a forward model.

The state is the three arm angles theta and rates omega (3 dof). At every evaluation the model itself
supplies the rest:

- **Positions.** Newton on the model's 66 equations with the arms driven instead of the platform: the 63
  non-driving rows C(q) = 0 (``model.py``: ground, revolute joints, spherical joints, FLARM spin rows) and
  three arm rows psi_i + theta_i = 0 in place of C_in (the arms' third 3-1-3 angle is psi_i = -theta_i,
  section 5; the rows are linear, so they are set exactly and every Newton step keeps them). The step is
  the full 66 x 66 Newton step solved by blocks with the kinematic solver's own factorization of C_qd
  (``compiled``: the block elimination, the platform position P the independent coordinates): with
  y = C_qd^-1 C, X = -C_qd^-1 C_qi (63 x 3, the platform-driven velocity Jacobian) and H = -X[psi] (3 x 3:
  arm rates per platform velocity, omega = H V), the arm rows give dP = -H^-1 y[psi] and the dependent
  coordinates move by -y + X dP. The start is the last evaluation's q plus N dtheta (first order); the
  factorization is the last one's while it contracts (modified Newton, renewed as the kinematic solver
  renews it); a fresh one at the converged q gives X, H, N.
- **Velocities.** qdot = N omega, N = [X H^-1; H^-1] (dependent rows, then the platform's): the columns of
  the velocity solution for unit arm rates, from the same Jacobian.
- **Accelerations at zero arm acceleration.** C_qd qddot_d = gamma - C_qi A_P with the arm rows'
  psi_ddot = 0: qddot0 = a0 + X A_P, a0 = C_qd^-1 gamma, A_P = H^-1 a0[psi] (the same factors).
- **Reduced equations.** Projected on N (C_q N = 0 removes the 63 rows' multipliers; tau is applied):
  M_r alpha = tau - h_r, M_r = N' M N, h_r = -N' r0, r0 = Q_e + Q_v - M qddot0 (``dynamics``' Newton-Euler
  form, evaluated by virtual power here: N' r = sum over bodies v_c,k . F + w_k . N_b, with F and N_b the
  body's applied-minus-inertia force and moment about its centre of mass, v_c,k and w_k its velocity and
  angular velocity for a unit rate of arm k; M_r[k, l] = sum m v_c,k . v_c,l + w_k . J w_l). The torques
  enter as B N = I: the generalised force of tau_i e_t on arm i's angles is B' tau, and e_t . omega_arm per
  unit arm rate is 1 (the arm's first two angles do not move). The forearms' spin and the platform's angles
  carry no inertia, so the 66 x 66 M is singular (rank 48: the arms' and forearms' transverse rotations,
  every body's translation); the reduction never inverts M, only the 3 x 3 M_r, which is positive definite
  because the arms carry inertia about their axes (measured cond(M_r) on the cycle: README.md).
- **The workspace.** A state past the elbow-out branch's boundary (the reference's criterion
  d_i . db_i/dtheta_i < -1e-6 L Lf, with d_i along the model's forearm axis) stops the run with one line
  (UnreachableError), as the reference's forward dynamics stops; so does a state without an assembly (Newton
  fails there). A Newton that does not converge otherwise, a singular C_qd or H, or an M_r that is not
  positive definite: SolverError, one line, no result.

Everything per evaluation is compiled (numba, cached on disk; the first run in a fresh clone compiles for
~30 s of CPU), calling the block solver's kernels (``compiled._evaluate_and_factorize``, ``_solve``, ``_gamma``,
``_constraint_values``, ``_rotations``) and the mass model of ``dynamics.build_mass_model`` (rod_mass=lumped:
the reference's mass model, exactly).

Integration: classical RK4 at a fixed step with the steps ending on the law's breaks, tau read at every
stage time (``study.delta.forward``: ``_nodes``, ``_steps_per_piece``, ``_stage_times``), the actuators'
work W = int tau . omega dt as a seventh state (the energy balance E - E0 - W), and the step-halving
estimate |y_h - y_2h| / 15 for the status (``estimate_status``); a run that misses the stated accuracy is
repeated at half the step (``max_halvings``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields, replace

import numpy as np
from numba import njit

from study.delta.dynamics import require_inertia
from study.delta.kinematics import SINGULAR_TOLERANCE
from study.delta.forward import (PathTorque, _inverse3, _nodes, _stage_times, _steps_per_piece,
                                 estimate_status, start_state, torque_label)
from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.errors import ParameterError, SolverError, UnreachableError
from study.pipelines.result import PipelineResult
from study.pipelines.simplified import compiled as cb
from study.pipelines.simplified import dynamics as mbs_dynamics
from study.pipelines.simplified import model as mbs
from study.pipelines.spec import Accuracy

#: Unit roundoff of IEEE double.
EPS = float(np.finfo(float).eps)

#: What ``ok`` promises in mode=forward (the figure this model is held to; measured in README.md).
FORWARD_ACCURACY = Accuracy(abs_theta=1e-8, rel_omega=1e-7, rel_alpha=1e-6)

# Kernel status codes (0: fine)
_NOT_CONVERGED, _SINGULAR, _ARMS_SINGULAR, _NOT_DEFINITE, _NON_FINITE, _ALIGNED = 1, 2, 3, 4, 5, 6
_WHY = {_NOT_CONVERGED: "Newton on the arm-driven constraints did not converge",
        _SINGULAR: "C_qd is singular (an exactly zero pivot or a condition estimate above max_cond)",
        _ARMS_SINGULAR: "the arm-driven Jacobian is singular (H = d theta / dP: an arm and its forearms "
                        "aligned, the workspace boundary)",
        _NOT_DEFINITE: "the reduced mass matrix M_r is not positive definite",
        _NON_FINITE: "non-finite accelerations",
        _ALIGNED: "a chain reaches its aligned arm-forearm pose (the elbow-out branch's boundary)"}


@dataclass(frozen=True)
class ForwardSettings:
    """``mode=forward`` settings of pipeline ``simplified`` (SI units; measured numbers in README.md).

    Attributes
    ----------
    step : float
        Longest RK4 step (s); each piece between samples and breaks takes a whole, even number of equal
        steps (the estimate's coarse run takes twice the step). 2.5e-4 s: the reference's RK4 error at this
        step is 4.6e-10 rad on the 0.5 s cycle, 20 x inside the stated 1e-8 rad (README.md: this model's).
    estimate : bool
        Run the step-halving estimate (a second run at twice the step).
    max_halvings : int
        While the estimate misses the stated accuracy, repeat at half the step, at most this many times.
    tol_residual : float
        Newton stops when max |C| over the 63 non-driving rows is below this (m; rad; dimensionless). 1e-13:
        the coordinates are O(1 m), so C carries ~1e-16 of roundoff; a position error of 1e-13 m moves M_r
        and h_r by ~1e-13 relative, far below the integration error.
    max_iterations : int
        Newton iterations per evaluation before giving up (SolverError).
    max_frozen_iterations, min_contraction : int, float
        The factorization of the last evaluation is reused (modified Newton) for at most this many steps,
        and renewed when a step is not ``min_contraction`` times shorter than the one before (the kinematic
        solver's rule, ``solver.Options``).
    max_cond : float
        C_qd whose 1-norm condition estimate exceeds this is refused (SolverError), as ``solver.Options``.
    cond_limit : float
        Largest cond(C_qd) cond(H) (1-norm estimates) along the run for status ``ok``: every evaluation
        carries a relative roundoff ~ EPS cond, 2.2e-9 at 1e7, 45 x inside the stated 1e-7 of the peak rate
        even if it were systematic; beyond it ``ill-conditioned``.
    torque : callable or None
        tau(t) for an array of times -> (m, 3) N m, with ``breaks`` and ``label``
        (``study.delta.forward.TableTorque``); None: the reference torques along the path's law.
    """

    step: float = 2.5e-4
    estimate: bool = True
    max_halvings: int = 2
    tol_residual: float = 1e-13
    max_iterations: int = 30
    max_frozen_iterations: int = 4
    min_contraction: float = 0.1
    max_cond: float = 1e12
    cond_limit: float = 1e7
    torque: object = None

    def __post_init__(self) -> None:
        for name in ("step", "tol_residual", "min_contraction", "max_cond", "cond_limit"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0.0:
                raise ParameterError(f"simplified forward setting {name} must be a positive number, got {value!r}")
        for name in ("max_halvings", "max_iterations", "max_frozen_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ParameterError(f"simplified forward setting {name} must be a whole number >= 0, got {value!r}")

    def record(self) -> dict:
        """The settings as plain values (the torque source by its label)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "torque"}
        out["torque"] = torque_label(self.torque)
        return out

    def _array(self) -> np.ndarray:
        return np.array([self.tol_residual, self.max_iterations, self.max_frozen_iterations,
                         self.min_contraction, self.max_cond], dtype=float)


# ---------------------------------------------------------------------------------------------------------
# The compiled evaluation: q, N, M_r, h_r of one state
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Layout:
    """The model and its masses as the kernels take them."""

    geo: tuple
    psi_q: np.ndarray       # (3,) q index of each arm's third angle (psi_i = -theta_i)
    psi_pos: np.ndarray     # (3,) its position among the 63 dependent coordinates
    mass: np.ndarray        # (11,) kg
    com: np.ndarray         # (11, 3) centre of mass from the reference point, body frame (m)
    inertia: np.ndarray     # (11, 3, 3) about the centre of mass, body frame (kg m^2)
    gravity: float
    e_r: np.ndarray         # (3, 3) radial unit vector of each chain (base frame)

    @classmethod
    def of(cls, model: mbs.Model, masses: mbs_dynamics.MassModel) -> "_Layout":
        cb.check_supported(model)
        layout = cb.block_layout(model)
        psi_q = np.array([6 * mbs.arm_body(i) + 5 for i in range(3)], dtype=np.int64)
        position = np.full(mbs.N_COORDINATES, -1, dtype=np.int64)
        position[mbs.DEPENDENT] = np.arange(len(mbs.DEPENDENT))
        if any(model.sequences[mbs.arm_body(i)] != "euler313" for i in range(3)):
            raise AssertionError("the arm rows psi_i + theta_i = 0 need the arms' 3-1-3 angles")
        return cls(geo=layout.arrays(), psi_q=psi_q, psi_pos=position[psi_q],
                   mass=np.ascontiguousarray(masses.mass, dtype=float),
                   com=np.ascontiguousarray(masses.com, dtype=float),
                   inertia=np.ascontiguousarray(masses.inertia, dtype=float), gravity=float(masses.gravity),
                   e_r=np.ascontiguousarray(model.robot.e_r, dtype=float))

    def arrays(self) -> tuple:
        return (self.psi_q, self.psi_pos, self.mass, self.com, self.inertia,
                np.array([self.gravity, SINGULAR_TOLERANCE]), self.e_r)


@njit(cache=True)
def _forward_work(q0):
    """Work arrays of the arm-driven evaluation: (q, theta_last, N, X, Hinv, H, y, step, g, a0, qdot,
    qddot, b, x, flags, M_r, h_r, info); flags[0]: a previous evaluation exists (its q, theta, N are the
    predictor's), flags[1]: ``fac`` holds a factorization with its X, H^-1."""
    n, m = q0.shape[0], cb.N_CONSTRAINTS
    return (q0.copy(), np.zeros(3), np.zeros((n, 3)), np.zeros((m, 3)), np.zeros((3, 3)), np.zeros((3, 3)),
            np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(n), np.zeros(n), np.zeros(m),
            np.zeros(m), np.zeros(2, dtype=np.int64), np.zeros((3, 3)), np.zeros(3), np.zeros(6))


@njit(cache=True)
def _norm1(Mx):
    """The 1-norm (largest column sum) of a 3 x 3 matrix."""
    worst = 0.0
    for j in range(3):
        s = abs(Mx[0, j]) + abs(Mx[1, j]) + abs(Mx[2, j])
        if s > worst or s != s:
            worst = s
    return worst


@njit(cache=True)
def _factor(q, geo, lay, ws, fw, max_cond):
    """Factorize C_qd at q and form X = -C_qd^-1 C_qi, H = -X[psi], H^-1; returns (status, cond(C_qd),
    cond(H)) (1-norm estimates)."""
    fac = ws[18]
    psi_pos = lay[1]
    X, Hinv, H, b, x = fw[3], fw[4], fw[5], fw[12], fw[13]
    C_qi = geo[13]
    _, cond, ok = cb._evaluate_and_factorize(q, geo, ws, max_cond)
    if not ok:
        return _SINGULAR, cond, math.inf
    for j in range(3):
        for i in range(cb.N_CONSTRAINTS):
            b[i] = -C_qi[i, j]
        cb._solve(fac, geo, b, x)
        for i in range(cb.N_CONSTRAINTS):
            X[i, j] = x[i]
    for i in range(3):
        for j in range(3):
            H[i, j] = -X[psi_pos[i], j]
    if _inverse3(H, Hinv) == 0.0:
        return _ARMS_SINGULAR, cond, math.inf
    fw[14][1] = 1
    return 0, cond, _norm1(H) * _norm1(Hinv)


@njit(cache=True)
def _newton_arms(q, theta, geo, lay, ws, fw, opts, counts):
    """Newton on C(q) = 0 with psi_i = -theta_i (module doc): returns (status, max |C|)."""
    A, dA, E, D, F, T, T2, C = ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], ws[6], ws[7]
    frames, fac = ws[14], ws[18]
    psi_q, psi_pos = lay[0], lay[1]
    X, Hinv, y, step, flags = fw[3], fw[4], fw[6], fw[7], fw[14]
    axes, dependent = geo[0], geo[17]
    tol, max_iterations, frozen_limit, min_contraction, max_cond = (opts[0], int(opts[1]), int(opts[2]),
                                                                     opts[3], opts[4])
    first_ind = 6 * mbs.PLATFORM
    dP = np.empty(3)
    s_prev, frozen = math.inf, 0
    r = math.inf
    for it in range(max_iterations + 1):
        for i in range(3):
            q[psi_q[i]] = -theta[i]  # the arm rows, linear: held exactly
        cb._rotations(q, axes, False, A, dA, frames, E, D, F, T, T2)
        r = cb._constraint_values(q, A, geo, C)
        if r <= tol:
            return 0, r
        if it == max_iterations or not r < math.inf:
            return _NOT_CONVERGED, r
        for attempt in range(2):
            if flags[1] == 0 or frozen >= frozen_limit or attempt == 1:
                # no factorization yet, the frozen one used up, or contracting too slowly: renew it at q
                status, _, _ = _factor(q, geo, lay, ws, fw, max_cond)
                counts[1] += 1
                if status != 0:
                    return status, r
                frozen = 0
                s_prev = math.inf
            cb._solve(fac, geo, C, y)
            s = 0.0
            for i in range(3):
                dP[i] = -(Hinv[i, 0] * y[psi_pos[0]] + Hinv[i, 1] * y[psi_pos[1]] + Hinv[i, 2] * y[psi_pos[2]])
                s = max(s, abs(dP[i]))
            for i in range(cb.N_CONSTRAINTS):
                step[i] = -y[i] + X[i, 0] * dP[0] + X[i, 1] * dP[1] + X[i, 2] * dP[2]
                s = max(s, abs(step[i]))
            if frozen == 0 or s <= min_contraction * s_prev:
                break
        for i in range(cb.N_CONSTRAINTS):
            q[dependent[i]] += step[i]
        for i in range(3):
            q[first_ind + i] += dP[i]
        counts[0] += 1
        frozen += 1
        s_prev = s
    return _NOT_CONVERGED, r


@njit(cache=True)
def _evaluate(theta, omega, geo, lay, ws, fw, opts, counts):
    """q, qdot, N, M_r and h_r at the state (theta, omega) into ``fw`` (module doc); returns a status code.
    fw[17] (info): max |C|, cond(C_qd), cond(H)."""
    A, frames, body_omega, alpha0, vec, fac = ws[0], ws[14], ws[15], ws[16], ws[17], ws[18]
    q, theta_last, N, X, Hinv = fw[0], fw[1], fw[2], fw[3], fw[4]
    g, a0, qdot, qddot, flags, M_r, h_r, info = fw[8], fw[9], fw[10], fw[11], fw[14], fw[15], fw[16], fw[17]
    psi_pos, mass, com, inertia, gravity = lay[1], lay[2], lay[3], lay[4], lay[5][0]
    axes, dependent = geo[0], geo[17]
    n_dep = dependent.shape[0]
    first_ind = 6 * mbs.PLATFORM
    # predictor: the last converged q moved along N by the change of the arm angles (first order)
    if flags[0] == 1:
        for i in range(q.shape[0]):
            q[i] += (N[i, 0] * (theta[0] - theta_last[0]) + N[i, 1] * (theta[1] - theta_last[1])
                     + N[i, 2] * (theta[2] - theta_last[2]))
    status, r = _newton_arms(q, theta, geo, lay, ws, fw, opts, counts)
    if status != 0:
        return status
    # a fresh factorization at the converged q: X, H, N of this state (A, dA, frames at q too)
    status, cond, cond_H = _factor(q, geo, lay, ws, fw, opts[4])
    counts[1] += 1
    if status != 0:
        return status
    info[0], info[1], info[2] = r, cond, cond_H
    # the elbow-out branch, as the reference's check: d_i . db_i/dtheta_i < -tol L Lf, with d_i along the
    # forearm's body z (from the platform up to the arm tip) and db_i/dtheta_i = L (-sin e_r - cos e_z)
    e_r, tol_aligned = lay[6], lay[5][1]
    for i in range(3):
        f = 4 + 2 * i  # forearm 1 of chain i (its twin is parallel)
        c, s = math.cos(theta[i]), math.sin(theta[i])
        j_theta = (-s * (A[f, 0, 2] * e_r[i, 0] + A[f, 1, 2] * e_r[i, 1] + A[f, 2, 2] * e_r[i, 2])
                   - c * A[f, 2, 2])
        if not j_theta < -tol_aligned:
            return _ALIGNED
    for i in range(n_dep):
        for k in range(3):
            N[dependent[i], k] = X[i, 0] * Hinv[0, k] + X[i, 1] * Hinv[1, k] + X[i, 2] * Hinv[2, k]
    for i in range(3):
        for k in range(3):
            N[first_ind + i, k] = Hinv[i, k]
    for i in range(q.shape[0]):
        qdot[i] = N[i, 0] * omega[0] + N[i, 1] * omega[1] + N[i, 2] * omega[2]
    # accelerations at zero arm acceleration: qddot0 = a0 + X A_P, A_P = H^-1 a0[psi]
    cb._gamma(qdot, geo, A, frames, g, body_omega, alpha0, vec)   # also the bodies' omega and alpha0
    cb._solve(fac, geo, g, a0)
    A_P = np.empty(3)
    for i in range(3):
        A_P[i] = Hinv[i, 0] * a0[psi_pos[0]] + Hinv[i, 1] * a0[psi_pos[1]] + Hinv[i, 2] * a0[psi_pos[2]]
    for i in range(n_dep):
        qddot[dependent[i]] = a0[i] + X[i, 0] * A_P[0] + X[i, 1] * A_P[1] + X[i, 2] * A_P[2]
    for i in range(3):
        qddot[first_ind + i] = A_P[i]
    # the bodies by virtual power: h_r = -N' r0, M_r = N' M N (module doc)
    for k in range(3):
        h_r[k] = 0.0
        for l in range(3):
            M_r[k, l] = 0.0
    gk = np.empty((3, 3))          # [slot, xyz] the axes of the body's three angle rates (base frame)
    u_c, alpha_b, a_c, Fb, Nb, Jw = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    J = np.empty((3, 3))
    w = np.empty((3, 3))           # [k, xyz] angular velocity for a unit rate of arm k
    v = np.empty((3, 3))           # [k, xyz] centre-of-mass velocity for a unit rate of arm k
    t1, t2 = np.empty(3), np.empty(3)
    for b in range(mbs.N_BODIES):
        m_b = mass[b]
        if m_b == 0.0:
            continue  # the ground (the other bodies all have mass)
        for x in range(3):
            gk[0, x] = 1.0 if x == axes[b, 0] else 0.0
            gk[1, x] = frames[b, 0, x]
            gk[2, x] = frames[b, 1, x]
        for x in range(3):
            u_c[x] = A[b, x, 0] * com[b, 0] + A[b, x, 1] * com[b, 1] + A[b, x, 2] * com[b, 2]
            alpha_b[x] = (alpha0[b, x] + qddot[6 * b + 3] * gk[0, x] + qddot[6 * b + 4] * gk[1, x]
                          + qddot[6 * b + 5] * gk[2, x])
        # J = A Jbar A'
        for x in range(3):
            for z in range(3):
                s = 0.0
                for c in range(3):
                    for d in range(3):
                        s += A[b, x, c] * inertia[b, c, d] * A[b, z, d]
                J[x, z] = s
        cb._cross(alpha_b, u_c, t1)
        cb._cross(body_omega[b], u_c, t2)
        cb._cross(body_omega[b], t2, a_c)
        for x in range(3):
            a_c[x] += qddot[6 * b + x] + t1[x]
            Fb[x] = -m_b * a_c[x]
        Fb[2] -= m_b * gravity
        for x in range(3):
            Jw[x] = J[x, 0] * body_omega[b, 0] + J[x, 1] * body_omega[b, 1] + J[x, 2] * body_omega[b, 2]
        cb._cross(body_omega[b], Jw, t1)
        for x in range(3):
            Nb[x] = -(J[x, 0] * alpha_b[0] + J[x, 1] * alpha_b[1] + J[x, 2] * alpha_b[2]) - t1[x]
        for k in range(3):
            for x in range(3):
                w[k, x] = N[6 * b + 3, k] * gk[0, x] + N[6 * b + 4, k] * gk[1, x] + N[6 * b + 5, k] * gk[2, x]
            cb._cross(w[k], u_c, t1)
            for x in range(3):
                v[k, x] = N[6 * b + x, k] + t1[x]
            h_r[k] -= (v[k, 0] * Fb[0] + v[k, 1] * Fb[1] + v[k, 2] * Fb[2]
                       + w[k, 0] * Nb[0] + w[k, 1] * Nb[1] + w[k, 2] * Nb[2])
        for k in range(3):
            for x in range(3):
                Jw[x] = J[x, 0] * w[k, 0] + J[x, 1] * w[k, 1] + J[x, 2] * w[k, 2]
            for l in range(3):
                M_r[k, l] += (m_b * (v[k, 0] * v[l, 0] + v[k, 1] * v[l, 1] + v[k, 2] * v[l, 2])
                              + w[l, 0] * Jw[0] + w[l, 1] * Jw[1] + w[l, 2] * Jw[2])
    for i in range(3):
        theta_last[i] = theta[i]
    flags[0] = 1
    return 0


@njit(cache=True)
def _rate(y, tau, dy, geo, lay, ws, fw, opts, counts, M_inv):
    """dy = (omega, alpha, tau . omega) for y = (theta, omega, W); returns a status code."""
    status = _evaluate(y[0:3], y[3:6], geo, lay, ws, fw, opts, counts)
    if status != 0:
        return status
    M_r, h_r = fw[15], fw[16]
    # positive definite (Sylvester: the leading minors) before the solve
    if not (M_r[0, 0] > 0.0 and M_r[0, 0] * M_r[1, 1] - M_r[0, 1] * M_r[1, 0] > 0.0
            and _inverse3(M_r, M_inv) > 0.0):
        return _NOT_DEFINITE
    for i in range(3):
        dy[i] = y[3 + i]
        dy[3 + i] = M_inv[i, 0] * (tau[0] - h_r[0]) + M_inv[i, 1] * (tau[1] - h_r[1]) + M_inv[i, 2] * (tau[2] - h_r[2])
    dy[6] = tau[0] * y[3] + tau[1] * y[4] + tau[2] * y[5]
    for i in range(7):
        if not math.isfinite(dy[i]):
            return _NON_FINITE
    return 0


@njit(cache=True)
def _kernel(integrate, geo, lay, opts, q0, nodes, steps, tau, y0, out, theta, omega, alpha, q_out, qdot_out,
            M_out, h_out, info_out, counts, worst):
    """One compiled entry (one compilation: numba compiles every top-level kernel with all it calls).

    ``integrate``: classical RK4 over the pieces between ``nodes``, ``steps[k]`` equal steps on piece k,
    the torque at every step's start, middle and end in ``tau`` (n_steps, 3, 3); the states (theta, omega,
    W) at the nodes into ``out``; ``worst`` collects max |C|, cond(C_qd) and cond(H) over the evaluations
    (worst[3:9]: the state where an evaluation failed).
    Otherwise: the states ``theta``, ``omega`` (n, 3) under the torques ``tau`` (n, 1, 3) evaluated in order
    (each the next one's predictor): alpha = M_r^-1 (tau - h_r), q, qdot, M_r, h_r and (max |C|, cond(C_qd),
    cond(H)) per state. Returns (status, index of the failing step or state, or -1; evaluations)."""
    ws = cb._work()
    fw = _forward_work(q0)
    info = fw[17]
    M_inv = np.empty((3, 3))
    if not integrate:
        dy, y = np.empty(7), np.zeros(7)
        for k in range(theta.shape[0]):
            y[0:3] = theta[k]
            y[3:6] = omega[k]
            status = _rate(y, tau[k, 0], dy, geo, lay, ws, fw, opts, counts, M_inv)
            if status != 0:
                return status, k, k + 1
            alpha[k] = dy[3:6]
            q_out[k] = fw[0]
            qdot_out[k] = fw[10]
            M_out[k] = fw[15]
            h_out[k] = fw[16]
            for i in range(3):
                info_out[k, i] = info[i]
        return 0, -1, theta.shape[0]
    k1, k2, k3, k4 = np.empty(7), np.empty(7), np.empty(7), np.empty(7)
    y = y0.copy()
    out[0] = y
    j = 0
    count = 0
    for piece in range(len(steps)):
        hstep = (nodes[piece + 1] - nodes[piece]) / steps[piece]
        for _ in range(steps[piece]):
            for stage in range(4):
                if stage == 0:
                    s = _rate(y, tau[j, 0], k1, geo, lay, ws, fw, opts, counts, M_inv)
                elif stage == 1:
                    s = _rate(y + 0.5 * hstep * k1, tau[j, 1], k2, geo, lay, ws, fw, opts, counts, M_inv)
                elif stage == 2:
                    s = _rate(y + 0.5 * hstep * k2, tau[j, 1], k3, geo, lay, ws, fw, opts, counts, M_inv)
                else:
                    s = _rate(y + hstep * k3, tau[j, 2], k4, geo, lay, ws, fw, opts, counts, M_inv)
                count += 1
                if s != 0:
                    for i in range(6):  # the state that failed, for the message
                        if stage == 0:
                            worst[3 + i] = y[i]
                        elif stage == 1:
                            worst[3 + i] = y[i] + 0.5 * hstep * k1[i]
                        elif stage == 2:
                            worst[3 + i] = y[i] + 0.5 * hstep * k2[i]
                        else:
                            worst[3 + i] = y[i] + hstep * k3[i]
                    return s, j, count
                for i in range(3):
                    worst[i] = max(worst[i], info[i])
            y = y + (hstep / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            j += 1
        out[piece + 1] = y
    return 0, -1, count


# ---------------------------------------------------------------------------------------------------------
# Python face
# ---------------------------------------------------------------------------------------------------------
def _writable(x) -> np.ndarray:
    """A C-ordered, writable float64 copy: the one array type the compiled kernel is specialised for (a
    read-only view, e.g. of ``np.broadcast_to``, would compile a second specialisation)."""
    return np.array(x, dtype=float, order="C")


class ArmDrivenModel:
    """The simplified model of ``robot`` driven by its arm angles (module doc), assembled at ``P0``.

    ``states(theta, omega, tau)`` evaluates states (n, 3) in order and returns alpha (n, 3), M_r (n, 3, 3),
    h_r (n, 3), q and qdot (n, 66), and (max |C|, cond(C_qd), cond(H)) (n, 3): the model's own
    forward-dynamics terms (``reduced``: M_r and h_r alone), for the run's outputs, the tests and
    diagnostics; ``integrate`` is the RK4 run."""

    def __init__(self, robot: Robot, P0: np.ndarray, settings: ForwardSettings | None = None):
        inertia = require_inertia(robot)
        self.robot = robot
        self.settings = settings or ForwardSettings()
        self.model = mbs.build_model(robot, "hybrid", "spin", np.asarray(P0, dtype=float), "exact")
        self.masses = mbs_dynamics.build_mass_model(self.model, inertia, "lumped")
        self.layout = _Layout.of(self.model, self.masses)
        self.q0 = np.ascontiguousarray(self.model.q0, dtype=float)
        self.opts = self.settings._array()

    def states(self, theta: np.ndarray, omega: np.ndarray, tau: np.ndarray | None = None, t=None) -> dict:
        """Evaluate states in order; raises SolverError (one line) where the model cannot."""
        theta = _writable(np.atleast_2d(theta))
        omega = _writable(np.broadcast_to(omega, theta.shape))
        tau = np.zeros(theta.shape) if tau is None else _writable(np.broadcast_to(tau, theta.shape))
        n = len(theta)
        out = dict(alpha=np.empty((n, 3)), q=np.empty((n, mbs.N_COORDINATES)), qdot=np.empty((n, mbs.N_COORDINATES)),
                   M_r=np.empty((n, 3, 3)), h_r=np.empty((n, 3)), info=np.empty((n, 3)))
        counts = np.zeros(2, dtype=np.int64)
        status, k, _ = self._call(False, tau=tau, theta=theta, omega=omega, alpha=out["alpha"], q_out=out["q"],
                                  qdot_out=out["qdot"], M_out=out["M_r"], h_out=out["h_r"], info_out=out["info"],
                                  counts=counts)
        if status != 0:
            where = f"t = {t[k]:.6f} s" if t is not None else f"state {k}"
            why, error = self._why(status, theta[k])
            raise error(f"simplified forward model at {where}, {why}")
        out["counts"] = counts
        return out

    def _call(self, integrate: bool, **given):
        """The compiled kernel with the arrays of one of its two uses (the others empty, of the right types)."""
        e1, e2, e3 = np.empty(0), np.empty((0, 3)), np.empty((0, 3, 3))
        args = dict(nodes=e1, steps=np.empty(0, dtype=np.int64), tau=e3, y0=np.empty(7), out=np.empty((0, 7)),
                    theta=e2, omega=e2, alpha=e2, q_out=np.empty((0, mbs.N_COORDINATES)),
                    qdot_out=np.empty((0, mbs.N_COORDINATES)), M_out=e3, h_out=e2, info_out=e2,
                    counts=np.zeros(2, dtype=np.int64), worst=np.zeros(9))
        args.update(given)
        if not integrate:
            args["tau"] = _writable(args["tau"]).reshape(-1, 1, 3)  # the kernel reads tau[k, 0]
        return _kernel(integrate, self.layout.geo, self.layout.arrays(), self.opts, self.q0, args["nodes"],
                       args["steps"], args["tau"], args["y0"], args["out"], args["theta"], args["omega"],
                       args["alpha"], args["q_out"], args["qdot_out"], args["M_out"], args["h_out"],
                       args["info_out"], args["counts"], args["worst"])

    def reduced(self, theta: np.ndarray, omega: np.ndarray):
        """M_r (n, 3, 3) and h_r (n, 3) at states (n, 3) (kg m^2, N m): tau = M_r alpha + h_r."""
        out = self.states(theta, omega)
        return out["M_r"], out["h_r"]

    def potential_energy(self, q: np.ndarray) -> np.ndarray:
        """U (n,) (J) of configurations q (n, 66): the mass model's sum m g z_c."""
        return mbs_dynamics.potential_energy(self.model, self.masses, q)

    def integrate(self, tau_of_t, nodes: np.ndarray, steps: np.ndarray, y0: np.ndarray):
        """States (theta, omega, W) at ``nodes`` by RK4 (``steps[k]`` steps on piece k); and the evaluations,
        Newton iterations and factorizations, and the worst (max |C|, cond(C_qd), cond(H))."""
        times = _stage_times(nodes, steps)
        tau = _writable(np.asarray(tau_of_t(times.ravel()), dtype=float).reshape(len(times), 3, 3))
        if not np.isfinite(tau).all():
            raise ParameterError("the applied torques are not finite")
        out = np.empty((len(nodes), 7))
        counts = np.zeros(2, dtype=np.int64)
        worst = np.zeros(9)
        status, j, evaluations = self._call(True, nodes=_writable(nodes), steps=np.array(steps, dtype=np.int64),
                                            tau=tau, y0=_writable(y0), out=out, counts=counts, worst=worst)
        if status != 0:
            why, error = self._why(status, worst[3:6])
            raise error(f"simplified forward dynamics stopped at t = {times[j, 0]:.6f} s: {why}")
        return out, {"evaluations": int(evaluations), "newton_iterations": int(counts[0]),
                     "factorizations": int(counts[1]), "worst": worst[:3]}

    def _why(self, status: int, theta: np.ndarray) -> str:
        """The failure's message and error class (UnreachableError where the robot left its workspace:
        past the elbow-out branch, or, by the closed form's forward kinematics, no assembly at all)."""
        from study.delta.forward import platform_positions

        where = f"theta = ({', '.join(f'{x:.4f}' for x in np.degrees(theta))}) deg: {_WHY[status]}"
        if status in (_NOT_CONVERGED, _ARMS_SINGULAR, _SINGULAR) and not np.isfinite(
                platform_positions(self.robot, theta)).all():
            where += " (these arm angles have no assembly: the robot left its workspace)"
            status = _ALIGNED
        return where, (UnreachableError if status == _ALIGNED else SolverError)


def _run_once(fm: ArmDrivenModel, torque, t: np.ndarray, y0: np.ndarray, settings: ForwardSettings) -> dict:
    """One forward run at ``settings.step`` (and its coarse twin for the estimate), outputs at ``t``."""
    nodes = _nodes(t, torque.breaks)
    is_output = np.isin(nodes, t)
    steps = _steps_per_piece(nodes, settings.step, even=settings.estimate)
    start = time.perf_counter()
    y, info = fm.integrate(torque, nodes, steps, y0)
    seconds = time.perf_counter() - start
    coarse = None
    if settings.estimate:
        coarse, info_c = fm.integrate(torque, nodes, steps // 2, y0)
        coarse = coarse[is_output]
        for key in ("evaluations", "newton_iterations", "factorizations"):
            info[key] += info_c[key]
        info["worst"] = np.maximum(info["worst"], info_c["worst"])
    y = y[is_output]
    theta, omega, work = y[:, :3], y[:, 3:6], y[:, 6]
    tau = np.asarray(torque(t), dtype=float).reshape(len(t), 3)
    if not np.isfinite(tau).all():
        raise ParameterError("the applied torques are not finite")
    states = fm.states(theta, omega, tau, t)
    alpha = states["alpha"]
    n = len(t)
    if coarse is not None:
        error_theta = np.abs(theta - coarse[:, :3]) / 15.0  # step halving: (y_h - y_2h) / (2^4 - 1)
        error_omega = np.abs(omega - coarse[:, 3:6]) / 15.0
        alpha_c = fm.states(coarse[:, :3], coarse[:, 3:6], tau, t)["alpha"]
        error_alpha = np.abs(alpha - alpha_c) / 15.0
    else:
        error_theta = error_omega = error_alpha = np.full((n, 3), np.nan)
    kinetic = 0.5 * np.einsum("ni,nij,nj->n", omega, states["M_r"], omega)
    energy = kinetic + fm.potential_energy(states["q"])
    cond_M = np.linalg.cond(states["M_r"])
    return dict(theta=theta, omega=omega, alpha=alpha, q=states["q"], tau=tau, work=work, energy=energy,
                energy_error=energy - energy[0] - work, error_theta=error_theta, error_omega=error_omega,
                error_alpha=error_alpha, residual=states["info"][:, 0], cond=states["info"][:, 1],
                cond_H=states["info"][:, 2], cond_M=cond_M, info=info, seconds=seconds,
                steps=int(steps.sum()), max_step=float(np.max(np.diff(nodes) / steps)))


def _status(out: dict, settings: ForwardSettings) -> tuple[str, str]:
    """The run's status from its own indicators: finite outputs, the constraint residual of q against the
    Newton tolerance, the conditioning along the run, and the step-halving estimate."""
    if not all(np.isfinite(out[k]).all() for k in ("theta", "omega", "alpha", "q", "residual")):
        return "non-finite", "the simplified forward model returned non-finite values"
    worst = float(np.max(out["residual"]))
    if not worst <= settings.tol_residual:
        return "not-converged", f"constraint residual {worst:.2g} > tol_residual {settings.tol_residual:g}"
    cond = float(max(np.max(out["cond"] * out["cond_H"]), out["info"]["worst"][1] * out["info"]["worst"][2]))
    if not cond <= settings.cond_limit:
        return "ill-conditioned", (f"cond(C_qd) cond(H) up to {cond:.3g} > {settings.cond_limit:g}: roundoff "
                                   "of each evaluation may exceed the stated accuracy")
    return estimate_status(out["error_theta"], out["error_omega"], out["error_alpha"], out["omega"], out["alpha"],
                           FORWARD_ACCURACY, f"RK4 step halving (step {out['max_step']:.3g} s)")


def run_forward(robot: Robot, trajectory: Trajectory, variant: dict, settings=None) -> PipelineResult:
    """``simplified:mode=forward`` (module doc): from the path's start (closed form, at its initial rates),
    driven by the reference torques along the path's law or by ``settings.torque``, outputs at the path's
    samples. ``settings``: a ``ForwardSettings`` or None."""
    require_inertia(robot)
    settings = ForwardSettings() if settings is None else settings
    if not isinstance(settings, ForwardSettings):
        raise ParameterError("simplified mode=forward takes ForwardSettings "
                             f"(study.pipelines.simplified.forward), got {type(settings).__name__}")
    start = time.perf_counter()
    fm = ArmDrivenModel(robot, trajectory.position[0], settings)
    torque = settings.torque if settings.torque is not None else PathTorque(robot, trajectory, rods=True)
    theta0, omega0 = start_state(robot, trajectory)
    y0 = np.concatenate([theta0, omega0, [0.0]])
    # the start state once: loads the compiled kernel (or compiles it, in a fresh clone) outside the timing,
    # and refuses a start the model cannot assemble before any integration
    fm.states(theta0[None], omega0[None], t=trajectory.t[:1])
    setup = time.perf_counter() - start
    start = time.perf_counter()
    run_settings, totals = settings, {"evaluations": 0, "newton_iterations": 0, "factorizations": 0}
    for halving in range(settings.max_halvings + 1):
        out = _run_once(fm, torque, trajectory.t, y0, run_settings)
        for key in totals:
            totals[key] += out["info"][key]
        status, message = _status(out, run_settings)
        if status != "inaccurate" or not settings.estimate:
            break
        if halving < settings.max_halvings:
            run_settings = replace(run_settings, step=0.5 * out["max_step"])  # half the step it took
    elapsed = time.perf_counter() - start
    q = out["q"]
    extra = {"tau_input": out["tau"], "error_theta": out["error_theta"], "error_omega": out["error_omega"],
             "error_alpha": out["error_alpha"], "energy_error": out["energy_error"],
             "platform_angles": q[:, 6 * mbs.PLATFORM + 3: 6 * mbs.PLATFORM + 6].copy(),
             "cond_M_r": out["cond_M"], "cond_H": out["cond_H"]}
    options = {**settings.record(), **totals, "steps": out["steps"], "max_step": out["max_step"],
               "halvings": halving, "us_per_stage": 1e6 * out["seconds"] / max(1, 4 * out["steps"]),
               "max_cond_M_r": float(np.max(out["cond_M"]))}
    return PipelineResult("simplified", dict(variant), trajectory.t, out["theta"], out["omega"],
                          q[:, mbs.INDEPENDENT].copy(), out["residual"], cond=out["cond"], alpha=out["alpha"],
                          tau=None, status=status, message=message, setup_seconds=setup, solve_seconds=elapsed,
                          options=options, extra=extra)
