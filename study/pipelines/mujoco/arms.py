"""The arm-actuated robot of pipeline ``mujoco`` (``drive=arms``): build, consistent states, inverse
torques, tracking.

drive=arms. The arms are driven along the closed-form angles of the path
(``study.delta.kinematics``: the drive's command, as a controller would compute it); the rest of the
mechanism, free platform included, is MuJoCo's. At every sample a **consistent state** is assembled:
qpos by Gauss-Newton on ``efc_pos`` over every non-arm coordinate, qvel from efc_J qvel = 0 and qacc from
efc_J qacc = -d(efc_J)/dt qvel (``constraint_bias``, from ``mj_jacDot``). The torques come from MuJoCo's
own dynamics at that state: ``mj_inverse`` with the constraint solver disabled gives
Q = M qacc + qfrc_bias - qfrc_passive, and Q = B tau + efc_J^T lambda is solved for tau (``inverse_torques``).
With the constraints enabled, ``mj_inverse`` inverts MuJoCo's *soft* constraint model instead, and at a
consistent state that is far from the rigid reactions (measured on the pick-and-place cycle: 42-54 % of
the peak torque off, 51 N m left on the other coordinates); its inverse dynamics is also documented not
to match the RK4 integrator (google-deepmind/mujoco#1818), which is why the state is the assembled one,
not the integrator's.

The first sample is assembled by continuation from the home pose (``approach_arms``: the arms turned from
theta = 0 to the command in steps of at most ``Options.approach_angle_step``), so that the free platform
keeps the assembly mode of home; Gauss-Newton straight from home did not converge on some reachable
starts (gap 0.2 m) and put the platform at its mirror pose on others. Every assembled pose is checked: each
arm on the elbow-out branch of MuJoCo's own platform (``rig.wrong_branch``) and the platform within
``Options.platform_accuracy`` of the path's P; else the status is ``inaccurate``.

- ``method=projected``: theta, omega, alpha are the command; tau the inverse torques; ``platform`` and
  ``extra["platform_angles"]`` (the rotation vector of the free joint's quaternion, rad) are where
  MuJoCo's assembly puts the platform: the kinematic claim with the arms driven.
- ``method=native``: a tracking forward simulation (RK4) from the consistent initial state, each arm
  driven by the inverse torques as feed-forward plus a weak servo on the command (``Options.tracking_kp``,
  ``tracking_kv``), both linear in time over each sample (activations with integrator dynamics, as the
  platform drive above); theta, omega, alpha = qpos, qvel, qacc of the hinges, tau = their
  ``qfrc_actuator``. The status compares the motion (theta, omega and alpha) with the command and the
  servo's torque with the feed-forward (``_tracking_status``); ``extra["tau_servo"]`` is the servo's
  share.

Measured (``README.md`` here): ``projected`` within 4e-12 of the chain's peak |tau| on
cycloidal lines and the pick-and-place cycle (roundoff), platform on the path to 2e-12 m, rotation 1e-13 rad;
``native`` within 2.4e-5 (lines) and 3.2e-4 (cycle) of the peak, platform rotation 1.8e-6 / 8.5e-6 rad.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.errors import SolverError
from study.pipelines.mujoco.mjcf import ModelSettings, robot_xml
from study.pipelines.mujoco.options import Options
from study.pipelines.mujoco.rig import (ARM_JOINTS, _lstsq, _warm_start, connect_bias, substeps_per_sample,
                                        wrong_branch)
from study.pipelines.result import PipelineResult

#: Label of the torques of method=projected with drive=arms (written into ``message``).
INVERSE_MESSAGE = ("arms driven by the closed-form angles; tau = MuJoCo's mj_inverse (constraints off) at the "
                   "assembled consistent state, multipliers by least squares on efc_J")
TRACKING_MESSAGE = ("arms driven by torques in MuJoCo's forward simulation (RK4): feed-forward = mj_inverse at the "
                    "consistent states, plus the servo's correction; tau = qfrc_actuator")


@dataclass
class _ArmDelta:
    """The arm-actuated model (``mjcf.robot_xml(drive="arms")``) and the addresses read by name."""

    model: mujoco.MjModel
    data: mujoco.MjData
    settings: ModelSettings
    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    dependent_dof: np.ndarray
    platform_qpos: int
    eq_body1: np.ndarray
    eq_body2: np.ndarray
    rows: int
    servo: np.ndarray
    feedforward: np.ndarray


def build_arms(robot: Robot, rods: bool = True, options: Options | None = None, dt: float | None = None,
               feedforward: bool = True) -> _ArmDelta:
    """Compile the arm-actuated MJCF (the pipeline's tracking form: servo setpoints and feed-forward
    torques as activations, ``mjcf.robot_xml(feedforward=True)``) and look it up by name.

    The servo gains are ``options.tracking_kp`` and ``tracking_kv``; timestep and softness as in ``build``.
    """
    options = options or Options()
    timestep = options.max_timestep if dt is None else dt / substeps_per_sample(dt, options)
    settings = replace(options.model, timestep=timestep,
                       solref=(options.timeconst_steps * timestep, options.model.solref[1]),
                       servo_kp=options.tracking_kp, servo_kv=options.tracking_kv)
    try:
        model = mujoco.MjModel.from_xml_string(robot_xml(robot, rods=rods, settings=settings, drive="arms",
                                                         feedforward=feedforward))
    except ValueError as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise SolverError(f"MuJoCo refused the generated MJCF: {first}") from None
    arm_dof = np.array([int(model.joint(n).dofadr[0]) for n in ARM_JOINTS])

    def actuators(prefix):
        return np.array([model.actuator(f"{prefix}{i}").id for i in (1, 2, 3)], dtype=int)

    return _ArmDelta(model, mujoco.MjData(model), settings,
                     np.array([int(model.joint(n).qposadr[0]) for n in ARM_JOINTS]), arm_dof,
                     np.setdiff1d(np.arange(model.nv), arm_dof), int(model.joint("platform").qposadr[0]),
                     model.eq_obj1id.copy(), model.eq_obj2id.copy(), 3 * model.neq, actuators("arm"),
                     actuators("feedforward") if feedforward else np.zeros(0, dtype=int))


def _arm_residual(delta: _ArmDelta) -> tuple[np.ndarray, np.ndarray]:
    """``efc_pos`` (3 neq,) m and ``efc_J`` (3 neq, nv) of the connects at the current qpos."""
    m, d = delta.model, delta.data
    mujoco.mj_fwdPosition(m, d)
    n = delta.rows
    if d.nefc != n:
        raise SolverError(f"expected {n} equality rows only, MuJoCo made {d.nefc} constraint rows")
    return d.efc_pos[:n].copy(), d.efc_J[: n * m.nv].reshape(n, m.nv).copy()


def constraint_bias(delta: _ArmDelta) -> np.ndarray:
    """d(efc_J)/dt qvel (m/s^2), shape (3 neq,), of the current state (``rig.connect_bias``; call after
    ``mj_forward``): a consistent acceleration satisfies efc_J qacc = -constraint_bias."""
    return connect_bias(delta.model, delta.data)


def approach_arms(delta: _ArmDelta, theta: np.ndarray, options: Options) -> None:
    """Assemble the robot at the arm angles ``theta`` (3,) rad by continuation from its home pose (qpos0,
    assembled at theta = 0): the arms are turned there along a straight line in steps of at most
    ``options.approach_angle_step`` (rad), each Gauss-Newton solve warm-started from the last, so that the
    free platform stays in the assembly mode of home. (Gauss-Newton from home straight to a far start
    did not converge, gap 1.28 m, or converged to the platform's mirror pose above the base.)"""
    m, d = delta.model, delta.data
    d.qpos[:] = m.qpos0
    theta = np.asarray(theta, dtype=float)
    theta0 = d.qpos[delta.arm_qpos].copy()
    steps = max(1, math.ceil(float(np.max(np.abs(theta - theta0))) / options.approach_angle_step))
    zero = np.zeros(3)
    for s in range(1, steps + 1):
        assemble_arms(delta, theta0 + (theta - theta0) * (s / steps), zero, zero, options)


@dataclass
class ConsistentState:
    """A state on the constraint manifold with the arms at given theta, omega, alpha.

    Attributes
    ----------
    qacc : ndarray, shape (nv,)
        Accelerations: the arms' alpha, the rest from efc_J qacc = -d(efc_J)/dt qvel.
    C_q : ndarray, shape (3 neq, nv)
        ``efc_J`` at the state.
    iterations, rank : int
        Gauss-Newton iterations; numerical rank of the dependent columns of C_q.
    cond : float
    svd : tuple of ndarray
        The truncated SVD (U, s, Vt) of the dependent columns of C_q.
    """

    qacc: np.ndarray
    C_q: np.ndarray
    iterations: int
    rank: int
    cond: float
    svd: tuple


def assemble_arms(delta: _ArmDelta, theta: np.ndarray, omega: np.ndarray, alpha: np.ndarray,
                  options: Options) -> ConsistentState:
    """Put the arms at ``theta`` (3,) rad moving at ``omega`` (3,) rad/s, accelerating at ``alpha`` (3,)
    rad/s^2, and close every loop: positions by Gauss-Newton on ``efc_pos`` over the other coordinates
    (the free platform included), velocities from efc_J qvel = 0, accelerations from
    efc_J qacc = -d(efc_J)/dt qvel (minimum-norm least squares: without rods the forearm spins are a null
    space). Starts from the current qpos; leaves ``data`` at the state (``mj_forward`` done)."""
    m, d = delta.model, delta.data
    dep, arm = delta.dependent_dof, delta.arm_dof
    d.qpos[delta.arm_qpos] = theta
    step = np.zeros(m.nv)
    for iteration in range(options.assembly_max_iterations + 1):
        C, C_q = _arm_residual(delta)
        if np.max(np.abs(C)) < options.assembly_tolerance:
            break
        if iteration == options.assembly_max_iterations:
            raise SolverError(f"loop closure did not converge in {options.assembly_max_iterations} "
                              f"Gauss-Newton iterations (gap {np.max(np.abs(C)):.3e} m)")
        dq, _, _ = _lstsq(C_q[:, dep], -C, options.rank_tolerance)
        step[:] = 0.0
        step[dep] = dq
        mujoco.mj_integratePos(m, d.qpos, step, 1.0)
    # One SVD of the dependent columns serves the velocities, the accelerations and (transposed) the
    # reactions of inverse_torques: minimum-norm least squares with the rank cut of _lstsq.
    U, sv, Vt = np.linalg.svd(C_q[:, dep], full_matrices=False)
    keep = sv > options.rank_tolerance * sv[0]
    svd = (U[:, keep], sv[keep], Vt[keep])
    d.qvel[:] = 0.0
    d.qvel[arm] = omega
    d.qvel[dep] = _solve_svd(svd, -C_q[:, arm] @ omega)
    mujoco.mj_forward(m, d)
    qacc = np.zeros(m.nv)
    qacc[arm] = alpha
    qacc[dep] = _solve_svd(svd, -C_q[:, arm] @ alpha - constraint_bias(delta))
    return ConsistentState(qacc, C_q, iteration, int(keep.sum()), float(sv[0] / sv[keep][-1]), svd)


def _solve_svd(svd, b: np.ndarray, transpose: bool = False) -> np.ndarray:
    """Minimum-norm least squares A x = b (or A^T x = b) from the truncated SVD (U, s, Vt) of A."""
    U, sv, Vt = svd
    if transpose:
        return U @ ((Vt @ b) / sv)
    return Vt.T @ ((U.T @ b) / sv)


def inverse_torques(delta: _ArmDelta, state: ConsistentState, options: Options) -> tuple[np.ndarray, float]:
    """Arm torques (N m), shape (3,), of the consistent state in ``data``, from MuJoCo's own dynamics.

    ``mj_inverse`` with the constraint solver disabled gives Q = M qacc + qfrc_bias - qfrc_passive (inertia,
    Coriolis, gravity: MuJoCo's own), the generalized force the motion needs. It is the arm torques plus
    the connects' reactions, Q = B tau + C_q^T lambda: the dependent rows give lambda (least squares; the
    rods make rows redundant, which leaves lambda but not tau undetermined), the arm rows tau.
    Constraints are disabled because MuJoCo's inverse of its *soft* constraints would return the
    regularized forces of its own constraint model, not the rigid reactions (MuJoCo documentation,
    "Computation: inverse dynamics"; and its inverse is documented not to match the RK4 integrator,
    google-deepmind/mujoco#1818: the state here is consistent, not the integrator's).

    Returns
    -------
    tau : ndarray, shape (3,)
    residual : float
        |C_q,dep^T lambda - Q_dep| / max(|Q|, 1 N m): the part of the motion's generalized force that no
        reaction explains (roundoff, plus the forearm spins' own inertia without rods).
    """
    m, d = delta.model, delta.data
    flag = int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d.qacc[:] = state.qacc
    m.opt.disableflags |= flag
    try:
        mujoco.mj_inverse(m, d)
    finally:
        m.opt.disableflags &= ~flag
    Q = d.qfrc_inverse.copy()
    dep, arm = delta.dependent_dof, delta.arm_dof
    J = state.C_q
    lam = _solve_svd(state.svd, Q[dep], transpose=True)
    residual = float(np.max(np.abs(J[:, dep].T @ lam - Q[dep])) / max(np.max(np.abs(Q)), 1.0))
    return Q[arm] - J[:, arm].T @ lam, residual


def _rotation_vector(quaternion: np.ndarray) -> np.ndarray:
    """Rotation vectors (rad), shape (n, 3), of unit quaternions (w, x, y, z), shape (n, 4)."""
    q = quaternion * np.where(quaternion[:, :1] < 0.0, -1.0, 1.0)  # the short way round
    sin_half = np.linalg.norm(q[:, 1:], axis=1)
    angle = 2.0 * np.arctan2(sin_half, q[:, 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(sin_half > 0.0, angle / sin_half, 2.0)
    return q[:, 1:] * scale[:, None]


def run_arms(robot: Robot, trajectory: Trajectory, variant: dict, options: Options) -> PipelineResult:
    """drive=arms: the arms follow the closed-form angles of the path (the drive's command); see the module
    docstring. ``method=projected``: consistent states and mj_inverse torques; ``native``: a tracking
    forward simulation with those torques as feed-forward."""
    from study.delta.dynamics import require_inertia
    from study.delta.kinematics import arm_accelerations, arm_rates, inverse_kinematics

    require_inertia(robot)
    start = time.perf_counter()
    rods = variant["rods"] == "true"
    method = variant["method"]
    t, P, V, A = trajectory.t, trajectory.position, trajectory.velocity, trajectory.acceleration
    n = trajectory.n
    # The drive's command: the arm motion that puts the platform on the path (the reference kinematics).
    theta_cmd = np.unwrap(inverse_kinematics(robot, P), axis=0)
    omega_cmd = arm_rates(robot, P, theta_cmd, V)
    alpha_cmd = arm_accelerations(robot, P, theta_cmd, omega_cmd, V, A)
    dt = trajectory.dt
    substeps = substeps_per_sample(dt, options)
    delta = build_arms(robot, rods=rods, options=options, dt=dt, feedforward=True)
    m, d = delta.model, delta.data
    setup = time.perf_counter() - start

    start = time.perf_counter()
    tau_inverse = np.empty((n, 3))
    qpos = np.empty((n, m.nq))
    cond = np.empty(n)
    rank = np.empty(n, dtype=int)
    gaps = np.empty(n)
    inverse_residual = np.empty(n)
    for k in range(n):
        if k > 0:
            _warm_start(m, d, t[k] - t[k - 1])
        else:
            approach_arms(delta, theta_cmd[0], options)
        state = assemble_arms(delta, theta_cmd[k], omega_cmd[k], alpha_cmd[k], options)
        if k == 0:
            initial = (d.qpos.copy(), d.qvel.copy())
        gaps[k] = np.max(np.linalg.norm(d.efc_pos[:delta.rows].reshape(-1, 3), axis=1))
        tau_inverse[k], inverse_residual[k] = inverse_torques(delta, state, options)
        qpos[k] = d.qpos
        cond[k], rank[k] = state.cond, state.rank
    inverse_seconds = time.perf_counter() - start
    # Where MuJoCo's assembly puts the platform with the arms at the command, against the path's P: a pose
    # in the other assembly mode (or on another arm branch) closes every loop too, but is not the path's.
    assembled = qpos[:, delta.platform_qpos:delta.platform_qpos + 3]
    platform_error = np.linalg.norm(assembled - P, axis=1)
    pose_message = wrong_branch(robot, t, assembled, qpos[:, delta.arm_qpos])
    if not pose_message and not np.max(platform_error) <= options.platform_accuracy:
        k = int(np.argmax(np.where(np.isfinite(platform_error), platform_error, np.inf)))
        pose_message = (f"mujoco: the assembled platform is {platform_error[k]:.3g} m from the path's P at "
                        f"t = {t[k]:.4f} s (> {options.platform_accuracy:g} m): not the path's pose")
    extra = {"tau_inverse_residual": inverse_residual, "assembled_platform_error": platform_error}
    if method == "projected":
        theta, omega, alpha, tau = theta_cmd.copy(), omega_cmd.copy(), alpha_cmd.copy(), tau_inverse
        label = f"projected: {INVERSE_MESSAGE}"
        bad = inverse_residual > options.inverse_residual_tolerance
        if bad.any():
            k = int(np.argmax(inverse_residual))
            status, message = "inaccurate", (f"mujoco: the reactions leave {inverse_residual[k]:.3g} of the "
                                             f"generalized force unexplained at t = {t[k]:.4f} s")
        else:
            status, message = "ok", label
    else:
        # The tracking simulation: from the consistent initial state, the servo's setpoint (an activation,
        # d act/dt = ctrl) and the feed-forward torque are linear in time over each sample, as the
        # platform drive of drive=platform (module docstring); the servo's velocity term -kv omega is
        # cancelled on the command by adding kv omega_cmd to the feed-forward.
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = initial
        feed = tau_inverse + options.tracking_kv * omega_cmd
        h = np.diff(t)
        servo_act = m.actuator_actadr[delta.servo]
        feed_act = m.actuator_actadr[delta.feedforward]
        theta, omega, alpha, tau = (np.empty((n, 3)) for _ in range(4))
        for k in range(n):
            d.act[servo_act] = theta_cmd[k]
            d.act[feed_act] = feed[k]
            if k < n - 1:
                d.ctrl[delta.servo] = (theta_cmd[k + 1] - theta_cmd[k]) / h[k]
                d.ctrl[delta.feedforward] = (feed[k + 1] - feed[k]) / h[k]
            mujoco.mj_checkPos(m, d)
            mujoco.mj_checkVel(m, d)
            mujoco.mj_forward(m, d)
            mujoco.mj_checkAcc(m, d)
            qpos[k] = d.qpos
            theta[k] = d.qpos[delta.arm_qpos]
            omega[k] = d.qvel[delta.arm_dof]
            alpha[k] = d.qacc[delta.arm_dof]
            tau[k] = d.qfrc_actuator[delta.arm_dof]
            gaps[k] = np.max(np.linalg.norm(d.efc_pos[:delta.rows].reshape(-1, 3), axis=1))
            if k == n - 1:
                break
            mujoco.mj_RungeKutta(m, d, 4)
            for _ in range(substeps - 1):
                mujoco.mj_step(m, d)
        for index, warning in enumerate(d.warning):
            if warning.number:
                raise SolverError(f"MuJoCo warning {mujoco.mjtWarning(index).name} ({warning.number} times)")
        if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(tau))):
            raise SolverError("MuJoCo produced NaN in the state")
        label = TRACKING_MESSAGE
        extra["tau_servo"] = tau - tau_inverse
        status, message = _tracking_status(t, theta - theta_cmd, omega - omega_cmd, alpha - alpha_cmd,
                                           tau - tau_inverse, omega_cmd, alpha_cmd, tau_inverse, options)
        message = message or label
    if pose_message:
        status, message = "inaccurate", pose_message
    solve = time.perf_counter() - start
    rotation = _rotation_vector(qpos[:, delta.platform_qpos + 3:delta.platform_qpos + 7])
    extra.update(platform_angles=rotation, platform_rotation=np.linalg.norm(rotation, axis=1))
    return PipelineResult(
        "mujoco", dict(variant), t.copy(), theta, omega, qpos[:, delta.platform_qpos:delta.platform_qpos + 3],
        gaps, cond=cond, rank=rank, alpha=alpha, tau=tau, status=status, message=message,
        setup_seconds=setup, solve_seconds=solve,
        options=dict(options.to_dict(), model=delta.settings.to_dict(), method=method, drive="arms",
                     timestep=float(m.opt.timestep), substeps=substeps, inverse_seconds=inverse_seconds,
                     label=label),
        extra=extra)


def _tracking_status(t, d_theta, d_omega, d_alpha, d_tau, omega_cmd, alpha_cmd, tau_cmd, options: Options):
    """``("ok", "")`` or ``("inaccurate", one line)``: the tracking simulation's errors against its own
    command (the angles, rates and accelerations it is driven to, and the feed-forward torques of MuJoCo's
    inverse dynamics)."""
    peak_omega = np.maximum(np.max(np.abs(omega_cmd), axis=0), np.finfo(float).tiny)
    peak_alpha = np.maximum(np.max(np.abs(alpha_cmd), axis=0), np.finfo(float).tiny)
    peak_tau = np.maximum(np.max(np.abs(tau_cmd), axis=0), np.finfo(float).tiny)
    checks = (("angle", np.abs(d_theta) / options.abs_theta, np.abs(d_theta), "rad"),
              ("rate", np.abs(d_omega) / (options.rel_omega * peak_omega), np.abs(d_omega), "rad/s"),
              ("acceleration", np.abs(d_alpha) / (options.rel_alpha * peak_alpha), np.abs(d_alpha),
               "rad/s^2"),
              ("servo torque", np.abs(d_tau) / (options.rel_tau * peak_tau), np.abs(d_tau), "N m"))
    name, ratio, value, unit = max(checks, key=lambda c: np.max(c[1]))
    if np.max(ratio) <= 1.0:
        return "ok", ""
    k, i = np.unravel_index(np.argmax(ratio), ratio.shape)
    return "inaccurate", (f"mujoco: tracking {name} error {value[k, i]:.3g} {unit} on chain {i + 1} at "
                          f"t = {t[k]:.4f} s exceeds the promise")
