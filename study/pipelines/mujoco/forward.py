"""``mujoco:mode=forward``: the arm-actuated robot (``drive=arms``) under the reference motor torques, open loop.

The model is the one of ``arms`` (``mjcf.robot_xml(drive="arms", feedforward=True)``: the study's mass
model, a free platform, the loops closed by soft ``connect`` equalities) with the arm servos switched off
(kp = kv = 0): the only actuation is the feed-forward torque, no feedback of any kind. The torque is
``Options.forward.torque`` (a torque file's table) or by default the reference's along the path's law (``study.delta.forward.PathTorque``, the law at any time, no
interpolation of samples), given to MuJoCo as the activation of the ``feedforward{i}`` actuators (force =
act, d act/dt = ctrl): at every MuJoCo step act is set to tau(t_j) and ctrl to the slope to tau(t_j + h),
so the torque is exactly linear over each step (RK4 integrates a constant ctrl exactly) and exact at the
step ends.

The initial state is assembled at the path's start by ``arms.assemble_arms`` (Gauss-Newton on the gaps
over every non-arm coordinate, velocities from efc_J qvel = 0) at the closed-form theta, omega of the
first sample. Then MuJoCo's own integrator (the model's, RK4) runs at ``ForwardSettings.timestep``; the
connects stay soft (timeconst = ``Options.timeconst_steps`` x timestep), so the loops open by a gap that
shrinks with the timestep and the motion lags the rigid one (module README: measured).

Outputs per sample: theta, omega, alpha = the hinges' qpos, qvel, qacc (``mj_forward`` at the sample,
the torque of that time applied); ``platform`` the free joint's position; ``residual`` the largest connect
gap |efc_pos| (m). tau is the input, not a result: ``extra["tau_input"]``; ``extra["energy"]`` is MuJoCo's
own total energy (J) at the samples, for a power balance tau . omega = dE/dt independent of the reference.

Status, from the run's own indicators (never assumed):

- a step-halving estimate: the same run at twice the timestep (its softness scaled with it, as the
  pipeline does). The error of soft constraints and of the torque's linear interpolation is first order
  and second order in the timestep; the divisor ``ForwardSettings.order`` assumes the order measured
  (README), and the estimate |y_h - y_2h| / (2^p - 1) is compared with the stated accuracy
  (``study.delta.forward.estimate_status``);
- the largest connect gap against ``ForwardSettings.gap_limit``;
- any MuJoCo warning or non-finite state: ``non-finite`` (no result is claimed).
"""

from __future__ import annotations

import time
from dataclasses import replace

import mujoco
import numpy as np

from study.delta.dynamics import require_inertia
from study.delta.forward import (PathTorque, _nodes, _steps_per_piece, estimate_status, reference_motion,
                                 torque_label)
from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.errors import SolverError
from study.pipelines.mujoco.arms import _rotation_vector, assemble_arms, build_arms
from study.pipelines.mujoco.options import ForwardSettings, Options
from study.pipelines.result import PipelineResult

LABEL = ("arm-actuated robot under the {torque} torques (feed-forward only, servos off), MuJoCo's RK4 from "
         "the assembled start; tau is the input (extra['tau_input'])")


def simulate(robot: Robot, trajectory: Trajectory, rods: bool, options: Options, timestep: float,
             halve: bool = False, torque=None) -> dict:
    """One open-loop run, MuJoCo steps at most ``timestep`` (s) long, ending on every sample and every
    break of the path's law (``halve``: the coarse run of the estimate, every piece in half the steps).

    The steps end on the law's breaks (segment ends of the cycle, trapezoid corners) because the torque has
    a kink there (the cycloidal law's acceleration does): a step straddling it would read a linear ramp
    that misses the kink by up to 1.6 N m at 1 ms steps on the cycle (measured), an error MuJoCo cannot see.

    Returns
    -------
    dict
        ``theta``, ``omega``, ``alpha`` (n, 3), ``qpos`` (n, nq), ``gap`` (n,) m, ``tau`` (n, 3) N m (the
        input at the samples), ``energy`` (n,) J (MuJoCo's potential + kinetic), ``timestep`` s, ``initial_gap`` m, ``failed`` (None or a one-line reason).
    """
    t = trajectory.t
    n = trajectory.n
    torque = torque if torque is not None else PathTorque(robot, trajectory, rods=rods)
    nodes = _nodes(t, torque.breaks)
    steps = _steps_per_piece(nodes, timestep, even=True)
    if halve:
        steps = steps // 2
    # the step ends: every piece between nodes in equal steps; the longest sets the connects' softness
    t_steps = np.concatenate([np.linspace(a, b, m + 1)[:-1] for a, b, m in zip(nodes[:-1], nodes[1:], steps)]
                             + [nodes[-1:]])
    is_sample = np.isin(t_steps, t)
    nominal = float(np.max(np.diff(nodes) / steps))
    # servos off: the activation-driven position servo gives kp (act - theta) - kv omega = 0 at kp = kv = 0
    model_options = replace(options, tracking_kp=0.0, tracking_kv=0.0, max_timestep=nominal)
    delta = build_arms(robot, rods=rods, options=model_options, dt=nominal, feedforward=True)
    m, d = delta.model, delta.data
    # MuJoCo's own energy (potential + kinetic, mj_energyPos / mj_energyVel in mj_forward): the power
    # balance of the run, independent of the reference
    m.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    theta0, omega0, alpha0 = (x[0] for x in reference_motion(robot, trajectory.position[:1],
                                                             trajectory.velocity[:1], trajectory.acceleration[:1]))
    assemble_arms(delta, theta0, omega0, alpha0, options)
    initial_gap = float(np.max(np.abs(d.efc_pos[:delta.rows])))
    # the torque at every step end, in one vectorised call of the reference; one-sided at a kink is the
    # same value (the torque is continuous)
    tau_steps = np.asarray(torque(t_steps), dtype=float).reshape(len(t_steps), 3)
    if not np.isfinite(tau_steps).all():
        raise SolverError("mujoco: the applied torques along the path are not finite")
    lengths = np.diff(t_steps)
    slopes = np.diff(tau_steps, axis=0) / lengths[:, None]
    servo_act = m.actuator_actadr[delta.servo]
    feed_act = m.actuator_actadr[delta.feedforward]
    theta, omega, alpha = (np.empty((n, 3)) for _ in range(3))
    qpos = np.empty((n, m.nq))
    gap = np.empty(n)
    energy = np.empty(n)
    failed = None
    d.time = t[0]
    d.ctrl[delta.servo] = 0.0
    k = 0
    for j in range(len(t_steps)):
        d.act[servo_act] = 0.0
        d.act[feed_act] = tau_steps[j]
        if j < len(slopes):
            d.ctrl[delta.feedforward] = slopes[j]
            m.opt.timestep = lengths[j]  # shorter than nominal beside a break: the softness stays >= 4 steps
        if is_sample[j]:
            mujoco.mj_forward(m, d)
            qpos[k] = d.qpos
            theta[k] = d.qpos[delta.arm_qpos]
            omega[k] = d.qvel[delta.arm_dof]
            alpha[k] = d.qacc[delta.arm_dof]
            gap[k] = np.max(np.linalg.norm(d.efc_pos[:delta.rows].reshape(-1, 3), axis=1))
            energy[k] = d.energy[0] + d.energy[1]
            k += 1
        if j == len(slopes):
            break
        mujoco.mj_step(m, d)
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            failed = f"MuJoCo's state is not finite at t = {d.time:.6f} s"
            break
    warnings = [f"{mujoco.mjtWarning(i).name} ({w.number} times)" for i, w in enumerate(d.warning) if w.number]
    if failed is None and warnings:
        failed = f"MuJoCo warning {warnings[0]}"
    return dict(theta=theta, omega=omega, alpha=alpha, qpos=qpos, gap=gap, energy=energy,
                tau=tau_steps[is_sample].copy(), timestep=nominal, steps=int(steps.sum()), initial_gap=initial_gap,
                failed=failed, delta=delta)


