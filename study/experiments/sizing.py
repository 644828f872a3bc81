"""Motor sizing: what each torque model says a cycle demands of the arms' motors, against the reference,
and the fastest cycle the motors allow.

Per chain over a path (``demands``): the signed peak torque (the torque of largest |tau|, with its sign),
the RMS torque (the thermal load of a cycle repeated without dwell), the peak arm speed max |omega| and the
peak power max |tau omega| (W). Every model's figures come from its own pipeline along the path
(``study.pipelines.run_pipeline``: ``loop-closure`` is the reference, ``simplified`` with rods lumped or
ignored, ``lumped-mass`` half or two-thirds); the signed error of a figure is (model - reference) /
reference on its magnitude: positive is an over-estimate (a motor chosen with it is conservative),
negative an under-estimate (it is not).

The fastest cycle (``fastest_cycle``): the path is rebuilt at duration T (same geometry and law) and T is
bisected (bracketed by halving or doubling the path's own duration) for the shortest cycle whose demands stay within ``[motors]`` (peak |tau| <= peak_torque, RMS
tau <= rms_torque, max |omega| <= top_speed, every chain) by the reference; each model's predicted
fastest cycle is the same bisection on its own torques. Feasibility is monotone in T for these
rest-to-rest paths (the inertial and velocity torques scale as 1/T^2 and the speeds as 1/T; gravity does
not change), which is what makes bisection valid; a cycle infeasible even at ``SizingOptions.longest``
is refused in one line (the motors cannot hold it at any speed, e.g. gravity alone above the peak torque).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from study.delta.robot import Motors, Robot
from study.delta.trajectory import PathSpec
from study.errors import ParameterError, StudyError

#: The models sized against the reference: (label, pipeline, variant).
MODELS: tuple[tuple[str, str, dict], ...] = (
    ("reference", "loop-closure", {}),
    ("simplified:rod_mass=lumped", "simplified", {"rod_mass": "lumped"}),
    ("simplified:rod_mass=ignored", "simplified", {"rod_mass": "ignored"}),
    ("lumped-mass:split=half", "lumped-mass", {"split": "half"}),
    ("lumped-mass:split=two-thirds", "lumped-mass", {"split": "two-thirds"}),
)
#: The figures per chain, and their units.
FIGURES = {"peak_tau": "N m", "rms_tau": "N m", "peak_speed": "rad/s", "peak_power": "W"}


@dataclass(frozen=True)
class SizingOptions:
    """Settings of the fastest-cycle search (s).

    Attributes
    ----------
    shortest, longest : float
        The range of cycle durations searched (s): 0.05 s is far below any Delta's rating cycle (the answer
        is then reported as 0.05 s), 20 s slow enough that only gravity is left (beyond it: refused).
    rtol : float
        Bisection stops when the bracket is below rtol times its upper end (1e-4: 0.05 ms on a 0.5 s cycle,
        far below the differences between models). The answer is the bracket's upper (feasible) end.
    """

    shortest: float = 0.05
    longest: float = 20.0
    rtol: float = 1e-4


def chain_figures(tau: np.ndarray, omega: np.ndarray) -> dict[str, np.ndarray]:
    """The figures (``FIGURES``) per chain, each shape (3,), of torques tau and rates omega (n, 3) sampled
    at equal intervals (the RMS is the mean over the samples)."""
    k = np.argmax(np.abs(tau), axis=0)
    return {"peak_tau": tau[k, np.arange(3)], "rms_tau": np.sqrt(np.mean(tau**2, axis=0)),
            "peak_speed": np.max(np.abs(omega), axis=0), "peak_power": np.max(np.abs(tau * omega), axis=0)}


def _run(robot: Robot, trajectory, pipeline: str, variant: dict):
    from study.pipelines import run_pipeline
    result = run_pipeline(pipeline, robot, trajectory, variant)
    if result.status != "ok":
        raise StudyError(f"sizing: pipeline {pipeline} [{variant}] is {result.status}: {result.message}")
    return result


def demands(robot: Robot, trajectory, models=MODELS) -> pd.DataFrame:
    """Tidy table, one row per model and chain: the figures (SI) and, for every model, the signed relative
    error of each against the reference's (``<figure>_error``; 0 for the reference itself)."""
    rows, reference = [], None
    for label, pipeline, variant in models:
        result = _run(robot, trajectory, pipeline, variant)
        figures = chain_figures(result.tau, result.omega)
        if reference is None:
            reference = figures  # the first model is the reference
        for i in range(3):
            row = {"model": label, "chain": i + 1}
            for key in FIGURES:
                row[key] = float(figures[key][i])
            for key in FIGURES:
                ref = abs(reference[key][i])
                row[f"{key}_error"] = (abs(figures[key][i]) - ref) / ref if ref > 0 else math.nan
            rows.append(row)
    return pd.DataFrame(rows)


