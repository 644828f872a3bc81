"""The step monitor of the Exudyn pipeline: per accepted step, the velocity and acceleration
projections, the torques by virtual power, and the indicators its honest status is computed from.

Solver: Exudyn's generalized-alpha (index 3) with step = the trajectory's dt. Index-3 positions meet
the constraints to the Newton tolerance, its velocities carry an O(dt^2) integration error (measured at
dt = 1 ms: 9.3e-7 rad/s on the paper's path, 5e-5 rad/s on paths at 80 deg elevation), and Exudyn's
index-2 alternative fails on the redundant model (and drifts in position without rods). So with
variant ``velocity=projected`` (default) each accepted step ends with a projection of the velocities
onto Exudyn's own velocity-level constraints C_q(q) qdot + C_t = 0 (``ComputeJacobianAE``,
``ComputeAlgebraicEquations(velocityLevel=True)``), least squares; with the platform prescribed that
fixes qdot uniquely (up to the idle spins), so omega is the exact rate of the realised pose.
``extra['omega_integrator']`` keeps the arm rates of the integrator before each projection and
``extra['velocity_correction']`` the largest |dq| removed (mixed units: m/s and 1/s of Euler-parameter
rates).

Accelerations: ``alpha`` = Exudyn's own accelerations of the arm coordinates (from the arm nodes'
Euler-parameter accelerations). The raw index-3 ones are not consistent with the acceleration-level
constraints (1.4-2.3 rad/s^2 off on rest-to-rest lines, first order in dt), so ``velocity=projected`` projects them
onto C_q qddot = gamma at the projected state (gamma by central differences of Exudyn's velocity-level
equations along qdot, the drive rows from the trajectory's acceleration; same Cholesky factor; read-out
only, the integrator keeps its own); ``velocity=raw`` keeps the raw ones (``extra['alpha_integrator']``).

Torques (with a mass model): tau_i, the actuator torque on arm i about e_t (positive increasing theta_i),
by virtual power from the drive reactions at the consistent state of each sample (``StepMonitor``):
Exudyn's own mass matrix, forces (gravity, quadratic velocity terms) and constraint Jacobian at the
projected q, qdot, qddot. With ``drive=arms`` they are the arm drives' multipliers; with ``drive=platform``
the platform drives' multipliers (the force on the platform) mapped onto the arms. ``extra['tau_integrator']``
has the same from Exudyn's own multipliers (first order in dt; ``velocity=raw`` reports them).

Honest status: each step also computes the amplification of each arm rate by a constraint residual and
the residuals left; ``honest_status`` turns them into ``ill-conditioned`` (a near-singular pose) or,
for raw rates, ``inaccurate``, with one line, when the promise (``Options.abs_theta``,
``abs_omega``, ``abs_alpha``) is not met. ``study/pipelines/exudyn/README.md`` has the numbers.
"""

from __future__ import annotations

import math

import exudyn as exu
import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs

from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.errors import SolverError
from study.pipelines.exudyn.model import DeltaModel, Options, arm_motion, initial_states

def _ep_rate_matrix(p: np.ndarray) -> np.ndarray:
    """G(p), shape (3, 4), of Euler parameters p = (p0, p1, p2, p3): the global angular velocity of a body
    is omega = 2 G(p) p_dot and its angular acceleration 2 (G(p) p_ddot + G(p_dot) p_dot) (Shabana,
    Computational Dynamics, ch. 2; the convention of Exudyn's ``NodeRigidBodyEP``, checked in the tests
    against Exudyn's own AngularVelocity output)."""
    p0, p1, p2, p3 = p
    return np.array([[-p1, p0, -p3, p2], [-p2, p3, p0, -p1], [-p3, -p2, p1, p0]])


#: Step s (s) of the central difference that gives the acceleration-level term of the velocity-level
#: constraints g(q, qdot, t) = C_q qdot + C_t: gamma = -(g(q + s qdot) - g(q - s qdot)) / (2 s) at fixed t
#: (the drive rows' explicit time part is added exactly). Truncation s^2 |d3g/ds3| / 6, with the third
#: derivative ~ |qdot|^3 / Lf^2 ~ 10, gives ~2e-10; roundoff ~1e-16 |C_q qdot| / s ~ 1e-11: both far below
#: the 1e-5 rad/s^2 the accelerations are held to.
GAMMA_STEP = 1e-5

#: The cumulative Jacobian (below) is reset to zero this often (steps): its roundoff grows like
#: steps x 2.2e-16 relative, so at most ~2e-13 of C_q.
JACOBIAN_RESET_STEPS = 1000


