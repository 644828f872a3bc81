"""Pipeline ``pinocchio``: the Delta as a Pinocchio tree closed by six 3D point constraints (``model``), in
two modes (README.md in this folder).

- ``mode=inverse``: the platform's translation is prescribed by the path. At each sample Newton solves the
  18 ball-joint gaps for the 18 other coordinates (arms, universal joints, platform rotation), with
  Pinocchio's frame Jacobians and ``integrate``; the velocities from J_u v_u = -J_P V, the accelerations
  from J_u a_u = -J_P A' - J' v (J' v the gaps' classical acceleration at zero joint acceleration). The
  torques by the constrained inverse dynamics: Pinocchio's ``rnea`` gives M a + nle, and
  [S' J_c'] [tau; lambda] = M a + nle (21 equations: 3 actuated arm torques, 18 constraint forces).
- ``mode=forward``: the tree driven by the reference torques along the path (``study.delta.forward
  .PathTorque``: the law at every stage time), from the path's start (solved as in inverse mode) at its
  initial rates, by ``constraintDynamics`` (after ``initConstraintDynamics``, with ``ProximalSettings``
  and Baumgarte gains) and classical RK4 at a fixed step on the configuration manifold (stages by
  ``pinocchio.integrate``), the steps ending on the law's breaks. tau is the input, not a result.

Statuses (one line in ``message``): ``non-finite`` for any non-finite output of Pinocchio (the proximal
solver can return NaN without an error), ``not-converged`` for Newton, ``ill-conditioned`` for a
near-singular J_u, ``inaccurate`` for a forward run whose step-halving estimate or constraint gap exceeds
the stated accuracy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace

import numpy as np

from study.delta.dynamics import require_inertia
from study.delta.forward import (PathTorque, _nodes, _stage_times, _steps_per_piece, estimate_status,
                                 torque_label)
from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.errors import ParameterError
from study.pipelines.pinocchio import model as pm
from study.pipelines.result import PipelineResult
from study.pipelines.spec import MODES, Accuracy, PipelineSpec, Style, absolute, mode_quantities

VARIANTS: dict[str, tuple[str, ...]] = {"mode": MODES, "rods": ("true", "false")}


@dataclass(frozen=True)
class PinocchioOptions:
    """Settings of the pipeline (SI units).

    Attributes
    ----------
    newton_tol : float
        Newton stops when the largest ball-joint gap is below this (m).
    newton_max_iter : int
    cond_limit : float
        Largest 2-norm condition number of J_u (the 18 x 18 gap Jacobian in the unknown coordinates) for
        status ``ok``: the pose error is at most about cond * newton_tol / L.
    step : float
        Forward mode: longest RK4 step (s); each interval between samples (and the law's breaks) takes an
        even number of equal steps (the coarse run of the estimate takes twice the step).
    estimate : bool
        Forward mode: run the step-halving estimate (a second run at twice the step).
    max_halvings : int
        Forward mode: while the run misses its stated accuracy (``inaccurate``), repeat it at half the step,
        at most this many times.
    Kp, Kd : float
        Baumgarte gains of the constraints (1/s^2, 1/s): the constraint acceleration is
        J a + J' v = -Kd J v - Kp gap, damping the drift of the integrated gaps (critically damped at
        Kd = 2 sqrt(Kp); 100 rad/s: far below the RK4 stability limit ~2.8 / step).
    prox_accuracy, prox_mu, prox_max_iter : float, float, int
        ``ProximalSettings`` of ``constraintDynamics``: absolute accuracy, proximal parameter mu (> 0), and
        iterations (the KKT system is solved with mu and refined; 20 iterations reach roundoff here).
    gap_limit : float
        Forward mode: largest ball-joint gap (m) along the run for status ``ok``.
    torque : callable or None
        Forward mode: tau(t) with ``breaks`` and ``label`` (``study.delta.forward.TableTorque``); None: the
        reference torques along the path.
    """

    newton_tol: float = 1e-13
    newton_max_iter: int = 20
    cond_limit: float = 1e6
    step: float = 1e-4
    estimate: bool = True
    max_halvings: int = 2
    Kp: float = 1e4
    Kd: float = 200.0
    prox_accuracy: float = 1e-14
    prox_mu: float = 1e-9
    prox_max_iter: int = 20
    gap_limit: float = 1e-10
    torque: object = None

    def record(self) -> dict:
        """The settings as plain values (the torque source by its label)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "torque"}
        out["torque"] = torque_label(self.torque)
        return out