def holds(motors: Motors, tau: np.ndarray, omega: np.ndarray) -> bool:
    """Whether every chain's demands lie within the motors' limits."""
    figures = chain_figures(tau, omega)
    return bool(np.all(np.abs(figures["peak_tau"]) <= motors.peak_torque)
                and np.all(figures["rms_tau"] <= motors.rms_torque)
                and np.all(figures["peak_speed"] <= motors.top_speed))


def fastest_cycle(robot: Robot, path: PathSpec, pipeline: str = "loop-closure", variant: dict | None = None,
                  options: SizingOptions | None = None) -> float:
    """The shortest duration (s) of ``path`` whose demands by ``pipeline`` stay within ``robot.motors``
    (bisection, module docstring). ParameterError (one line) without ``[motors]``, or when the motors
    cannot hold the path even at ``options.longest``."""
    options = options or SizingOptions()
    motors = robot.motors
    if motors is None:
        raise ParameterError(f"robot {robot.name!r} has no [motors] section: the fastest cycle needs the motors' "
                             "limits")
    variant = variant or {}
    # the same number of samples at every duration (the path's own), so that the peaks are sampled alike
    n_steps = max(1, int(round(path.duration / path.dt)))

    def feasible(T: float) -> bool:
        result = _run(robot, replace(path, duration=T, dt=T / n_steps).trajectory(robot), pipeline, variant)
        return holds(motors, result.tau, result.omega)

    # bracket from the path's own duration, halving or doubling it (no pipeline is run at durations far
    # from the answer, where a model's own accuracy promise may not hold)
    lo = hi = float(path.duration)
    if feasible(hi):
        while feasible(lo):
            hi, lo = lo, 0.5 * lo
            if lo < options.shortest:
                return hi
    else:
        while not feasible(hi):
            lo, hi = hi, 2.0 * hi
            if hi > options.longest:
                raise ParameterError(
                    f"the motors (peak {motors.peak_torque:g} N m, RMS {motors.rms_torque:g} N m, "
                    f"{motors.top_speed:g} rad/s) cannot hold this path even in {options.longest:g} s "
                    f"({pipeline} torques)")
    while hi - lo > options.rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
    return hi


def fastest_cycles(robot: Robot, path: PathSpec, models=MODELS, options: SizingOptions | None = None) -> pd.DataFrame:
    """Each model's predicted fastest cycle (s) and its signed error against the reference's (positive:
    the model predicts a longer cycle than the motors allow, conservative)."""
    rows = []
    for label, pipeline, variant in models:
        rows.append({"model": label, "fastest_cycle": fastest_cycle(robot, path, pipeline, variant, options)})
    frame = pd.DataFrame(rows)
    frame["fastest_cycle_error"] = frame["fastest_cycle"] / frame["fastest_cycle"].iloc[0] - 1.0
    return frame


def format_demands(frame: pd.DataFrame) -> str:
    """The demands table as printed (signed errors in %)."""
    lines = [f"{'model':30s} {'chain':>5s} {'peak tau N m':>13s} {'err %':>7s} {'RMS tau N m':>12s} {'err %':>7s} "
             f"{'peak |omega| rad/s':>18s} {'peak power W':>13s} {'err %':>7s}"]
    for row in frame.itertuples():
        lines.append(f"{row.model:30s} {row.chain:5d} {row.peak_tau:13.4f} {100 * row.peak_tau_error:+7.2f} "
                     f"{row.rms_tau:12.4f} {100 * row.rms_tau_error:+7.2f} {row.peak_speed:18.4f} "
                     f"{row.peak_power:13.2f} {100 * row.peak_power_error:+7.2f}")
    lines.append("errors: (|model| - |reference|) / |reference|; + over-estimates (conservative), - under-estimates")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------------
# Mass sensitivity: the conclusions carried across the masses, not stated for one guess
# ---------------------------------------------------------------------------------------------------------
#: Rated payloads of the sweep (kg). The RL5-1450's data set is named for 6 kg (RL5_6kg_*.m); the
#: D3S-800's is not known: 2 kg is an assumption (the payload the study's torque sweep already uses).
RATED_PAYLOAD = {"d3s800": 2.0, "rl5_1450": 6.0}


@dataclass(frozen=True)
class SensitivityOptions:
    """The mass sweep (``mass_sensitivity``).

    Attributes
    ----------
    robots : tuple of str
        Robots of ``models/``.
    factors : tuple of float
        Each mass of ``[inertia]`` (``control.MASS_KEYS``) scaled by each factor, one at a time (a mass that
        is zero, the RL5-1450's rods, is not varied).
    payload_fractions : tuple of float
        Payloads as fractions of ``RATED_PAYLOAD`` (0 is the nominal robot, not repeated).
    path : PathSpec
        The pick-and-place cycle in 0.5 s.
    tracking : tuple of str
        Controller models whose computed-torque tracking error is measured (on the reference plant, the
        model built on the same masses as the plant: the error is the model's simplification alone).
    """

    robots: tuple[str, ...] = ("d3s800", "rl5_1450")
    factors: tuple[float, ...] = (0.5, 2.0)
    payload_fractions: tuple[float, ...] = (0.5, 1.0)
    path: PathSpec = PathSpec(kind="cycle", law="cycloidal", duration=0.5)
    tracking: tuple[str, ...] = ("reference", "simplified:rod_mass=ignored", "lumped-mass:split=half",
                                 "lumped-mass:split=two-thirds")


