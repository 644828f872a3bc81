"""``exudyn:mode=forward``: the typical model with its rods, the arms driven by torques, the platform free.

The model is ``model.build_model(..., prescribe=False)``: the same bodies and joints as the inverse runs
(arms on revolute joints to the ground, forearms on spherical joints, the rods on revolute joints, the
platform free), assembled at the path's first sample with the consistent velocities of
``model.initial_states`` (closed form: the path's start and initial rates). Each arm carries a load
``CreateTorque`` tau_i(t) e_t (global; positive increasing theta_i, as the arm's angular velocity is
omega_i e_t): ``ForwardSettings.torque`` (a torque file's table) or by default the reference torques
along the path's law (``study.delta.forward.PathTorque``), evaluated
exactly at every step end of the integrator in one vectorised call and read from a table there; a time
between them (Exudyn's initial-acceleration solve at t_0 is at a node too) takes the cubic spline through
the table (error ~ h^4 tau'''').

Integrator: Exudyn's generalized-alpha (``MainSolverImplicitSecondOrder``, index 3, spectral radius and
Newton settings of ``Options``) at a fixed step ``ForwardSettings.step`` that divides every sample
interval. Its global error is second order in the step; the positions meet the constraints to the Newton
tolerance at every step.

Outputs per sample: theta_i from the arm body's rotation matrix, omega_i its angular velocity . e_t,
alpha_i its angular acceleration . e_t (Exudyn's own, as integrated), the platform body's centre, and as
``residual`` the largest loop-closure gap | |b_ij - c_ij| - Lf | (m). tau is the input
(``extra["tau_input"]``).

Status from the run's own indicators: a step-halving estimate (the same run at twice the step, the
difference / (2^2 - 1) for a second-order method) against the stated accuracy
(``study.delta.forward.estimate_status``), and the loop-closure gap against ``ForwardSettings.gap_limit``.
A failed Exudyn step is one line (SolverError), no result.
"""

from __future__ import annotations

import time
from dataclasses import asdict

import exudyn as exu
import numpy as np
from scipy.interpolate import CubicSpline

from study.delta.dynamics import require_inertia
from study.delta.forward import PathTorque, _nodes, _steps_per_piece, estimate_status, torque_label
from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.errors import SolverError
from study.pipelines.exudyn import model as ep
from study.pipelines.exudyn.model import ForwardSettings, quiet
from study.pipelines.result import PipelineResult


class _TorqueTable:
    """tau(t) of the three arms: exact at the step ends (a table), a cubic spline elsewhere; the last
    call is cached (Exudyn asks each arm's load separately, at every Newton iteration)."""

    def __init__(self, times: np.ndarray, tau: np.ndarray, step: float):
        self.times, self.tau, self.step = times, tau, step
        self.t0 = float(times[0])
        self.spline = CubicSpline(times, tau, axis=0)
        self.last_t, self.last_tau = None, None

    def __call__(self, t: float) -> np.ndarray:
        if t != self.last_t:
            k = int(round((t - self.t0) / self.step))
            if 0 <= k < len(self.times) and abs(self.times[k] - t) <= 1e-12:
                self.last_tau = self.tau[k]
            else:
                self.last_tau = self.spline(t)
            self.last_t = t
        return self.last_tau


def _segments(t: np.ndarray, breaks, step: float, halve: bool):
    """The runs of one forward integration: (start, end, number of steps) with every segment's steps equal,
    ending on the samples and on the law's breaks. Generalized-alpha has a fixed step, so a break between
    two samples splits that interval into two runs of their own (the torque has a kink there)."""
    nodes = _nodes(t, breaks)
    steps = _steps_per_piece(nodes, step, even=True)
    if halve:
        steps = steps // 2
    is_sample = np.isin(nodes, t)
    segments = []
    a = 0
    for b in range(1, len(nodes)):
        # a segment ends at a break, at the sample before a break, or at the last node
        ends = (b == len(nodes) - 1 or not is_sample[a] or not is_sample[b] or not is_sample[b + 1]
                or steps[b] != steps[a])
        if ends:
            segments.append((float(nodes[a]), float(nodes[b]), int(steps[a:b].sum())))
            a = b
    return segments