#: What ``ok`` promises, by mode (measured numbers in README.md).
ACCURACY = {"inverse": Accuracy(abs_theta=1e-11, rel_omega=1e-10, rel_alpha=1e-9, rel_tau=1e-9),
            "forward": Accuracy(abs_theta=1e-9, rel_omega=1e-8, rel_alpha=1e-7)}


class _Solver:
    """One robot's model, data and the position / velocity / acceleration solves with the platform's
    translation prescribed."""

    def __init__(self, robot: Robot, rods: bool, options: PinocchioOptions):
        import pinocchio as pin

        self.pin = pin
        self.robot, self.options = robot, options
        self.delta = pm.build(robot, rods=rods)
        self.model = self.delta.model
        self.data = self.model.createData()
        self.unknown = self.delta.unknown_v
        self.linear = self.delta.platform_linear_v

    def rotation(self, q: np.ndarray) -> np.ndarray:
        i = self.delta.platform_q
        return self.pin.Quaternion(q[i + 6], q[i + 3], q[i + 4], q[i + 5]).toRotationMatrix()

    def _gaps(self, q):
        pin = self.pin
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pm.gaps(self.delta, self.data)

    def _jacobian(self, q):
        self.pin.computeJointJacobians(self.model, self.data, q)
        self.pin.updateFramePlacements(self.model, self.data)
        return pm.gap_jacobian(self.delta, self.data)

    def position(self, q: np.ndarray, P: np.ndarray):
        """Newton on the 18 gaps with the platform at P: (q, largest gap (m), iterations, cond(J_u), and the
        gap Jacobian J (18, nv) at the solution)."""
        q = q.copy()
        q[self.delta.platform_q:self.delta.platform_q + 3] = P
        for iteration in range(self.options.newton_max_iter + 1):
            gap = self._gaps(q)
            worst = float(np.max(np.abs(gap)))
            if not np.isfinite(worst) or worst <= self.options.newton_tol:
                break
            if iteration == self.options.newton_max_iter:
                break
            J_u = self._jacobian(q)[:, self.unknown]
            dv = np.zeros(self.model.nv)
            dv[self.unknown] = -np.linalg.solve(J_u, gap)
            # the platform's update has no linear part: integrate() turns it about its centre, P stays
            q = self.pin.integrate(self.model, q, dv)
            q[self.delta.platform_q:self.delta.platform_q + 3] = P
        J = self._jacobian(q)
        cond = float(np.linalg.cond(J[:, self.unknown]))
        return q, worst, iteration, cond, J

    def velocity(self, q: np.ndarray, V: np.ndarray, J: np.ndarray) -> np.ndarray:
        """v with the platform's linear velocity V (world) and J v = 0 (the gaps' rates)."""
        v = np.zeros(self.model.nv)
        v[self.linear] = self.rotation(q).T @ V  # a free-flyer's linear velocity is in its own frame
        v[self.unknown] = -np.linalg.solve(J[:, self.unknown], J[:, self.linear] @ v[self.linear])
        return v

    def acceleration(self, q: np.ndarray, v: np.ndarray, A: np.ndarray, J: np.ndarray) -> np.ndarray:
        """a with the platform's acceleration A (world) and J a + J' v = 0."""
        pin = self.pin
        pin.forwardKinematics(self.model, self.data, q, v, np.zeros(self.model.nv))
        pin.updateFramePlacements(self.model, self.data)
        drift = pm.gap_drift(self.delta, self.data)
        a = np.zeros(self.model.nv)
        w = v[self.delta.platform_v + 3:self.delta.platform_v + 6]
        # v_local = R' dP/dt, so d v_local / dt = R' A - w x v_local (w the platform's angular velocity)
        a[self.linear] = self.rotation(q).T @ A - np.cross(w, v[self.linear])
        a[self.unknown] = -np.linalg.solve(J[:, self.unknown], J[:, self.linear] @ a[self.linear] + drift)
        return a

    def torques(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, J: np.ndarray):
        """Constrained inverse dynamics: M a + nle = S' tau + J' lambda, solved for the 3 arm torques and
        the 18 constraint forces (world axes, N). Returns tau (3,) and the residual of the 21 equations."""
        rhs = self.pin.rnea(self.model, self.data, q, v, a)  # M a + nle, gravity included
        S = np.zeros((self.model.nv, 3))
        S[self.delta.arm_v, np.arange(3)] = 1.0
        K = np.hstack([S, J.T])
        x = np.linalg.solve(K, rhs)
        return x[:3], float(np.max(np.abs(K @ x - rhs)))