def run_forward(robot: Robot, trajectory: Trajectory, variant: dict, options: Options, accuracy) -> PipelineResult:
    """``mode=forward`` (``drive=arms``): see the module docstring. ``accuracy`` is the promise of ``ok``."""
    require_inertia(robot)
    settings: ForwardSettings = options.forward
    rods = variant.get("rods", "true") == "true"
    n = trajectory.n
    start = time.perf_counter()
    fine = simulate(robot, trajectory, rods, options, settings.step, torque=settings.torque)
    fine_seconds = time.perf_counter() - start
    coarse = (simulate(robot, trajectory, rods, options, settings.step, halve=True, torque=settings.torque)
              if settings.estimate else None)
    solve = time.perf_counter() - start
    label = LABEL.format(torque=torque_label(settings.torque))
    record = dict(options.to_dict(), drive="arms", mode="forward", timestep=fine["timestep"], steps=fine["steps"],
                  label=label, fine_seconds=fine_seconds)
    nan = np.full((n, 3), np.nan)
    failure = fine["failed"] or (coarse["failed"] if coarse is not None else None)
    if failure is not None:
        return PipelineResult("mujoco", dict(variant), trajectory.t.copy(), nan, nan.copy(), nan.copy(),
                              np.full(n, np.nan), alpha=nan.copy(), status="non-finite",
                              message=f"mujoco forward: {failure}", solve_seconds=solve, options=record)
    theta, omega, alpha = fine["theta"], fine["omega"], fine["alpha"]
    divisor = 2.0 ** settings.order - 1.0
    if coarse is not None:
        error_theta = np.abs(theta - coarse["theta"]) / divisor
        error_omega = np.abs(omega - coarse["omega"]) / divisor
        error_alpha = np.abs(alpha - coarse["alpha"]) / divisor
        status, message = estimate_status(error_theta, error_omega, error_alpha, omega, alpha, accuracy,
                                          f"mujoco forward step halving (timestep {fine['timestep']:.3g} s)")
    else:
        error_theta = error_omega = error_alpha = nan.copy()
        status, message = "ok", ""
    if status == "ok" and not np.max(fine["gap"]) <= settings.gap_limit:
        k = int(np.argmax(fine["gap"]))
        status, message = "inaccurate", (f"mujoco forward: connect gap {fine['gap'][k]:.2g} m > "
                                         f"{settings.gap_limit:g} m at t = {trajectory.t[k]:.4f} s (soft constraints)")
    delta = fine["delta"]
    rotation = _rotation_vector(fine["qpos"][:, delta.platform_qpos + 3:delta.platform_qpos + 7])
    extra = {"tau_input": fine["tau"], "error_theta": error_theta, "error_omega": error_omega,
             "error_alpha": error_alpha, "platform_angles": rotation,
             "platform_rotation": np.linalg.norm(rotation, axis=1), "energy": fine["energy"]}
    record.update(initial_gap=fine["initial_gap"], max_gap=float(np.max(fine["gap"])))
    return PipelineResult("mujoco", dict(variant), trajectory.t.copy(), theta, omega,
                          fine["qpos"][:, delta.platform_qpos:delta.platform_qpos + 3], fine["gap"], alpha=alpha,
                          status=status, message=message or label, solve_seconds=solve, options=record,
                          extra=extra)