def _norm(x: np.ndarray) -> float:
    """Euclidean norm of a vector (math.sqrt of a dot product: a fraction of np.linalg.norm's overhead)."""
    return math.sqrt(x @ x)


class StepMonitor:
    """Post-step user function: the velocity projection, the acceleration projection (read-out), and the
    accuracy indicator of each step, with Exudyn's own constraint equations and Jacobian.

    At the step's end state (q, qdot, qddot), with C_q = Exudyn's constraint Jacobian and N = C_q^T C_q
    (Tikhonov-regularised, ``Options.projection_regularization``) factorised once by Cholesky:

    - velocities: dq = N^-1 C_q^T (C_q qdot + C_t) (least squares); ``projected`` sets qdot <- qdot - dq;
    - accelerations: gamma from ``GAMMA_STEP`` differences of Exudyn's velocity-level equations at
      (q, qdot projected), the drive rows' C_tt from the trajectory's acceleration; then
      ddq = N^-1 C_q^T (C_q qddot - gamma) and alpha from qddot - ddq (read-out only: the integrator's
      state keeps Exudyn's accelerations, which its generalized-alpha recursion uses);
    - torques (with a mass model): r = M qddot - f with Exudyn's M and f (``ComputeMassMatrix``,
      ``ComputeODE2RHS``) at (q, qdot, qddot) projected; the minimum-norm multipliers of C_q^T lambda = r
      are lambda = C_q N^-1 r (r lies in the range of C_q^T, N is regular). Along the redundant directions
      the multipliers are the factorisation's choice, but the drive rows' are unique: for an admissible
      virtual motion delta q (joint rows satisfied), delta q . r = sum_i tau_i delta omega_i, and with
      K[d, i] = c_d . N^-1 e_i (arm i's rate per unit rate of drive row d, since N^-1 c_d is the admissible
      motion of unit drive rate d; the identity for the arm drives, whose rows are the e_i) K tau =
      lambda_drive. The raw torques take Exudyn's own multipliers
      (M qddot + C_q^T lambda = f, hence the sign) at the integrator's state;
    - arm drive (``drive=arms``): the generic joints' rotation rows are replaced by omega . (u_x, e_t, u_z)
      = (0, omega_ref, 0) and their acceleration-level form (see ``step``);
    - indicator: the amplification of arm i's rate by a constraint residual, a_i = sqrt(e_i^T N^-1 e_i)
      with e_i the linear map qdot -> omega_i (it equals the norm of row e_i of C_q^+ and ignores the
      idle forearm spins, which no arm sees), and the residuals left (``run`` turns them into the status).

    Lean: the AE Jacobian is read from a second solver object that only evaluates; ComputeJacobianAE adds
    into that object's matrix, so instead of zeroing the 242 x 242 matrix every step the previous sum is
    subtracted (reset every ``JACOBIAN_RESET_STEPS``); LAPACK is called directly.
    """

    def __init__(self, model: "DeltaModel", settings: exu.SimulationSettings, trajectory: Trajectory,
                 robot: Robot, options: Options, projected: bool):
        mbs = model.mbs
        self.projected = projected
        self.evaluator = exu.MainSolverImplicitSecondOrder()
        self.evaluator.InitializeSolver(mbs, settings)
        self.n_ode2 = mbs.systemData.ODE2Size()
        n_total = self.n_ode2 + mbs.systemData.AEsize()
        self.zeros = np.zeros((n_total, n_total))
        self.previous = None
        self.steps_since_reset = 0
        self.regularization = options.projection_regularization
        self.dt = trajectory.dt
        self.t0 = float(trajectory.t[0])
        self.acceleration = trajectory.acceleration
        # Arm i: its 4 Euler-parameter coordinates (3, 4) and their reference values; B_i (4, 4) with
        # 2 e_t . G(p) = p B_i, i.e. B_i[m, j] = 2 e_t . G(unit_m)[:, j].
        self.arm_ep = np.array([np.asarray(mbs.systemData.GetObjectLTGODE2(model.bodies[f"arm{i + 1}"]))[3:7]
                                for i in range(3)])
        reference = np.asarray(mbs.systemData.GetODE2Coordinates(configuration=exu.ConfigurationType.Reference))
        self.arm_ep_reference = reference[self.arm_ep]
        self.arm_bilinear = np.array([[2.0 * robot.e_t[i] @ _ep_rate_matrix(unit) for unit in np.eye(4)]
                                      for i in range(3)])
        self.maps = np.zeros((self.n_ode2, 3))  # column i: e_i, the map qdot -> omega_i
        self.map_index = (self.arm_ep.ravel(), np.repeat(np.arange(3), 4))
        platform = np.asarray(mbs.systemData.GetObjectLTGODE2(model.bodies["platform"]))
        self.arms = model.drive == "arms"
        # the drive's equation of each coordinate constraint (platform), or the locked rotation about the
        # joint's local y = e_t of each arm's generic joint (its rows: 3 translations, then rotations x, y, z)
        self.drive_rows = np.array([mbs.systemData.GetObjectLTGAE(drive)[4 if self.arms else 0]
                                    for drive in model.drives])
        self.drive_columns = platform[:3]
        if self.arms:
            motion = arm_motion(robot, trajectory)
            self.arm_rate, self.arm_acceleration = motion.velocity, motion.acceleration
            self.rotation_rows = np.array([mbs.systemData.GetObjectLTGAE(drive)[3:6]
                                           for drive in model.drives]).ravel()
            # the joints' axes (u_x, e_t, u_z) = the arms' frames at t_0 (fixed in ground), and the bilinear
            # forms of omega . u in the Euler parameters, as for e_t above: shape (arm, axis, 4, 4)
            start = initial_states(robot, trajectory.position[0], trajectory.velocity[0], False)
            axes = [start[f"arm{i + 1}"].rotation for i in range(3)]
            self.arm_axis_bilinear = np.array([[[2.0 * axes[i][:, a] @ _ep_rate_matrix(unit)
                                                 for unit in np.eye(4)] for a in range(3)] for i in range(3)])
            self.rotation_index = (np.repeat(np.arange(9), 4), np.repeat(self.arm_ep, 3, axis=0).ravel())
        n = trajectory.n
        self.omega_integrator = np.full((n, 3), np.nan)
        self.alpha_integrator = np.full((n, 3), np.nan)
        self.alpha = np.full((n, 3), np.nan)
        self.amplification = np.full((n, 3), np.nan)
        self.correction = np.full(n, np.nan)
        self.rate_correction = np.full((n, 3), np.nan)
        self.velocity_residual = np.full(n, np.nan)
        self.acceleration_residual = np.full(n, np.nan)
        self.position_residual = np.full(n, np.nan)
        self.torques = robot.inertia is not None
        self.tau = np.full((n, 3), np.nan)
        self.tau_integrator = np.full((n, 3), np.nan)
        self.error: str | None = None
        self.done_first = False

    def __call__(self, mbs, t: float) -> bool:
        # Exudyn replaces an exception raised here by a generic message: keep ours and stop the solve.
        try:
            self.step(mbs, int(round((t - self.t0) / self.dt)))
        except Exception as exc:  # reported by run() as a SolverError with this text
            self.error = f"velocity projection failed at t = {t:.4f} s: {type(exc).__name__}: {exc}"
            return False
        return True

    def first_sample(self, mbs, t: float) -> bool:
        """Pre-step user function: the sample at t_0 (the assembled state and Exudyn's initial
        accelerations) at the start of the first step; nothing at later steps."""
        if self.done_first:
            return True
        self.done_first = True
        return self(mbs, t)

    def _jacobian(self, mbs) -> np.ndarray:
        """C_q at the current state, shape (AE rows, ODE2 coordinates)."""
        ev = self.evaluator
        if self.previous is None or self.steps_since_reset == JACOBIAN_RESET_STEPS:
            ev.SetSystemJacobian(self.zeros)
            self.previous, self.steps_since_reset = 0.0, 0
        ev.ComputeJacobianAE(mbs, 1.0, 0.0, 1.0, False)
        total = ev.GetSystemJacobian()[self.n_ode2:, :self.n_ode2]
        C_q = total - self.previous
        self.previous = total
        self.steps_since_reset += 1
        return C_q

    def step(self, mbs, k: int) -> None:
        data, ev, n2 = mbs.systemData, self.evaluator, self.n_ode2
        q = data.GetODE2Coordinates()
        qd = data.GetODE2Coordinates_t()
        qdd = data.GetODE2Coordinates_tt()
        C_q = self._jacobian(mbs)
        ev.ComputeAlgebraicEquations(mbs, False)
        self.position_residual[k] = _norm(ev.GetSystemResidual()[n2:])
        ev.ComputeAlgebraicEquations(mbs, True)
        C_dot = np.array(ev.GetSystemResidual()[n2:])
        # Arm i's rate is linear in its Euler-parameter rates: omega_i = 2 e_t . G(p) p_dot = p_dot . row_i
        # with row_i = p B_i (G is linear in p); the maps e_i are these rows placed in the arms' columns.
        p = self.arm_ep_reference + q[self.arm_ep]
        rows = np.matmul(p[:, None, :], self.arm_bilinear)[:, 0]
        self.maps[self.map_index] = rows.ravel()
        if self.arms:
            # The generic joints' rotation rows become omega_i . (u_x, e_t, u_z) = (0, omega_ref,i(t_k), 0)
            # (u_x, u_z: the joint's fixed axes normal to e_t): Exudyn's generic joint has no offset rate,
            # and its velocity-level rotation rows drift from its position-level ones as the offset grows
            # (measured 2e-10 at 0.6 rad). Positions stay Exudyn's; its own rows give the raw torques below.
            axis_rows = np.matmul(p[:, None, None, :], self.arm_axis_bilinear)[:, :, 0]  # (arm, axis, 4)
            rotation = np.zeros((9, n2))
            rotation[self.rotation_index] = axis_rows.ravel()
            exudyn_rotation_rows = C_q[self.rotation_rows].copy()
            C_q[self.rotation_rows] = rotation
            target = np.zeros((3, 3))
            target[:, 1] = self.arm_rate[k]
            C_dot[self.rotation_rows] = rotation @ qd - target.ravel()

        normal = C_q.T @ C_q
        normal.flat[::n2 + 1] += self.regularization * np.trace(normal) / n2
        factor, info = dpotrf(normal, lower=False, clean=False, overwrite_a=True)
        if info != 0:
            raise SolverError(f"Cholesky of the projection's normal matrix failed (LAPACK info {info})")

        def solve(rhs):
            x, solve_info = dpotrs(factor, rhs, lower=False)
            if solve_info != 0:
                raise SolverError(f"projection solve failed (LAPACK info {solve_info})")
            return x

        dq = solve(C_q.T @ C_dot)
        qd_projected = qd - dq
        self.omega_integrator[k] = (rows * qd[self.arm_ep]).sum(axis=1)
        self.rate_correction[k] = np.abs((rows * dq[self.arm_ep]).sum(axis=1))
        self.correction[k] = np.max(np.abs(dq))
        # what is left of the velocity-level constraints after the projection: C_q (qdot - dq) + C_t
        self.velocity_residual[k] = _norm(C_dot - C_q @ dq)
        inverse_maps = solve(self.maps)  # N^-1 e_i, shape (n2, 3)
        self.amplification[k] = np.sqrt(np.maximum((self.maps * inverse_maps).sum(axis=0), 0.0))
        self.alpha_integrator[k] = self._arm_accelerations(rows, qd, qdd)
        if self.torques:
            # Virtual power (class docstring): K[d, i] = c_d . N^-1 e_i, arm i's rate per unit rate of drive
            # row d along the admissible motion; K tau = lambda_d for drive multipliers lambda_d of
            # C_q^T lambda = M qddot - f. Exudyn's own enter its equations as M qddot + C_q^T lambda = f.
            drive_map = C_q[self.drive_rows] @ inverse_maps
            raw_multipliers = data.GetAECoordinates()[self.drive_rows]
            if self.arms:
                # N^-1 e_i is the admissible motion per unit arm rate i (the e_i are rows of C_q here), so
                # tau_i = -sum_d (c_d . N^-1 e_i) lambda_d over Exudyn's own rotation rows c_d of the arm
                # joints: all three, as its rows about u_x and u_z need not be exactly normal to that
                # motion at large offsets (see above)
                self.tau_integrator[k] = -(exudyn_rotation_rows @ inverse_maps).T @ \
                    data.GetAECoordinates()[self.rotation_rows]
            else:
                self.tau_integrator[k] = np.linalg.solve(drive_map, -raw_multipliers)
        if not (self.projected or self.torques):
            return
        data.SetODE2Coordinates_t(qd_projected)
        # gamma at (q, qdot projected): differences of the velocity-level equations along qdot.
        data.SetODE2Coordinates(q + GAMMA_STEP * qd_projected)
        ev.ComputeAlgebraicEquations(mbs, True)
        ahead = ev.GetSystemResidual()[n2:]
        data.SetODE2Coordinates(q - GAMMA_STEP * qd_projected)
        ev.ComputeAlgebraicEquations(mbs, True)
        gamma = (ev.GetSystemResidual()[n2:] - ahead) / (2.0 * GAMMA_STEP)
        data.SetODE2Coordinates(q)
        if self.arms:
            # rotation rows 2 u . G(p) p_dot = (0, omega_ref,i, 0): 2 u . G(p) p_ddot = (0, alpha_ref,i, 0)
            # (the term 2 u . G(p_dot) p_dot vanishes identically)
            target = np.zeros((3, 3))
            target[:, 1] = self.arm_acceleration[k]
            gamma[self.rotation_rows] = target.ravel()
        else:
            # drive rows c (q_axis - offset(t)): c q_ddot = c a_P(t), the path's own acceleration at t_k
            gamma[self.drive_rows] = C_q[self.drive_rows, self.drive_columns] * self.acceleration[k]
        qdd_projected = qdd - solve(C_q.T @ (C_q @ qdd - gamma))
        self.acceleration_residual[k] = _norm(C_q @ qdd_projected - gamma)
        self.alpha[k] = self._arm_accelerations(rows, qd_projected, qdd_projected)
        if self.torques:
            # Exudyn's own M and f (gravity, quadratic velocity terms) at the consistent state (q, qdot and
            # qddot projected); qdot is already set, qddot is not needed by either.
            ev.ComputeMassMatrix(mbs)
            ev.ComputeODE2RHS(mbs)
            inertial = ev.GetSystemMassMatrix() @ qdd_projected - ev.GetSystemResidual()[:n2]
            # minimum-norm multipliers C_q N^-1 (M qddot - f) of C_q^T lambda = M qddot - f; their drive rows
            # are unique (the redundancy lies in the joint rows), the torques follow by virtual power.
            self.tau[k] = np.linalg.solve(drive_map, C_q[self.drive_rows] @ solve(inertial))
        if not self.projected:
            # raw: the consistent torques above are the indicator only; the integrator keeps its own rates
            data.SetODE2Coordinates_t(qd)

    def _arm_accelerations(self, rows: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """alpha_i = 2 e_t . (G(p) p_ddot + G(p_dot) p_dot) = p_ddot . row_i + p_dot B_i p_dot, shape (3,)."""
        p_dot = qd[self.arm_ep]
        quadratic = np.matmul(np.matmul(p_dot[:, None, :], self.arm_bilinear), p_dot[:, :, None])[:, 0, 0]
        return (rows * qdd[self.arm_ep]).sum(axis=1) + quadratic


def honest_status(t: np.ndarray, monitor: "StepMonitor", robot: Robot, options: Options,
                   projected: bool) -> tuple[str, str]:
    """``("ok", "")`` or a non-ok status and one line, from the predicted errors of each sample.

    With a_i the amplification of arm i's rate by a constraint residual (``StepMonitor``), the first-order
    errors the step leaves are: theta_i ~ a_i |C| (the position-level residual, 2-norm), omega_i ~
    a_i (|C_q qdot + C_t| + |d C_q| |qdot|) with |d C_q| ~ |d theta| / min(L, Lf) (a rotation error of a
    link of length l moves its joint rows by l d theta, per unit of length), and for ``velocity=raw`` the
    arm-rate correction the projection would have made (the integrator's own rate error). ``ill-conditioned``
    when a large a_i (a near-singular pose) carries roundoff-level residuals beyond the promise,
    ``inaccurate`` when the raw rates miss it.
    """
    a = monitor.amplification
    angle_error = a * monitor.position_residual[:, None]
    speed = np.max(np.abs(monitor.omega_integrator), axis=1, keepdims=True)
    rate_error = a * (monitor.velocity_residual[:, None] + angle_error * speed / min(robot.L, robot.Lf))
    alpha_error = a * monitor.acceleration_residual[:, None]
    checks = [("ill-conditioned", "angle", angle_error, options.abs_theta, "rad"),
              ("ill-conditioned", "rate", rate_error, options.abs_omega, "rad/s")]
    if projected:
        checks.append(("ill-conditioned", "acceleration", alpha_error, options.abs_alpha, "rad/s^2"))
    else:
        checks.append(("inaccurate", "raw rate", monitor.rate_correction, options.abs_omega, "rad/s"))
        if monitor.torques:
            # the raw torques against those of the consistent state (computed as the indicator), relative
            # to the chain's peak |tau| on the path
            peak = np.max(np.abs(monitor.tau), axis=0)
            checks.append(("inaccurate", "raw torque", np.abs(monitor.tau_integrator - monitor.tau) / peak,
                           options.rel_tau, "of the chain's peak |tau|"))
    for status, what, error, promise, unit in checks:
        worst = np.nanmax(error)
        if not worst <= promise:
            k, i = np.unravel_index(np.nanargmax(error), error.shape)
            return status, (f"exudyn: predicted {what} error {worst:.3g} {unit} > {promise:g} on chain {i + 1} "
                            f"at t = {t[k]:.4f} s (rate amplification {a[k, i]:.3g} of the constraint residual)")
    return "ok", ""