def _platform_angle(R: np.ndarray) -> float:
    """Rotation angle of R (rad), accurate near zero (from the skew part)."""
    skew = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return float(np.arctan2(np.linalg.norm(skew), 0.5 * (np.trace(R) - 1.0)))


def _run_inverse(solver: _Solver, robot: Robot, trajectory: Trajectory):
    n = trajectory.n
    theta, omega, alpha, tau = (np.full((n, 3), np.nan) for _ in range(4))
    residual, cond, angles = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    worst_newton, worst_balance = 0.0, 0.0
    q = pm.home_configuration(robot, solver.delta)
    status, message = "ok", ""
    for k in range(n):
        q, gap, iterations, cond[k], J = solver.position(q, trajectory.position[k])
        v = solver.velocity(q, trajectory.velocity[k], J)
        a = solver.acceleration(q, v, trajectory.acceleration[k], J)
        tau[k], balance = solver.torques(q, v, a, J)
        theta[k], omega[k], alpha[k] = q[solver.delta.arm_q], v[solver.delta.arm_v], a[solver.delta.arm_v]
        residual[k] = gap
        angles[k] = _platform_angle(solver.rotation(q))
        worst_newton, worst_balance = max(worst_newton, iterations), max(worst_balance, balance)
        finite = all(np.isfinite(x).all() for x in (q, v, a, tau[k]))
        if status == "ok" and not finite:
            status, message = "non-finite", f"Pinocchio returned non-finite values at t = {trajectory.t[k]:.4f} s"
        elif status == "ok" and not gap <= solver.options.newton_tol:
            status, message = "not-converged", (f"Newton left a ball-joint gap of {gap:.2g} m > "
                                                f"{solver.options.newton_tol:g} m at t = {trajectory.t[k]:.4f} s")
        elif status == "ok" and not cond[k] <= solver.options.cond_limit:
            status, message = "ill-conditioned", (f"cond(J_u) = {cond[k]:.3g} > {solver.options.cond_limit:g} at "
                                                  f"t = {trajectory.t[k]:.4f} s")
    # theta by continuity (the revolute coordinate is not wrapped; as the closed form, np.unwrap is a no-op
    # away from +/- pi)
    extra = {"platform_angles": angles, "newton_iterations": np.array([worst_newton])}
    return theta, omega, alpha, tau, trajectory.position.copy(), residual, cond, status, message, extra, {
        "max_newton_iterations": int(worst_newton), "max_dynamics_residual": worst_balance}