def _simulate(robot: Robot, trajectory: Trajectory, rods: bool, options, step: float, halve: bool = False,
              torque=None) -> dict:
    """One torque-driven run, steps at most ``step`` (s), ending on every sample and break (``_segments``;
    ``halve``: the coarse run of the estimate). Each segment is one ``SolveSystem`` from the state the
    previous one ended in (Exudyn recomputes consistent initial accelerations at its start)."""

    n = trajectory.n
    t = trajectory.t
    model = ep.build_model(robot, trajectory, rods, options, prescribe=False)
    mbs = model.mbs
    torque = torque if torque is not None else PathTorque(robot, trajectory, rods=rods)
    segments = _segments(t, torque.breaks, step, halve)
    times = np.concatenate([np.linspace(a, b, m + 1) for a, b, m in segments])
    tau_times = np.asarray(torque(times), dtype=float).reshape(len(times), 3)
    if not np.isfinite(tau_times).all():
        raise SolverError("exudyn: the applied torques along the path are not finite")
    order = np.argsort(times, kind="stable")
    times, keep = np.unique(times[order], return_index=True)
    table = _TorqueTable(times, tau_times[order][keep], float(np.min([(b - a) / m for a, b, m in segments])))
    acceleration_sensors = []
    for i in range(3):
        arm = model.bodies[f"arm{i + 1}"]
        e_t = robot.e_t[i].copy()
        mbs.CreateTorque(name=f"tau{i + 1}", itemNumber=arm, loadVector=[0.0, 0.0, 0.0], bodyFixed=False,
                         show=False,
                         loadVectorUserFunction=lambda mbs, time, load, i=i, e_t=e_t: (table(time)[i] * e_t).tolist())
        acceleration_sensors.append(mbs.AddSensor(exu.itemInterface.SensorBody(
            bodyNumber=arm, outputVariableType=exu.OutputVariableType.AngularAcceleration, storeInternal=True,
            writeToFile=False)))
    mbs.Assemble()
    settings = ep.simulation_settings(options, trajectory)
    names = ([("rotation", i) for i in range(3)] + [("angular_velocity", i) for i in range(3)]
             + [("tip", i, j) for i in range(3) for j in range(2)] + [("lower", i, j) for i in range(3) for j in range(2)]
             + ["platform"])
    sensors = {name: model.sensors[name] for name in names}
    sensors.update({("acceleration", i): acceleration_sensors[i] for i in range(3)})
    rows = {name: np.full((n, len(np.asarray(mbs.GetSensorValues(sensor)).ravel())), np.nan)
            for name, sensor in sensors.items()}
    filled = np.zeros(n, dtype=bool)
    solver = exu.MainSolverImplicitSecondOrder()
    seconds = 0.0
    for index, (a, b, m) in enumerate(segments):
        ti = settings.timeIntegration
        ti.startTime, ti.endTime, ti.numberOfSteps = a, b, m
        settings.solution.sensors.writePeriod = 0.5 * (b - a) / m  # a row at every step
        if index > 0:
            state = mbs.systemData.GetSystemState(configuration=exu.ConfigurationType.Current)
            mbs.systemData.SetSystemState(systemStateList=state, configuration=exu.ConfigurationType.Initial)
        start = time.perf_counter()
        try:
            success = solver.SolveSystem(mbs, settings)
        except Exception as exc:  # Exudyn raises its own types
            text = str(exc).strip().splitlines()
            raise SolverError(f"exudyn forward: {text[0] if text else type(exc).__name__}") from None
        seconds += time.perf_counter() - start
        if not success:
            message = (solver.GetErrorString() or "time integration failed").splitlines()[0]
            raise SolverError(f"exudyn forward: {message} (t = {mbs.systemData.GetTime():.4f} s)")
        # the samples of this segment (a sample at a junction is taken from the segment that ends there)
        stored = {name: np.asarray(mbs.GetSensorStoredData(sensor)) for name, sensor in sensors.items()}
        stamp = stored["platform"][:, 0]
        for k in np.flatnonzero((t >= a - 1e-12) & (t <= b + 1e-12) & ~filled):
            row = np.flatnonzero(np.abs(stamp - t[k]) <= 1e-9)
            if len(row) == 0:
                raise SolverError(f"exudyn forward: no sensor row at the sample t = {t[k]:.6f} s")
            for name in sensors:
                rows[name][k] = stored[name][row[-1], 1:]
            filled[k] = True
    if not filled.all():
        raise SolverError("exudyn forward: some samples were not reached")
    theta, omega, alpha = (np.empty((n, 3)) for _ in range(3))
    for i in range(3):
        x_arm = rows["rotation", i].reshape(n, 3, 3)[:, :, 0]
        theta[:, i] = np.arctan2(-x_arm[:, 2], x_arm @ robot.e_r[i])
        omega[:, i] = rows["angular_velocity", i] @ robot.e_t[i]
        alpha[:, i] = rows["acceleration", i] @ robot.e_t[i]
    platform = rows["platform"]
    gap = np.zeros(n)
    for i in range(3):
        for j in range(2):
            gap = np.maximum(gap, np.abs(np.linalg.norm(rows["tip", i, j] - rows["lower", i, j], axis=1) - robot.Lf))
    if not all(np.isfinite(x).all() for x in (theta, omega, alpha, platform)):
        raise SolverError("exudyn forward: non-finite arm angles, rates or accelerations in the solution")
    return dict(theta=theta, omega=omega, alpha=alpha, platform=platform, gap=gap, tau=torque(t).reshape(n, 3),
                step=float(max((b - a) / m for a, b, m in segments)), seconds=seconds,
                steps=int(sum(m for _, _, m in segments)), segments=len(segments))