def mass_variants(robot: Robot, name: str, options: SensitivityOptions) -> list[tuple[str, float, Robot]]:
    """(varied, value, robot) of the sweep: ``nominal`` (1.0), each non-zero mass times each factor, and
    ``payload`` at each fraction of the rated payload (value in kg)."""
    from study.delta.robot import with_payload
    from study.experiments.control import MASS_KEYS
    out = [("nominal", 1.0, robot)]
    for key in MASS_KEYS:
        if getattr(robot.inertia, key) == 0.0:
            continue
        for factor in options.factors:
            out.append((key, float(factor), replace(robot, inertia=replace(robot.inertia, **{
                key: getattr(robot.inertia, key) * factor}))))
    for fraction in options.payload_fractions:
        kg = fraction * RATED_PAYLOAD[name]
        out.append(("payload", kg, with_payload(robot, kg)))
    return out


def loop_record(result) -> dict:
    """What the design study keeps of one closed-loop run (``control.ControlResult``): its model label,
    status, message and ``summary()``; small and picklable (a worker process returns it)."""
    return {"model": result.model, "status": result.status, "message": result.message, "summary": result.summary()}


def variant_rows(name: str, varied: str, value: float, robot: Robot, path: PathSpec, tracking=(),
                 models=MODELS) -> tuple[pd.DataFrame, dict[str, dict]]:
    """One robot of the mass sweep (``mass_variants``): the rows of ``mass_sensitivity`` and the
    closed-loop record (``loop_record``) of each tracked model (computed-torque, ``ControlOptions()``,
    the reference plant, no model error, no payload). StudyError when a tracked run is not ``ok``."""
    from study.experiments.control import simulate
    trajectory = path.trajectory(robot)
    frame = demands(robot, trajectory, models)
    frame["max_tracking_error"] = np.nan
    frame["segment_end_tracking_error"] = np.nan
    loops = {}
    for model in tracking:
        result = simulate(robot, trajectory, model, "computed-torque")
        if result.status != "ok":
            raise StudyError(f"mass sensitivity: {name} {varied}={value:g}, {model}: {result.status}: "
                             f"{result.message}")
        loops[model] = record = loop_record(result)
        summary = record["summary"]
        rows = frame["model"] == model
        frame.loc[rows, "max_tracking_error"] = summary["max_position_error"]
        frame.loc[rows, "segment_end_tracking_error"] = float(np.nanmax(summary["segment_end_errors"]))
    frame.insert(0, "robot", name)
    frame.insert(1, "varied", varied)
    frame.insert(2, "value", value)
    return frame, loops


def mass_sensitivity(options: SensitivityOptions | None = None) -> pd.DataFrame:
    """Every model's signed peak and RMS torque errors per chain (``demands``) and the computed-torque
    tracking error of the models in ``options.tracking`` (max |P - P_d| and the largest error at a segment
    end, m; the same on the three chain rows of a model; NaN for a model not tracked), over the mass
    sweep of each robot. One row per robot, variation, model and chain (``variant_rows``)."""
    from study.delta.library import load
    options = options or SensitivityOptions()
    frames = []
    for name in options.robots:
        for varied, value, robot in mass_variants(load(name), name, options):
            frames.append(variant_rows(name, varied, value, robot, options.path, options.tracking)[0])
    return pd.concat(frames, ignore_index=True)


def sensitivity_ranges(frame: pd.DataFrame) -> pd.DataFrame:
    """Per robot and model, the range over the sweep (and the chains) of the signed peak and RMS torque
    errors and of the tracking errors: the conclusions as ranges (columns ``<figure>_min``, ``_max``)."""
    keys = ["peak_tau_error", "rms_tau_error", "max_tracking_error", "segment_end_tracking_error"]
    grouped = frame.groupby(["robot", "model"], sort=False)[keys]
    out = grouped.min().add_suffix("_min").join(grouped.max().add_suffix("_max"))
    return out.reset_index()


def write_mass_sensitivity(results=None, options: SensitivityOptions | None = None) -> pd.DataFrame:
    """Run ``mass_sensitivity`` and write it to ``results/mass_sensitivity.csv`` (atomically)."""
    from study.io import write_csv
    from study.paths import ResultsDir
    results = results if results is not None else ResultsDir()
    frame = mass_sensitivity(options)
    write_csv(frame, results.mass_sensitivity)
    return frame