class _Forward:
    """constraintDynamics of the tree and RK4 on its configuration manifold."""

    def __init__(self, solver: _Solver, options: PinocchioOptions):
        pin = solver.pin
        self.pin, self.solver, self.model = pin, solver, solver.model
        self.data = self.model.createData()
        self.cmodels, self.cdatas = pm.constraints(solver.delta, options.Kp, options.Kd)
        pin.initConstraintDynamics(self.model, self.data, self.cmodels, self.cdatas)
        self.prox = pin.ProximalSettings(options.prox_accuracy, options.prox_mu, options.prox_max_iter)
        self.arm_v = solver.delta.arm_v
        self.count = 0
        self.max_prox_iter = 0

    def acceleration(self, q, v, tau_arms):
        tau = np.zeros(self.model.nv)
        tau[self.arm_v] = tau_arms
        a = self.pin.constraintDynamics(self.model, self.data, q, v, tau, self.cmodels, self.cdatas, self.prox)
        self.count += 1
        self.max_prox_iter = max(self.max_prox_iter, self.prox.iter)
        return np.array(a)

    def run(self, nodes, steps, times, tau, q0, v0):
        """States at the nodes; None and the time where a state or acceleration is not finite."""
        pin, model = self.pin, self.model
        qs, vs = [q0.copy()], [v0.copy()]
        q, v = q0.copy(), v0.copy()
        j = 0
        for piece, m in enumerate(steps):
            h = (nodes[piece + 1] - nodes[piece]) / m
            for _ in range(m):
                t3 = tau[j]
                a1 = self.acceleration(q, v, t3[0])
                v1 = v
                q2 = pin.integrate(model, q, 0.5 * h * v1)
                v2 = v + 0.5 * h * a1
                a2 = self.acceleration(q2, v2, t3[1])
                q3 = pin.integrate(model, q, 0.5 * h * v2)
                v3 = v + 0.5 * h * a2
                a3 = self.acceleration(q3, v3, t3[1])
                q4 = pin.integrate(model, q, h * v3)
                v4 = v + h * a3
                a4 = self.acceleration(q4, v4, t3[2])
                q = pin.integrate(model, q, (h / 6.0) * (v1 + 2.0 * v2 + 2.0 * v3 + v4))
                v = v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
                if not (np.isfinite(q).all() and np.isfinite(v).all()):
                    return None, None, float(times[j, 0])
                j += 1
            qs.append(q.copy())
            vs.append(v.copy())
        return np.array(qs), np.array(vs), None