def run_forward(robot: Robot, trajectory: Trajectory, variant: dict, options, settings: ForwardSettings,
                accuracy) -> PipelineResult:
    """``mode=forward``: see the module docstring. ``options`` the pipeline's ``Options`` (model, Newton),
    ``accuracy`` the promise of ``ok``."""
    require_inertia(robot)
    rods = variant.get("rods", "true") == "true"
    n = trajectory.n
    start = time.perf_counter()
    with quiet():
        fine = _simulate(robot, trajectory, rods, options, settings.step, torque=settings.torque)
        coarse = (_simulate(robot, trajectory, rods, options, settings.step, halve=True, torque=settings.torque)
                  if settings.estimate else None)
    solve = time.perf_counter() - start
    theta, omega, alpha = fine["theta"], fine["omega"], fine["alpha"]
    what = f"exudyn forward step halving (generalized-alpha, step {fine['step']:.3g} s)"
    if coarse is not None:
        divisor = 2.0 ** settings.order - 1.0
        error_theta = np.abs(theta - coarse["theta"]) / divisor
        error_omega = np.abs(omega - coarse["omega"]) / divisor
        error_alpha = np.abs(alpha - coarse["alpha"]) / divisor
        status, message = estimate_status(error_theta, error_omega, error_alpha, omega, alpha, accuracy, what)
    else:
        error_theta = error_omega = error_alpha = np.full((n, 3), np.nan)
        status, message = "ok", ""
    if status == "ok" and not np.max(fine["gap"]) <= settings.gap_limit:
        k = int(np.argmax(fine["gap"]))
        status, message = "inaccurate", (f"exudyn forward: loop-closure gap {fine['gap'][k]:.2g} m > "
                                         f"{settings.gap_limit:g} m at t = {trajectory.t[k]:.4f} s")
    label = (f"arms torque-driven by the {torque_label(settings.torque)} torques, platform free; generalized-alpha at "
             f"{fine['step']:.3g} s; tau is the input (extra['tau_input'])")
    forward = {f: getattr(settings, f) for f in settings.__dataclass_fields__ if f != "torque"}
    forward["torque"] = torque_label(settings.torque)
    record = dict({k: v for k, v in asdict(options).items() if k != "forward"}, mode="forward", forward=forward,
                  step=fine["step"],
                  steps=fine["steps"], segments=fine["segments"], fine_seconds=fine["seconds"])
    extra = {"tau_input": fine["tau"], "error_theta": error_theta, "error_omega": error_omega,
             "error_alpha": error_alpha}
    return PipelineResult("exudyn", dict(variant), trajectory.t.copy(), theta, omega, fine["platform"], fine["gap"],
                          alpha=alpha, status=status, message=message or label, solve_seconds=solve,
                          options=record, extra=extra)
