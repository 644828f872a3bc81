"""``delta-study forward``: the forward-dynamics study, every engine driven by torques (results/forward/).

Three measurements (and a timing kept elsewhere), each of every forward choice of the study (``design.FORWARD_CHOICES`` with
``mode=forward``; a choice whose pipeline is not installed or not registered is left out):

- **the open-loop cycle** (``cycle_samples.csv``, ``cycle.csv``): the pick-and-place cycle
  (``design.CYCLE_PATH``) under the reference torques, each engine at its default settings (its own
  step-halving estimate and status included), from the cycle's start at rest. The exact solution of that
  forward problem is the reference motion itself (the torques were computed from it), so the error of a
  run is |theta - theta_ref| per sample and chain with theta_ref, omega_ref in closed form
  (``forward.reference_motion``): no second integration is the yardstick.
- **the error against the step** (``convergence.csv``): the same run without the estimate at the steps of
  ``design.FORWARD_STEPS``; the observed order is the least-squares slope of log(max error) against
  log(step) (a straight line in the log-log plot when the run is in its asymptotic range). Beside them
  (``kind`` = ``linear_torque``) the reference dynamics driven by the torque linear between the step ends
  of MuJoCo's and Exudyn's runs, integrated accurately: the part of those engines' error that is their
  representation of the input, not their integrator or constraints (``linear_torque_rows``).
- **the energy drift of a free swing** (``energy.csv``): zero torques from rest at home, gravity on, for
  ``design.FREE_SWING_SECONDS`` (from home the robot falls to its stretched boundary, an arm aligned with
  its forearms, at about 0.34 s: the swing ends before it). The energy is E = T + U of the *reference's*
  mass model evaluated on each engine's theta, omega (``forward.mass_matrix``, ``forward.potential_energy``
  at the platform of the forward kinematics of theta): it measures the engine's motion with the
  reference's energy function, so a model whose masses differ (MuJoCo's bodies, Exudyn's rods as bodies)
  shows its difference as drift too.
- **the cost** is not here: it is a timing, measured in every bench run (``cost``, called by
  ``study.experiments.bench_growth.forward_cost``), so that these tables hold results only and a stored
  copy of them (``study.experiments.step_store``) never carries another machine's timings.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from study.blas import one_thread
from study.delta.forward import TableTorque, mass_matrix, platform_positions, potential_energy, reference_motion
from study.delta.robot import Robot
from study.delta.trajectory import PathSpec, Trajectory
from study.errors import StudyError, VariantError
from study.experiments.cases import PipelineChoice
from study.experiments.design import CYCLE_PATH, FORWARD_CHOICES, FORWARD_STEPS, FREE_SWING_SECONDS
from study.io import atomic_paths, dump_csv, dump_json
from study.paths import ForwardDir
from study.pipelines import get_spec, run_pipeline, study_packages
from study.provenance import provenance

#: The options object of each pipeline with a forward mode (module, class); the engines whose options serve
#: What the engines can reach open loop under the reference torques (rad, and rate error as a fraction of
#: the chain's peak rate): the accuracy figures of the forward-dynamics issue, per pipeline.
TARGETS = {"loop-closure": (1e-10, 1e-9), "pinocchio": (1e-9, 1e-8), "simplified": (1e-8, 1e-7),
           "exudyn": (1e-6, 1e-5), "mujoco": (1e-4, 1e-3)}

#: The cost measurement: runs per engine (median and interquartile range) and the simulated time of each.
COST_REPEATS = 3
COST_SECONDS = (0.025, 0.075)


def forward_choices(choices=FORWARD_CHOICES) -> list[PipelineChoice]:
    """The choices of ``choices`` that run in mode=forward, those whose pipeline is unknown left out."""
    out = []
    for text in choices:
        choice = PipelineChoice.parse(text)
        try:
            if choice.resolved().get("mode") == "forward":
                out.append(choice)
        except (VariantError, ImportError):
            continue  # a pipeline (or variant) that does not exist here is simply not in the study
    return out


def default_options(name: str):
    """The default options object of pipeline ``name``'s forward mode (its spec's ``forward_options``);
    None when it has none."""
    factory = get_spec(name).forward_options
    return factory() if factory is not None else None


def _with(options, **changes):
    """``replace`` on the forward settings: the options themselves, or their nested ``forward`` part; only
    the fields that exist there (an engine without an estimate simply has none to switch off)."""
    target = getattr(options, "forward", None) or options
    names = getattr(target, "__dataclass_fields__", {})
    changed = replace(target, **{k: v for k, v in changes.items() if k in names})
    return replace(options, forward=changed) if target is not options else changed


def default_step(options) -> float:
    target = getattr(options, "forward", None) or options
    return float(getattr(target, "step", float("nan")))


def _errors(result, theta_ref: np.ndarray, omega_ref: np.ndarray):
    """|d theta| (n, 3) rad and |d omega| / peak |omega_ref| (n, 3) per chain (NaN where not computed)."""
    d_theta = np.abs(np.asarray(result.theta, dtype=float) - theta_ref)
    peak = np.max(np.abs(omega_ref), axis=0)
    d_omega = np.abs(np.asarray(result.omega, dtype=float) - omega_ref) / np.where(peak > 0, peak, np.nan)
    return d_theta, d_omega


def _run(choice: PipelineChoice, robot: Robot, trajectory: Trajectory, options):
    """One run: (result or None, status, message, CPU seconds of the call)."""
    start = time.process_time()
    try:
        result = run_pipeline(choice.name, robot, trajectory, dict(choice.overrides), options)
    except StudyError as exc:
        return None, "failed", str(exc).splitlines()[0], time.process_time() - start
    return result, result.status, result.message, time.process_time() - start


def cycle_runs(robot: Robot, choices, path: PathSpec = CYCLE_PATH):
    """The open-loop cycle in every engine at its defaults: (per sample and chain, one row per run)."""
    trajectory = path.trajectory(robot)
    theta_ref, omega_ref, _ = reference_motion(robot, trajectory.position, trajectory.velocity,
                                               trajectory.acceleration)
    samples, summary = [], []
    for choice in choices:
        options = default_options(choice.name)
        result, status, message, cpu = _run(choice, robot, trajectory, options)
        target = TARGETS.get(choice.name, (np.nan, np.nan))
        row = {"choice": str(choice), "pipeline": choice.name, "step": default_step(options) if options else np.nan,
               "status": status, "message": message, "cpu_s": cpu, "target_theta": target[0],
               "target_rel_omega": target[1], "max_theta_error": np.nan, "max_rel_omega_error": np.nan}
        if result is not None:
            d_theta, d_omega = _errors(result, theta_ref, omega_ref)
            row.update(max_theta_error=float(np.nanmax(d_theta)), max_rel_omega_error=float(np.nanmax(d_omega)))
            for i in range(3):
                samples.append(pd.DataFrame({"choice": str(choice), "t": trajectory.t, "chain": i + 1,
                                             "theta_error": d_theta[:, i], "rel_omega_error": d_omega[:, i]}))
        summary.append(row)
    return (pd.concat(samples, ignore_index=True) if samples else
            pd.DataFrame(columns=["choice", "t", "chain", "theta_error", "rel_omega_error"]), pd.DataFrame(summary))


def observed_order(steps, errors) -> float:
    """Least-squares slope of log(error) against log(step) over the finite, positive errors (NaN with
    fewer than two)."""
    steps, errors = np.asarray(steps, dtype=float), np.asarray(errors, dtype=float)
    keep = np.isfinite(errors) & (errors > 0)
    if keep.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(steps[keep]), np.log(errors[keep]), 1)[0])


def step_convergence(robot: Robot, choices, path: PathSpec = CYCLE_PATH, steps=None) -> pd.DataFrame:
    """Error against the step of each engine with a step option (``design.FORWARD_STEPS``), estimate off;
    the column ``order`` repeats the engine's observed order on each of its rows. The ``status`` is the
    run's own: without its estimate an engine whose status rests on step halving (the reference, Pinocchio)
    says ``non-finite`` (no estimate), the error is measured here against the reference motion instead."""
    steps = FORWARD_STEPS if steps is None else steps
    trajectory = path.trajectory(robot)
    theta_ref, omega_ref, _ = reference_motion(robot, trajectory.position, trajectory.velocity,
                                               trajectory.acceleration)
    rows = []
    for choice in choices:
        options = default_options(choice.name)
        if options is None or choice.name not in steps:
            continue
        block = []
        for step in steps[choice.name]:
            result, status, message, cpu = _run(choice, robot, trajectory, _with(options, step=step, estimate=False))
            row = {"choice": str(choice), "pipeline": choice.name, "step": step, "status": status,
                   "message": message, "cpu_s": cpu, "max_theta_error": np.nan, "max_rel_omega_error": np.nan}
            if result is not None:
                d_theta, d_omega = _errors(result, theta_ref, omega_ref)
                row.update(max_theta_error=float(np.nanmax(d_theta)), max_rel_omega_error=float(np.nanmax(d_omega)))
            block.append(row)
        order = observed_order([r["step"] for r in block], [r["max_theta_error"] for r in block])
        rows += [{**r, "kind": "engine", "order": order} for r in block]
    rows += linear_torque_rows(robot, trajectory, theta_ref, omega_ref,
                               sorted({h for c in choices if c.name in LINEAR_TORQUE_ENGINES
                                       for h in steps.get(c.name, ())}, reverse=True))
    return pd.DataFrame(rows, columns=["choice", "pipeline", "kind", "step", "status", "message", "cpu_s",
                                       "max_theta_error", "max_rel_omega_error", "order"])


#: The engines that read the torque at their step ends only, linear in between (MuJoCo's act/ctrl ramp,
#: Exudyn's load at the generalized-alpha step ends): ``linear_torque_rows`` measures what that alone costs.
LINEAR_TORQUE_ENGINES = ("mujoco", "exudyn")
LINEAR_TORQUE = "reference dynamics, torque linear between step ends"


def linear_torque_rows(robot: Robot, trajectory: Trajectory, theta_ref, omega_ref, steps) -> list[dict]:
    """The exact (reference) dynamics driven by the reference torque sampled every ``h`` (and at the law's
    breaks) and linear in between, integrated by RK4 at its default step: the error an engine that
    represents the input that way makes with a perfect integrator (the trapezoidal rule's O(h^2) on the
    torque's work). One row per step h, ``kind`` = ``linear_torque``."""
    from study.delta.forward import ForwardOptions, PathTorque, _nodes, _steps_per_piece

    torque = PathTorque(robot, trajectory)
    nodes = _nodes(trajectory.t, torque.breaks)
    block = []
    for h in steps:
        pieces = _steps_per_piece(nodes, h, even=True)  # the step ends of the engines' own runs
        times = np.unique(np.concatenate([np.linspace(a, b, m + 1) for a, b, m in zip(nodes[:-1], nodes[1:], pieces)]))
        table = TableTorque(times, torque(times), label=f"reference sampled every {h:g} s")
        result, status, message, cpu = _run(PipelineChoice.parse("loop-closure:mode=forward"), robot, trajectory,
                                            ForwardOptions(torque=table, estimate=False))
        row = {"choice": LINEAR_TORQUE, "pipeline": "loop-closure", "kind": "linear_torque", "step": h,
               "status": status, "message": message, "cpu_s": cpu, "max_theta_error": np.nan,
               "max_rel_omega_error": np.nan}
        if result is not None:
            d_theta, d_omega = _errors(result, theta_ref, omega_ref)
            row.update(max_theta_error=float(np.nanmax(d_theta)), max_rel_omega_error=float(np.nanmax(d_omega)))
        block.append(row)
    order = observed_order([r["step"] for r in block], [r["max_theta_error"] for r in block])
    return [{**r, "order": order} for r in block]


def swing_path(seconds: float = FREE_SWING_SECONDS) -> PathSpec:
    """The free swing's carrier path: it only sets the start (home, at rest) and the sample times (1 ms)."""
    return PathSpec(kind="line", law="cycloidal", distance=0.001, duration=seconds)


def energy_of(robot: Robot, theta: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """T and U (J) of the reference's mass model (rods included) at arm angles theta and rates omega (n, 3)."""
    P = platform_positions(robot, theta)
    return 0.5 * np.einsum("ni,nij,nj->n", omega, mass_matrix(robot, theta), omega), potential_energy(robot, theta, P)


def free_swing(robot: Robot, choices, seconds: float = FREE_SWING_SECONDS) -> pd.DataFrame:
    """Per engine and sample of a free swing (zero torques, gravity on): T, U and the drift E - E(0) (J)
    of the reference's energy function on the engine's motion, with the run's status."""
    trajectory = swing_path(seconds).trajectory(robot)
    zero = TableTorque(np.array([trajectory.t[0], trajectory.t[-1]]), np.zeros((2, 3)), label="zero")
    frames = []
    for choice in choices:
        options = default_options(choice.name)
        if options is None:
            continue
        result, status, message, cpu = _run(choice, robot, trajectory, _with(options, torque=zero))
        frame = pd.DataFrame({"choice": str(choice), "t": trajectory.t, "status": status, "message": message,
                              "cpu_s": cpu, "T": np.nan, "U": np.nan, "drift": np.nan})
        if result is not None:
            T, U = energy_of(robot, np.asarray(result.theta, dtype=float), np.asarray(result.omega, dtype=float))
            E = T + U
            frame["T"], frame["U"], frame["drift"] = T, U, E - E[0]
        frames.append(frame)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def energy_summary(energy: pd.DataFrame) -> pd.DataFrame:
    """Per engine: max |E - E(0)| (J), the same over the swing's largest kinetic energy, and the status."""
    rows = []
    for choice, g in energy.groupby("choice", sort=False):
        drift = float(np.nanmax(np.abs(g["drift"]))) if g["drift"].notna().any() else np.nan
        rows.append({"choice": choice, "status": g["status"].iloc[0], "max_drift_J": drift,
                     "max_kinetic_J": float(np.nanmax(g["T"])) if g["T"].notna().any() else np.nan,
                     "rel_drift": drift / float(np.nanmax(g["T"])) if g["T"].notna().any() else np.nan})
    return pd.DataFrame(rows, columns=["choice", "status", "max_drift_J", "max_kinetic_J", "rel_drift"])


def cost(robot: Robot, choices, repeats: int = COST_REPEATS, seconds=COST_SECONDS) -> pd.DataFrame:
    """Timings: CPU seconds per simulated second at each engine's default step, estimate off.

    Each repetition runs the first ``seconds[0]`` and the first ``seconds[1]`` of the cycle and takes the
    difference of their CPU times (``time.process_time``, every thread of the process) over the difference
    of the simulated times: the set-up of a run (model build, assembly of the start) cancels, what is left
    is the integration's marginal cost. Median and interquartile range over ``repeats``; an untimed short
    run first warms the compile and model caches. ``setup_s``: the short run's CPU less its share of the
    integration (median)."""
    full = CYCLE_PATH.trajectory(robot)
    dt = float(full.t[1] - full.t[0])
    short, long = (full.head(int(round(s / dt)) + 1) for s in seconds)
    span = float(long.t[-1] - short.t[-1])
    rows = []
    with one_thread(respect_user=False):
        for choice in choices:
            options = default_options(choice.name)
            if options is None:
                continue
            options = _with(options, estimate=False)
            first = _run(choice, robot, short, options)  # untimed: model and compile caches warm
            per_second, setup = [], []
            for _ in range(repeats if first[0] is not None else 0):
                a = _run(choice, robot, short, options)
                b = _run(choice, robot, long, options)
                if a[0] is None or b[0] is None:
                    break
                per_second.append((b[3] - a[3]) / span)
                setup.append(a[3] - per_second[-1] * float(short.t[-1] - short.t[0]))
            q = np.percentile(per_second, [25, 75]) if per_second else (np.nan, np.nan)
            rows.append({"choice": str(choice), "step": default_step(options), "simulated_s": span,
                         "repeats": len(per_second),
                         "cpu_s_per_simulated_s": statistics.median(per_second) if per_second else np.nan,
                         "iqr_low": float(q[0]), "iqr_high": float(q[1]),
                         "setup_cpu_s": statistics.median(setup) if setup else np.nan})
    return pd.DataFrame(rows, columns=["choice", "step", "simulated_s", "repeats", "cpu_s_per_simulated_s",
                                       "iqr_low", "iqr_high", "setup_cpu_s"])


def write_forward_study(robot: Robot, out_dir: str | Path, path: PathSpec = CYCLE_PATH, steps=None,
                        swing_seconds: float = FREE_SWING_SECONDS, choices=FORWARD_CHOICES) -> ForwardDir:
    """Every table of the forward study into ``out_dir`` (all or none: renamed into place together)."""
    folder = ForwardDir(Path(out_dir))
    chosen = forward_choices(choices)
    if not chosen:
        raise StudyError("forward study: no forward choice of the study can run here")
    start = time.process_time()
    samples, cycle = cycle_runs(robot, chosen, path)
    convergence = step_convergence(robot, chosen, path, steps)
    energy = free_swing(robot, chosen, swing_seconds)
    manifest = {"kind": "forward-dynamics", "choices": [str(c) for c in chosen],
                "cycle_path": {k: getattr(path, k) for k in ("kind", "law", "plan", "duration", "dt")},
                "steps": {k: list(v) for k, v in (FORWARD_STEPS if steps is None else steps).items()},
                "free_swing_seconds": swing_seconds, "targets": TARGETS,
                "energy_note": "E = T + U of the reference's mass model evaluated on each engine's theta, omega",
                "cpu_seconds": time.process_time() - start, "robot": robot.to_dict(),
                "provenance": provenance(study_packages())}
    with atomic_paths(folder.cycle_samples, folder.cycle, folder.convergence, folder.energy,
                      folder.manifest) as (a, b, c, d, f):
        dump_csv(samples, a)
        dump_csv(cycle, b)
        dump_csv(convergence, c)
        dump_csv(energy, d)
        dump_json(manifest, f)
    return folder
