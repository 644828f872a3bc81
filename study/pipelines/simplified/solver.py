"""Kinematic analysis of the driven model along a trajectory: positions by Newton-Raphson on C(q, t) = 0,
velocities from C_qd qdot_d = -C_qi qdot_i (paper section 7), with LU or rank-revealing least squares.

Per sample k (``position="newton"``):

1. predictor q = q_{k-1} + dt qdot_{k-1} (the paper's start value; its error is O(dt^2)), with the
   independent coordinates set to the driving values, q_i = P(t_k) (C_in solved exactly);
2. modified Newton on the 63 non-driving rows in the 63 dependent coordinates, reusing the previous
   sample's factorization of C_qd: since the predictor is O(dt^2) accurate and C_qd changes by O(dt)
   between samples, each frozen-Jacobian iteration contracts the error by a factor O(dt) (Dennis &
   Schnabel, *Numerical Methods for Unconstrained Optimization*, sec. 5.4); the factorization is renewed
   at the current q when a step is not ``min_contraction`` times shorter than the previous one or after
   ``max_frozen_iterations``;
3. C and C_q assembled once at the converged q, C_qd factorized once; that factorization gives the
   velocity solve qdot_d = C_qd^-1 (-C_qi v) (C_t = 0 for the non-driving rows: none depends on t), the
   acceleration solve qddot_d = C_qd^-1 (gamma - C_qi a_P) with gamma = -(C_q qdot)_q qdot
   (``model.gamma``; Shabana, *Computational Dynamics*, sec. 3.5), the error estimates below, and is the
   frozen Jacobian of the next sample: no factorization beyond those Newton needs.

``position="integrate"`` is the paper's 'direct' approach: only step 3, and q_{k+1} = q_k + dt qdot_k for
all 66 coordinates, with no position correction (the drift shows in the residual). The accelerations are
computed at each sample but not used in the update: the paper drives its model by the platform velocity
(sections 6 and 7, "a set of linear velocities"), mentions accelerations only as something a kinematically
driven model can determine (section 6), and shows none, so its text implies a velocity-only update; the
drift is O(dt) (measured slope 1.00, ``docs/simplified-model-notes.md``).

Error estimates (first order, from the solve's own numbers, same factorization): the accepted q misses
the constraint manifold by dq = C_qd^-1 C(q) (the Newton correction left over; under ``integrate`` the
drift); the velocity and acceleration solved at q instead of q - dq differ from the exact ones by
dqdot = -C_qd^-1 B(qdot, dq) and dqddot = -C_qd^-1 [B(qddot, dq) + 2 B(qdot, dqdot)] (differentiate
C_q qdot = 0 and C_q qddot + B(qdot, qdot) = 0 along dq; B = ``model.second_variation``; the third
derivative term B'(qdot, qdot) dq is left out: it has no C_qd^-1 factor, so it is dominated wherever C_qd
is ill-conditioned, the only place the estimate matters). Roundoff of the solves themselves,
~ eps cond |x|, is added by the pipeline.

Linear solvers: ``lu`` is LAPACK dgetrf/dgetrs (scipy.linalg.lapack) with the 1-norm condition estimate
dgecon from the same factors (Higham, *Accuracy and Stability of Numerical Algorithms*, ch. 15); it refuses
(SolverError, "singular") when a pivot is exactly zero or the estimate exceeds ``max_cond``, and only
then computes the SVD to report the rank. ``lstsq`` is the minimum-norm least-squares solution from a
complete orthogonal decomposition (``CODFactor``: two QRs, numerical rank from the pivoted QR), recording
the SVD's rank and 2-norm cond once per sample and the linear residual; a rank-deficient or inconsistent system is recorded, not raised. ``linsolve`` is what the
paper's MATLAB ``linsolve`` (section 7) does with a square matrix: the same dgetrf/dgetrs, but no refusal
(MATLAB only warns "singular to working precision"); the rank is a cheap estimate from the pivots of U, and
an exact zero pivot gives non-finite numbers, which are recorded as they are.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np
from scipy.linalg import lapack, qr, solve_triangular

from study.errors import SolverError
from study.pipelines.simplified.model import (DEPENDENT, INDEPENDENT, PLATFORM_POSITION, Model, constraints, evaluate,
                             apply_second_variation)
from study.delta.trajectory import Trajectory

SOLVERS = ("block", "lu", "lstsq", "linsolve")  # the default first; block: study.pipelines.simplified.compiled
POSITIONS = ("newton", "integrate")


@dataclass(frozen=True)
class Options:
    """Every tolerance and limit of the solver (written into the run's options).

    Attributes
    ----------
    tol_residual : float
        Newton converged when max |C| over the 63 non-driving rows is below this (m for the point rows,
        rad for angle rows; dot-product rows are dimensionless). 1e-11: a position error of 1e-11 m on
        arms of 0.37 m is a few 1e-11 rad in theta (measured: at most 5.5e-11 rad and 1.5e-10 rad/s on
        32 paths), 20 x inside the stated 1e-9 rad; 1e-12 costs a third Newton step on most samples.
    tol_estimate : float
        Newton also stops when the contraction estimate of the remaining coordinate error,
        rho / (1 - rho) |dq| with rho the ratio of successive steps, is below this (m or rad); the residual
        at the accepted q is checked against tol_residual all the same (and Newton continues if it is not
        met). 3e-11: with C_q entries of order the body half-lengths (0.2-0.5 m) this leaves a residual of
        ~1e-11 at most.
    tol_step : float
        Newton also stops when max |dq| of a step is below this (a least-squares stationary point of an
        inconsistent system under ``lstsq``; under ``lu`` it is then a failure if the residual is not met).
    max_iterations : int
        Newton iterations per sample before giving up.
    max_frozen_iterations : int
        Iterations with one factorization of C_qd before it is renewed (lu; lstsq renews it every step).
    min_contraction : float
        Renew the factorization when a Newton step is not at least this factor shorter than the previous
        one (the step, not the residual: under lstsq the residual of an inconsistent system levels off at
        its least-squares value while the steps still shrink).
    max_cond : float
        LU refuses a C_qd whose 1-norm condition estimate exceeds this: beyond 1e12 fewer than 4 of the 16
        digits survive the solve, and the stated 1e-8 rad/s cannot be met.
    rank_rtol : float
        Singular values below rank_rtol * s_max count as zero (lstsq, and the rank reported on refusal;
        linsolve applies it to the pivots of U);
        the exact singularities of this model give s_min / s_max ~ 1e-17.
    init_tolerance : float
        The loop-closure assembly must satisfy max |C| below this before the first solve.
    inconsistent_tol : float
        Under lstsq, a converged position residual or linear residual above this marks the sample
        inconsistent.
    abs_theta, abs_omega, abs_alpha : float
        The accuracy an ``ok`` status promises for the arm angles (rad), rates (rad/s) and accelerations
        (rad/s^2) of the default variant (1e-9, 1e-8, 1e-7). The pipeline's status is
        ``ill-conditioned`` where the predicted error times ``estimate_safety`` exceeds one of them.
    estimate_safety : float
        Margin on the first-order error estimate (an estimate, not a bound). 2: the estimate agreed with
        the error measured against the closed form to within 3 % on every path tried, near the boundary
        (1e-2 to 1e-8 m) and far from it; on the report's paths the predicted errors stay 5-12 x inside
        accuracy / 2 (``docs/simplified-model-notes.md``).
    rel_tau : float
        The torque accuracy an ``ok`` status promises, as a fraction of each chain's peak |tau| on the
        path (1e-6; ``study.pipelines.simplified.dynamics``); ``ill-conditioned`` where estimate_safety times the
        predicted torque error exceeds it.
    """

    tol_residual: float = 1e-11
    tol_estimate: float = 3e-11
    tol_step: float = 1e-13
    max_iterations: int = 30
    max_frozen_iterations: int = 4
    min_contraction: float = 0.1
    max_cond: float = 1e12
    rank_rtol: float = 1e-12
    init_tolerance: float = 1e-9
    inconsistent_tol: float = 1e-9
    abs_theta: float = 1e-9
    abs_omega: float = 1e-8
    abs_alpha: float = 1e-7
    estimate_safety: float = 2.0
    rel_tau: float = 1e-6

    def to_dict(self) -> dict:
        return asdict(self)


def max_abs(x: np.ndarray) -> float:
    """max |x_i| of a vector in one LAPACK call (dlange 'M'), cheaper than abs + max at this size."""
    return lapack.dlange("M", x[:, None])


def svd_rank(matrix: np.ndarray, rtol: float) -> tuple[int, float]:
    """Numerical rank (singular values above rtol * s_max) and 2-norm condition number (inf if s_min = 0)."""
    s = np.linalg.svd(matrix, compute_uv=False)
    rank = int(np.sum(s > rtol * s[0]))
    return rank, (float(s[0] / s[-1]) if s[-1] > 0 else math.inf)


class LUFactor:
    """Dense LU of C_qd (LAPACK dgetrf), refusing singular matrices.

    Attributes
    ----------
    cond : float
        1-norm condition estimate 1 / rcond from dgecon.
    rank : int
        n (the factorization exists only for a matrix accepted as non-singular).
    """

    def __init__(self, C_qd: np.ndarray, options: Options, context: tuple[float, str, str]):
        """Factorize C_qd; ``context`` = (t in s, variant text, hint) for the refusal message."""
        lu, piv, info = lapack.dgetrf(C_qd)
        if info == 0:
            rcond = lapack.dgecon(lu, lapack.dlange("1", C_qd), norm="1")[0]
            cond = 1.0 / rcond if rcond > 0 else math.inf
        else:
            cond = math.inf
        if info != 0 or cond > options.max_cond:
            rank, cond2 = svd_rank(C_qd, options.rank_rtol)
            t, label, hint = context
            raise SolverError(
                f"singular dependent Jacobian C_qd at t = {t:.4f} s{label}: rank {rank} of {C_qd.shape[0]}, "
                f"cond {cond2:.3g} (LU refuses cond > {options.max_cond:.0e}){hint}")
        self.lu, self.piv = lu, piv
        self.cond = cond
        self.rank = C_qd.shape[0]

    def solve(self, b: np.ndarray) -> np.ndarray:
        return lapack.dgetrs(self.lu, self.piv, b)[0]


class CODFactor:
    """Minimum-norm least squares through a complete orthogonal decomposition of C_qd (Golub & Van Loan,
    *Matrix Computations*, sec. 5.5.2): QR with column pivoting, C_qd P = Q R (LAPACK dgeqp3), numerical rank
    r from |R_kk| > rank_rtol |R_00|, then the QR of the r x n trapezoid's transpose, R_r^T = Q2 R2, so
    that x = P Q2 R2^-T Q_r^T b is the minimum-norm least-squares solution. Two QRs cost about a third of an
    SVD at this size, and Gauss-Newton renews the factorization at every step.

    ``cond`` and ``rank`` are the SVD's (the recorded diagnostics, as before): computed once, on first use
    (the solver reads them once per sample, at the final factorization).

    Attributes
    ----------
    qr_rank : int
        The rank the solve uses (pivoted QR is rank-revealing in practice; on the study's systems it equals
        the SVD rank, tested).
    fresh_each_step : bool
        Gauss-Newton takes a new factorization at every step: with a frozen pseudo-inverse the iteration
        converges to J_old^+ C(q) = 0, not to the least-squares point J(q)^T C(q) = 0 of an inconsistent
        system.
    """

    fresh_each_step = True

    def __init__(self, C_qd: np.ndarray, options: Options, context: tuple[float, str, str]):
        self.matrix = np.array(C_qd)
        self._rtol = options.rank_rtol
        Q, R, perm = qr(self.matrix, mode="economic", pivoting=True, check_finite=False)
        diagonal = np.abs(np.diag(R))
        r = int(np.sum(diagonal > options.rank_rtol * diagonal[0])) if diagonal[0] > 0 else 0
        self.qr_rank = r
        self.Q_r, self.perm = Q[:, :r], perm
        self.Q2, R2 = qr(R[:r].T, mode="economic", check_finite=False)
        self.R2 = R2
        self._svd: tuple[int, float] | None = None

    def solve(self, b: np.ndarray) -> np.ndarray:
        """x for b of shape (63,) or (63, m) (several right-hand sides)."""
        c = self.Q_r.T @ b
        y = self.Q2 @ solve_triangular(self.R2, c, trans="T", check_finite=False)
        x = np.empty_like(y)
        x[self.perm] = y
        return x

    def residual(self, x: np.ndarray, b: np.ndarray) -> float:
        """max |C_qd x - b| of a solution (the part of b outside the range of C_qd)."""
        return float(np.max(np.abs(self.matrix @ x - b)))

    def _singular(self) -> tuple[int, float]:
        if self._svd is None:
            self._svd = svd_rank(self.matrix, self._rtol)
        return self._svd

    @property
    def rank(self) -> int:
        return self._singular()[0]

    @property
    def cond(self) -> float:
        return self._singular()[1]


class LinsolveFactor:
    """Dense LU with partial pivoting (LAPACK dgetrf/dgetrs) used without any guard, as MATLAB's
    ``linsolve`` / ``mldivide`` on a square matrix: a singular or ill-conditioned C_qd is factorized and
    solved all the same (MATLAB warns and returns the numbers; an exactly zero pivot gives inf / NaN).

    Attributes
    ----------
    cond : float
        1-norm condition estimate 1 / rcond from dgecon (inf when a pivot is exactly zero).
    rank : int
        Pivots of U with |u_kk| > rank_rtol * max |u_kk|: a cheap estimate (LU with partial pivoting is
        not rank-revealing in general; here it agrees with the SVD rank on the runs in the README).
    zero_pivot : bool
        dgetrf met an exactly zero pivot (info > 0): the solve divides by zero.
    """

    def __init__(self, C_qd: np.ndarray, options: Options, context: tuple[float, str, str]):
        lu, piv, info = lapack.dgetrf(C_qd)
        pivots = np.abs(np.diag(lu))
        self.zero_pivot = info > 0
        rcond = 0.0 if self.zero_pivot else lapack.dgecon(lu, lapack.dlange("1", C_qd), norm="1")[0]
        self.cond = 1.0 / rcond if rcond > 0 else math.inf
        self.rank = int(np.sum(pivots > options.rank_rtol * np.max(pivots)))
        self.matrix = np.array(C_qd)
        self.lu, self.piv = lu, piv

    def solve(self, b: np.ndarray) -> np.ndarray:
        return lapack.dgetrs(self.lu, self.piv, b)[0]

    def residual(self, x: np.ndarray, b: np.ndarray) -> float:
        """max |C_qd x - b| of a solution (NaN if x is not finite)."""
        return float(np.max(np.abs(self.matrix @ x - b)))


FACTORS = {"lu": LUFactor, "lstsq": CODFactor, "linsolve": LinsolveFactor}


@dataclass
class TrajectorySolution:
    """Coordinates and diagnostics along a trajectory (SciPy-style result object).

    Attributes
    ----------
    q, qdot, qddot : ndarray, shape (n, 66)
        Coordinates (m, rad), their rates and accelerations (qddot from the acceleration equation).
    q_error, qdot_error, qddot_error : ndarray, shape (n, 66)
        First-order estimates of the errors of q, qdot and qddot (module doc): dq, dqdot, dqddot, zero in
        the independent coordinates (driven exactly).
    residual : ndarray, shape (n,)
        max |C| over the 63 non-driving rows at the solution (m / rad / dimensionless by row).
    cond, rank : ndarray, shape (n,)
        Of C_qd at the solution (LU: 1-norm estimate; lstsq: 2-norm from the SVD).
    linear_residual : ndarray, shape (n,) or None
        lstsq and linsolve: max |C_qd qdot_d + C_qi v| (None under lu).
    iterations, factorizations : ndarray of int, shape (n,)
        Newton iterations and factorizations of C_qd per sample.
    converged : ndarray of bool, shape (n,)
        Newton met tol_residual (always True for ``integrate``); False at a least-squares stationary
        point of an inconsistent system (lstsq) as well as at a plain failure (lstsq, linsolve).
    seconds : float
        Wall time of the per-sample loop.
    velocity_jacobian : ndarray, shape (n, 63, 3), or None
        X = dq_d/dv = -C_qd^-1 C_qi from each sample's factorization (``velocity_jacobian=True``: the
        torques of ``study.pipelines.simplified.dynamics``); None otherwise.
    """

    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    q_error: np.ndarray
    qdot_error: np.ndarray
    qddot_error: np.ndarray
    residual: np.ndarray
    cond: np.ndarray
    rank: np.ndarray
    linear_residual: np.ndarray | None
    iterations: np.ndarray
    factorizations: np.ndarray
    converged: np.ndarray
    seconds: float
    velocity_jacobian: np.ndarray | None = None


def solve_trajectory(model: Model, trajectory: Trajectory, options: Options = Options(),
                     solver: str = "lu", position: str = "newton", label: str = "",
                     hint: str = "", velocity_jacobian: bool = False) -> TrajectorySolution:
    """Positions, velocities and accelerations of all 66 coordinates at every sample of ``trajectory``,
    with their first-order error estimates.

    The model must have been built at the trajectory's first sample (``build_model(..., P0=...)``): its
    q0 is the loop-closure assembly there and is checked to satisfy C = 0.

    Raises
    ------
    SolverError
        LU on a singular C_qd ("singular"), Newton not converging under LU, or a bad initial assembly.
    """
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}")
    if position not in POSITIONS:
        raise ValueError(f"unknown position method {position!r}")
    Factor = FACTORS[solver]
    suffix = f" ({label})" if label else ""
    n = trajectory.n
    t_all, P_all, v_all, a_all = trajectory.t, trajectory.position, trajectory.velocity, trajectory.acceleration
    q_hist = np.empty((n, len(model.q0)))
    qdot_hist, qddot_hist = np.empty_like(q_hist), np.empty_like(q_hist)
    errors = np.zeros((3, n, len(model.q0)))  # dq, dqdot, dqddot
    rhs2 = np.empty((len(DEPENDENT), 2), order="F")  # two right-hand sides of one solve
    pairs = np.empty((2, 2, len(model.q0)))           # direction pairs (a, b) of the second variation
    scalars: list[tuple] = []  # per sample: residual, cond, rank, iterations, factorizations
    linear_residual = np.empty(n) if solver != "lu" else None
    converged = np.ones(n, dtype=bool)
    data = model.create_data()
    jacobians = np.empty((n, len(DEPENDENT), len(INDEPENDENT))) if velocity_jacobian else None

    start = time.perf_counter()
    q = model.q0.copy()
    initial = float(np.max(np.abs(constraints(model, q))))
    if not initial <= options.init_tolerance:
        raise SolverError(f"the loop-closure assembly violates the constraints by {initial:.3g} "
                          f"(> {options.init_tolerance:g}){suffix}")
    if not np.allclose(q[INDEPENDENT], P_all[0], rtol=0.0, atol=options.init_tolerance):
        raise SolverError("the model was not assembled at the trajectory's first sample")
    qdot = np.zeros_like(q)
    factor = None
    newton = position == "newton"
    tol = options.tol_residual
    dts = np.diff(t_all, prepend=t_all[0]).tolist()
    counts = [0, 0]  # Newton iterations, factorizations of the current sample
    hint_text = f"; {hint}" if hint else ""
    for k in range(n):
        context = (t_all[k], suffix, hint_text)
        counts[0] = counts[1] = 0
        if k > 0:
            q = q + dts[k] * qdot
        ok = True
        if newton:
            q[PLATFORM_POSITION] = P_all[k]
            if factor is None:
                evaluate(model, data, q)
                factor = Factor(data.C_qd, options, context)
                counts[1] += 1
            factor, ok = _newton(model, data, q, factor, Factor, options, context, counts)
        for attempt in range(2):
            C = evaluate(model, data, q, second=True)
            factor = Factor(data.C_qd, options, context)
            counts[1] += 1
            r = max_abs(C)
            if not newton or not ok or r <= tol or attempt == 1:
                break
            # accepted on the contraction estimate but the residual is not met: go on from the fresh factors
            factor, ok = _newton(model, data, q, factor, Factor, options, context, counts)
        # Under lstsq an inconsistent system stops at a least-squares stationary point (r > tol): that is
        # recorded as not converged too, and the pipeline names it (status 'inconsistent').
        if newton and not (ok and r <= tol):
            converged[k] = False
            if solver == "lu":
                raise SolverError(f"Newton-Raphson did not converge at t = {t_all[k]:.4f} s: max |C| = {r:.3g} "
                                  f"after {counts[0]} iterations (tol {tol:g}){suffix}")
        v = v_all[k]
        rhs = data.C_qi @ -v
        qdot = qdot_hist[k]
        qdot[PLATFORM_POSITION] = v
        accelerations_and_estimates(model, data, factor.solve, q, C, rhs, a_all[k], qdot, qddot_hist[k],
                                    errors[:, k], rhs2, pairs)
        if jacobians is not None:  # three more right-hand sides of the same factorization
            jacobians[k] = factor.solve(-data.C_qi)
        q_hist[k] = q
        scalars.append((r, factor.cond, factor.rank, counts[0], counts[1]))
        if linear_residual is not None:
            linear_residual[k] = factor.residual(qdot[DEPENDENT], rhs)
    seconds = time.perf_counter() - start
    residual, cond, rank, iterations, factorizations = (np.array(column) for column in zip(*scalars))
    return TrajectorySolution(q_hist, qdot_hist, qddot_hist, errors[0], errors[1], errors[2], residual, cond,
                              rank, linear_residual, iterations, factorizations, converged, seconds,
                              jacobians)


def accelerations_and_estimates(model: Model, data, solve, q: np.ndarray, C: np.ndarray, rhs: np.ndarray,
                                a_P: np.ndarray, qdot: np.ndarray, qddot: np.ndarray, errors: np.ndarray,
                                rhs2: np.ndarray | None = None, pairs: np.ndarray | None = None) -> None:
    """Step 3 of a sample after the factorization of C_qd: velocities, accelerations and the first-order
    error estimates (module doc), by triangular solves with that one factorization.

    Any solver of this model can call it with its own ``solve`` (C_qd^-1 applied to a (63,) or (63, m)
    array), so that every solver returns the same fields.

    Parameters
    ----------
    data
        ``model.Data`` after ``evaluate(model, data, q, second=True)`` at ``q``.
    solve : callable
        x = C_qd^-1 b for b of shape (63,) or (63, m).
    q, C : ndarray, shape (66,), (63,)
        The accepted coordinates and C(q) there.
    rhs : ndarray, shape (63,)
        -C_qi v, the velocity equation's right-hand side.
    a_P : ndarray, shape (3,)
        Platform acceleration (m/s^2).
    qdot, qddot : ndarray, shape (66,)
        Output (written in place); ``qdot``'s independent part (the platform velocity) set by the caller.
    errors : ndarray, shape (3, 66)
        Output: dq, dqdot, dqddot (zero in the independent coordinates).
    rhs2, pairs : ndarray, optional
        Work arrays of shapes (63, 2) and (2, 2, 66), reused across samples.
    """
    rhs2 = np.empty((len(DEPENDENT), 2), order="F") if rhs2 is None else rhs2
    pairs = np.empty((2, 2, len(q))) if pairs is None else pairs
    dq, dqdot, dqddot = errors
    # velocities and the Newton correction left over: one solve with two right-hand sides
    rhs2[:, 0], rhs2[:, 1] = rhs, C
    x = solve(rhs2)
    qdot[DEPENDENT] = x[:, 0]
    dq[DEPENDENT] = x[:, 1]
    # accelerations (gamma = -B(qdot, qdot)) and the velocity error -C_qd^-1 B(qdot, dq)
    pairs[0, 0] = pairs[0, 1] = pairs[1, 0] = qdot
    pairs[1, 1] = dq
    B = apply_second_variation(model, data, pairs)
    rhs2[:, 0], rhs2[:, 1] = -B[0] - data.C_qi @ a_P, B[1]
    x = solve(rhs2)
    qddot[DEPENDENT] = x[:, 0]
    qddot[PLATFORM_POSITION] = a_P
    dqdot[DEPENDENT] = -x[:, 1]
    # the acceleration error -C_qd^-1 [B(qddot, dq) + 2 B(qdot, dqdot)]
    pairs[0, 0], pairs[0, 1], pairs[1, 0], pairs[1, 1] = qddot, qdot, dq, dqdot
    B = apply_second_variation(model, data, pairs)
    dqddot[DEPENDENT] = -solve(B[0] + 2.0 * B[1])


def _newton(model: Model, data, q: np.ndarray, factor, Factor, options: Options, context: tuple,
            counts: list[int]):
    """Modified Newton-Raphson on the 63 non-driving rows, updating ``q[DEPENDENT]`` in place.

    Stops when max |C| <= tol_residual, or when the contraction estimate says the next correction is
    below it: with rho = |dq_j| / |dq_(j-1)| the remaining error is about rho / (1 - rho) |dq_j|
    (Hairer & Wanner, *Solving ODEs II*, sec. IV.8), which saves the evaluation after the last step (the
    caller evaluates C and C_q at the result anyway and checks the residual). Under lstsq it also stops
    at a least-squares stationary point: a step below tol_step taken with a fresh factorization.

    Returns
    -------
    factor
        The factorization in use at the end (renewed ones replace the one passed in).
    ok : bool
        Converged (residual, estimate, or stationary point).
    """
    tol = options.tol_residual
    # Under lstsq every step after the first takes a fresh factorization (Gauss-Newton): with a frozen
    # pseudo-inverse the iteration converges to J_old^+ C(q) = 0, not to the least-squares point
    # J(q)^T C(q) = 0 of an inconsistent system.
    frozen_limit = 1 if getattr(Factor, "fresh_each_step", False) else options.max_frozen_iterations
    s_prev, frozen = math.inf, 0  # previous step size, steps taken with the current factorization
    for it in range(options.max_iterations + 1):
        C = constraints(model, q)
        if max_abs(C) <= tol:
            return factor, True
        if it == options.max_iterations:
            return factor, False
        step = factor.solve(C)
        s = max_abs(step)
        if frozen >= frozen_limit or (frozen > 0 and s > options.min_contraction * s_prev):
            # the frozen factorization contracts too slowly: renew it at the current q
            evaluate(model, data, q)
            factor = Factor(data.C_qd, options, context)
            counts[1] += 1
            frozen = 0
            step = factor.solve(C)
            s = max_abs(step)
        q[DEPENDENT] -= step
        counts[0] += 1
        frozen += 1
        if s <= options.tol_step and frozen == 1:
            return factor, True  # a negligible step with fresh factors: (least-squares) stationary point
        if s_prev < math.inf:  # a contraction estimate needs two steps
            rho = s / s_prev
            if rho < 0.5 and rho / (1.0 - rho) * s <= options.tol_estimate:
                return factor, True
        s_prev = s
    return factor, False