def _run_forward(solver: _Solver, robot: Robot, trajectory: Trajectory, rods: bool, options: PinocchioOptions):
    torque = options.torque if options.torque is not None else PathTorque(robot, trajectory, rods=rods)
    # the start: the path's first sample solved as in inverse mode (Pinocchio's Newton and Jacobians)
    q0, gap0, _, _, J0 = solver.position(pm.home_configuration(robot, solver.delta), trajectory.position[0])
    v0 = solver.velocity(q0, trajectory.velocity[0], J0)
    fwd = _Forward(solver, options)
    t = trajectory.t
    nodes = _nodes(t, torque.breaks)
    is_output = np.isin(nodes, t)
    steps = _steps_per_piece(nodes, options.step, even=options.estimate)
    runs = []
    for s in ([steps, steps // 2] if options.estimate else [steps]):
        times = _stage_times(nodes, s)
        tau = np.asarray(torque(times.ravel())).reshape(len(times), 3, 3)
        qs, vs, failed_at = fwd.run(nodes, s, times, tau, q0, v0)
        if qs is None:
            return None, f"Pinocchio's constraintDynamics returned non-finite values at t = {failed_at:.6f} s"
        runs.append((qs[is_output], vs[is_output]))
    (qs, vs) = runs[0]
    tau_out = np.asarray(torque(t)).reshape(len(t), 3)
    n = len(t)
    theta, omega = qs[:, solver.delta.arm_q], vs[:, solver.delta.arm_v]
    alpha = np.array([fwd.acceleration(qs[k], vs[k], tau_out[k])[solver.delta.arm_v] for k in range(n)])
    P = qs[:, solver.delta.platform_q:solver.delta.platform_q + 3]
    residual = np.array([np.max(np.abs(solver._gaps(qs[k]))) for k in range(n)])
    angles = np.array([_platform_angle(solver.rotation(qs[k])) for k in range(n)])
    if options.estimate:
        qc, vc = runs[1]
        # step halving: (y_h - y_2h) / 15 for a global h^4 error
        error_theta = np.abs(theta - qc[:, solver.delta.arm_q]) / 15.0
        error_omega = np.abs(omega - vc[:, solver.delta.arm_v]) / 15.0
        alpha_c = np.array([fwd.acceleration(qc[k], vc[k], tau_out[k])[solver.delta.arm_v] for k in range(n)])
        error_alpha = np.abs(alpha - alpha_c) / 15.0
    else:
        error_theta = error_omega = error_alpha = np.full((n, 3), np.nan)
    out = dict(theta=theta, omega=omega, alpha=alpha, P=P, residual=residual, angles=angles, tau=tau_out,
               error_theta=error_theta, error_omega=error_omega, error_alpha=error_alpha, gap0=gap0,
               evaluations=fwd.count, max_prox_iter=fwd.max_prox_iter, steps=int(steps.sum()),
               max_step=float(np.max(np.diff(nodes) / steps)))
    return out, ""


def _forward_status(out: dict, options: PinocchioOptions) -> tuple[str, str]:
    """A forward run's status from its own indicators: finite output, the start's Newton gap, the
    step-halving estimate against the stated accuracy, the ball-joint gaps along the run."""
    if not all(np.isfinite(out[k]).all() for k in ("theta", "omega", "alpha", "P", "residual")):
        return "non-finite", "Pinocchio's constraintDynamics returned non-finite values"
    if not out["gap0"] <= options.newton_tol:
        return "not-converged", (f"Newton left a ball-joint gap of {out['gap0']:.2g} m > {options.newton_tol:g} m "
                                 "at the start")
    status, message = estimate_status(out["error_theta"], out["error_omega"], out["error_alpha"], out["omega"],
                                      out["alpha"], ACCURACY["forward"],
                                      f"RK4 step halving (step {out['max_step']:.3g} s)")
    if status == "ok" and not np.max(out["residual"]) <= options.gap_limit:
        return "inaccurate", (f"ball-joint gap {np.max(out['residual']):.2g} m > {options.gap_limit:g} m "
                              "(constraint drift)")
    return status, message


def run(robot: Robot, trajectory: Trajectory, variant: dict, options=None) -> PipelineResult:
    """Pipeline ``pinocchio`` (module docstring); ``options`` a ``PinocchioOptions`` or None."""
    require_inertia(robot)
    options = options if options is not None else PinocchioOptions()
    if not isinstance(options, PinocchioOptions):
        raise ParameterError(f"pinocchio options must be PinocchioOptions, got {type(options).__name__}")
    rods = variant.get("rods", "true") == "true"
    mode = variant.get("mode", "inverse")
    start = time.perf_counter()
    solver = _Solver(robot, rods, options)
    setup = time.perf_counter() - start
    start = time.perf_counter()
    settings = options.record()
    if mode == "inverse":
        (theta, omega, alpha, tau, P, residual, cond, status, message, extra,
         info) = _run_inverse(solver, robot, trajectory)
        settings.update(info)
    else:
        run_options, evaluations = options, 0
        for halving in range(options.max_halvings + 1):
            # a violent path (a 2 ms rest-to-rest move) needs a finer step than the default: halve it while
            # the run misses its stated accuracy
            out, failure = _run_forward(solver, robot, trajectory, rods, run_options)
            if out is None:
                n = trajectory.n
                nan = np.full((n, 3), np.nan)
                return PipelineResult("pinocchio", dict(variant), trajectory.t, nan, nan.copy(), nan.copy(),
                                      np.full(n, np.nan), alpha=nan.copy(), status="non-finite", message=failure,
                                      setup_seconds=setup, solve_seconds=time.perf_counter() - start,
                                      options=settings)
            evaluations += out["evaluations"]
            status, message = _forward_status(out, run_options)
            if status != "inaccurate" or not options.estimate:
                break
            if halving < options.max_halvings:
                run_options = replace(run_options, step=0.5 * out["max_step"])  # half the step it took
        theta, omega, alpha, P, residual = out["theta"], out["omega"], out["alpha"], out["P"], out["residual"]
        tau, cond = None, None
        extra = {"platform_angles": out["angles"], "tau_input": out["tau"], "error_theta": out["error_theta"],
                 "error_omega": out["error_omega"], "error_alpha": out["error_alpha"]}
        settings.update(n_evaluations=evaluations, max_prox_iterations=out["max_prox_iter"],
                        steps=out["steps"], max_step=out["max_step"], halvings=halving)
    elapsed = time.perf_counter() - start
    return PipelineResult("pinocchio", dict(variant), trajectory.t, theta, omega, P, residual, cond=cond,
                          alpha=alpha, tau=tau, status=status, message=message, setup_seconds=setup,
                          solve_seconds=elapsed, options=settings, extra=extra)


def describe(robot: Robot, variant: dict) -> dict:
    """The model's counts: bodies, joints, coordinates, constraint rows, rank and mobility at home."""
    import pinocchio as pin

    rods = variant.get("rods", "true") == "true"
    delta = pm.build(robot, rods=rods)
    model, data = delta.model, delta.model.createData()
    q = pm.home_configuration(robot, delta)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = pm.gap_jacobian(delta, data)
    rank = int(np.linalg.matrix_rank(J))
    return {"pipeline": "pinocchio", "bodies": len(model.inertias) - 1, "coordinates": model.nq,
            "velocity_coordinates": model.nv,
            "joints": {"revolute": 3, "universal": 6, "free-flyer": 1},
            "constraints": {"point_3d": 6, "rows": int(J.shape[0])}, "rank": rank, "dof": model.nv - rank,
            "redundant": int(J.shape[0]) - rank,
            "note": ("Pinocchio tree in code: arms on revolute joints, forearms on universal joints (no spin "
                     "inertia), a free-flyer point-mass platform, six CONTACT_3D ball joints"
                     + ("; rods as point masses at d1, d2" if rods else "; no rods"))}


SPEC = PipelineSpec(
    name="pinocchio", run=run, describe=describe, variants=VARIANTS, label="pinocchio", colour="tab:cyan",
    marker="p", styles={"mode=forward": Style("#008b8b", "h"), "rods=false": Style("#9edae5", "H")},
    summary="the Delta as a Pinocchio tree with six 3D point constraints (inverse: Newton and the KKT "
            "inverse dynamics; forward: constraintDynamics and RK4)",
    quantities=("theta", "omega", "alpha", "tau"),
    variant_quantities=mode_quantities(("theta", "omega", "alpha", "tau")),
    packages=("pin",), sources=("study/pipelines/pinocchio", "study/delta/forward.py", "study/delta/dynamics.py"),
    needs_inertia=True,
    accuracy=lambda variant: ACCURACY[variant.get("mode", "inverse")],
    # inverse: Newton to 1e-13 m and direct solves, deterministic to roundoff (torques of order 10 N m);
    # forward: ~1e4 RK4 steps of roundoff on errors of ~1e-13 rad
    tolerances=lambda variant: (absolute(theta=1e-12, omega=1e-11, alpha=1e-9, tau=1e-9, residual=1e-12)
                                if variant.get("mode", "inverse") == "inverse" else
                                absolute(theta=1e-11, omega=1e-10, alpha=1e-8, tau=1e-9, residual=1e-11)),
    forward_options=PinocchioOptions,
)
