"""The design and control study (``delta-study design``): the data behind the report's answer to "can the
simplified model size the motors and drive a controller?".

Three tables and a manifest in ``results/design/`` (``study.paths.DesignDir``), every choice from
``study.experiments.design`` (``DESIGN_*``) and written into the manifest:

- ``sizing.csv`` (``sizing_table``): per robot, model and chain over the pick-and-place cycle
  (``CYCLE_PATH``): signed peak torque, RMS torque, peak arm speed, peak power, and each figure's signed
  error against the reference (``study.experiments.sizing.demands``: positive over-estimates, a motor chosen
  with it is conservative; negative under-estimates, it is not).
- ``sensitivity.csv`` (``sensitivity_table``): the same figures and errors with each mass of ``[inertia]``
  scaled (0.5x, 1x, 2x) and the payload from 0 to the rated one (``sizing.mass_sensitivity``), and the
  computed-torque tracking error of the models of ``DESIGN_SENSITIVITY_TRACKING`` (controller built on the
  plant's own masses: the error is the model's simplification alone). Columns ``factor`` (the varied mass
  over its nominal value, 1 on the nominal and payload rows) and ``payload`` (kg) say what each row's
  robot carries.
- ``tracking.csv`` (``tracking_table``): computed-torque control of the cycle at the default bandwidth
  (``control.ControlOptions``), each controller model on each plant, with the controller's masses right
  and with every mass of ``[inertia]`` off by ``DESIGN_MASS_ERROR`` (+20 %: the controller's robot is
  heavier than the plant): max and RMS |P - P_d| (m), |P - P_d| at each segment end (``end_error_<k>``)
  and at the pick and place points (``pick_place_error``, the largest over ``PICK_PLACE_SEGMENTS``), the
  largest arm-angle error (rad), the peak torque (N m), the run's status and message.

The four files appear together or not at all (``study.io.atomic_paths``); every input is checked before
anything runs (``DesignOptions``: one line naming it).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from study.delta.trajectory import PathSpec
from study.errors import ParameterError, StudyError, VariantError
from study.experiments import control, sizing
from study.experiments.design import (CYCLE_PATH, DESIGN_LAW, DESIGN_MASS_ERROR, DESIGN_MASS_FACTORS,
                                      DESIGN_PAYLOAD_FRACTIONS, DESIGN_PLANT_MASSES, DESIGN_PLANTS, DESIGN_ROBOTS,
                                      DESIGN_SENSITIVITY_TRACKING, DESIGN_SIZING_MODELS, DESIGN_TRACKING_MODELS,
                                      DESIGN_TRACKING_ROBOT, PICK_PLACE_SEGMENTS)
from study.experiments.workers import run_ordered
from study.paths import DesignDir

#: The two mass cases of the tracking table: the controller's masses right, and off.
MASSES_RIGHT, MASSES_OFF = "right", "off"


def _factors(name: str, values) -> tuple[float, ...]:
    """A tuple of positive finite numbers (ParameterError naming ``name`` and the bad value)."""
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ParameterError(f"{name} must be positive finite numbers, got {v!r}")
        out.append(float(v))
    if not out:
        raise ParameterError(f"{name}: at least one value is needed")
    return tuple(out)


def _robot_names(robots) -> tuple[str, ...]:
    from study.delta.library import load
    from study.delta.dynamics import require_inertia
    for name in robots:
        require_inertia(load(name))  # an unknown robot, or one without masses: one line
    return tuple(robots)


@dataclass(frozen=True)
class DesignOptions:
    """The choices of one design study (defaults: ``study.experiments.design``; SI units).

    Attributes
    ----------
    robots : tuple of str
        Robots of ``models/`` sized and swept.
    sizing_models : tuple of str
        Labels of ``sizing.MODELS`` (``reference`` first).
    factors : tuple of float
        Scales of each mass of ``[inertia]`` in the sweep (positive; the nominal 1x row is always there).
    payload_fractions : tuple of float
        Payloads as fractions of ``sizing.RATED_PAYLOAD`` (positive; 0 is the nominal row).
    sensitivity_tracking : dict
        Robot name -> controller models (``control.MODELS`` syntax) tracked over the sweep (a robot not
        swept: its entry is not used).
    tracking_robot : str
        The robot of the tracking table.
    tracking_models : tuple of str
        Controller models of the tracking table.
    plants : tuple of str
        ``control.PLANTS``.
    plant_masses : dict
        Plant -> the mass cases it runs (``MASSES_RIGHT``, ``MASSES_OFF``); a plant not named runs both.
    mass_error : float
        Relative change of every mass of ``[inertia]`` in the controller's robot (the "masses off" case).
    law : str
        ``control.LAWS``.
    path : PathSpec
        The path of every table (the pick-and-place cycle in 0.5 s).
    loop : control.ControlOptions
        The closed loop's settings (rate, bandwidth, damping, plant step).
    """

    robots: tuple[str, ...] = DESIGN_ROBOTS
    sizing_models: tuple[str, ...] = DESIGN_SIZING_MODELS
    factors: tuple[float, ...] = DESIGN_MASS_FACTORS
    payload_fractions: tuple[float, ...] = DESIGN_PAYLOAD_FRACTIONS
    sensitivity_tracking: dict = field(default_factory=lambda: dict(DESIGN_SENSITIVITY_TRACKING))
    tracking_robot: str = DESIGN_TRACKING_ROBOT
    tracking_models: tuple[str, ...] = DESIGN_TRACKING_MODELS
    plants: tuple[str, ...] = DESIGN_PLANTS
    plant_masses: dict = field(default_factory=lambda: dict(DESIGN_PLANT_MASSES))
    mass_error: float = DESIGN_MASS_ERROR
    law: str = DESIGN_LAW
    path: PathSpec = CYCLE_PATH
    loop: control.ControlOptions = field(default_factory=control.ControlOptions)

    def __post_init__(self) -> None:
        known = [label for label, _, _ in sizing.MODELS]
        for label in self.sizing_models:
            if label not in known:
                raise VariantError(f"unknown sizing model {label!r}; known: {', '.join(known)}")
        if not self.sizing_models or self.sizing_models[0] != "reference":
            raise ParameterError(f"sizing models must start with the reference, got {', '.join(self.sizing_models)}")
        object.__setattr__(self, "factors", _factors("mass factors", self.factors))
        object.__setattr__(self, "payload_fractions", _factors("payload fractions", self.payload_fractions))
        for model in (*self.tracking_models, *(m for ms in self.sensitivity_tracking.values() for m in ms)):
            control.parse_model(model)  # VariantError naming it
        if "reference" not in self.tracking_models:
            raise ParameterError("tracking models must include the reference (the exact model the others are "
                                 f"compared with), got {', '.join(self.tracking_models) or 'none'}")
        for plant in self.plants:
            if plant not in control.PLANTS:
                raise VariantError(f"unknown plant {plant!r}; known: {', '.join(control.PLANTS)}")
        for plant, cases in self.plant_masses.items():  # a plant not run here: its entry is not used
            if not cases or not set(cases) <= {MASSES_RIGHT, MASSES_OFF}:
                raise ParameterError(f"plant masses of {plant!r} must be mass cases among {MASSES_RIGHT}, "
                                     f"{MASSES_OFF}, got {cases!r}")
        if self.plants[0] != "reference" or self.plant_masses.get("reference", (MASSES_RIGHT, MASSES_OFF)) != \
                (MASSES_RIGHT, MASSES_OFF):
            raise ParameterError("the reference plant comes first and runs both mass cases (the others are "
                                 "compared with it)")
        if self.law not in control.LAWS:
            raise VariantError(f"unknown control law {self.law!r}; known: {', '.join(control.LAWS)}")
        e = self.mass_error
        if isinstance(e, bool) or not isinstance(e, (int, float)) or not math.isfinite(e) or e <= -1.0 or e == 0.0:
            raise ParameterError(f"mass error must be a finite non-zero fraction above -1, got {e!r}")
        for models in self.sensitivity_tracking.values():
            for model in models:  # its tracking error is kept on its rows of the sweep
                if model not in self.sizing_models:
                    raise ParameterError(f"sensitivity tracking model {model!r} is not a sizing model "
                                         f"({', '.join(self.sizing_models)})")
        _robot_names((*self.robots, self.tracking_robot))
        if self.path.kind not in ("line", "cycle"):
            raise ParameterError(f"the design study runs on a line or the cycle, not {self.path.kind!r}")

    def choices(self) -> dict:
        """The options as written into the manifest (JSON types)."""
        out = asdict(self)
        out["path"] = asdict(self.path)
        out["sensitivity_tracking"] = {k: list(v) for k, v in self.sensitivity_tracking.items()}
        out["plant_masses"] = {k: list(v) for k, v in self.plant_masses.items()}
        return out


def display(model: str) -> str:
    """A model as the report names it, ``pipeline key=value`` (``simplified:rod_mass=ignored`` ->
    ``simplified rod_mass=ignored``); ``none`` is ``none (PD only)``."""
    if model == "none":
        return "none (PD only)"
    return model.replace(":", " ").replace(",", " ")


def _sizing_models(labels) -> tuple:
    return tuple(m for label in labels for m in sizing.MODELS if m[0] == label)


def sizing_table(options: DesignOptions) -> pd.DataFrame:
    """Per robot, model and chain: ``sizing.demands`` over ``options.path`` (column ``robot`` first)."""
    from study.delta.library import load
    frames = []
    for name in options.robots:
        robot = load(name)
        frame = sizing.demands(robot, options.path.trajectory(robot), _sizing_models(options.sizing_models))
        frame.insert(0, "robot", name)
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def sensitivity_table(options: DesignOptions) -> pd.DataFrame:
    """``sizing.mass_sensitivity`` per robot (its tracked models from ``options.sensitivity_tracking``), the
    rows of ``options.sizing_models``, with the columns ``factor`` and ``payload`` (kg)."""
    frames = []
    for name in options.robots:
        frame = sizing.mass_sensitivity(sizing.SensitivityOptions(
            robots=(name,), factors=options.factors, payload_fractions=options.payload_fractions,
            path=options.path, tracking=tuple(options.sensitivity_tracking.get(name, ()))))
        frames.append(frame[frame["model"].isin(options.sizing_models)])
    frame = pd.concat(frames, ignore_index=True)
    masses = frame["varied"].isin(control.MASS_KEYS)
    frame.insert(3, "factor", np.where(masses, frame["value"], 1.0))
    frame.insert(4, "payload", np.where(frame["varied"] == "payload", frame["value"], 0.0))
    return frame


def pick_place_indices(trajectory) -> list[int]:
    """Indices (0-based) of the segment ends that are pick or place points: ``PICK_PLACE_SEGMENTS`` of the
    cycle, the end of a line."""
    if trajectory.label.get("kind") == "cycle":
        return [k - 1 for k in PICK_PLACE_SEGMENTS]
    return [0]


def _tracking_cases(options: DesignOptions):
    """(plant, model, masses, model error or None) of the tracking table, in its row order."""
    off = {key: float(options.mass_error) for key in control.MASS_KEYS}
    for plant in options.plants:
        for model in options.tracking_models:
            for masses, error in ((MASSES_RIGHT, None), (MASSES_OFF, off)):
                if masses in options.plant_masses.get(plant, (MASSES_RIGHT, MASSES_OFF)):
                    yield plant, model, masses, error


def _tracking_row(options: DesignOptions, plant: str, masses: str, error, record: dict, picks) -> dict:
    """One row of the tracking table from a run's ``sizing.loop_record``."""
    s = record["summary"]
    ends = np.asarray(s["segment_end_errors"])
    return {"robot": options.tracking_robot, "plant": plant, "model": record["model"], "masses": masses,
            "mass_error": 0.0 if error is None else float(options.mass_error),
            "max_position_error": s["max_position_error"], "rms_position_error": s["rms_position_error"],
            "pick_place_error": float(np.max(ends[picks])),
            **{f"end_error_{k + 1}": float(v) for k, v in enumerate(ends)},
            "max_angle_error": float(np.max(s["max_angle_error"])), "peak_tau": float(np.max(s["peak_tau"])),
            "status": record["status"], "message": record["message"]}


def tracking_table(options: DesignOptions) -> pd.DataFrame:
    """Every (plant, controller model, mass case) of ``options`` on the tracking robot: one row each."""
    from study.delta.library import load
    robot = load(options.tracking_robot)
    trajectory = options.path.trajectory(robot)
    picks = pick_place_indices(trajectory)
    rows = []
    for plant, model, masses, error in _tracking_cases(options):
        result = control.simulate(robot, trajectory, model, options.law, options.loop, error, 0.0, plant)
        rows.append(_tracking_row(options, plant, masses, error, sizing.loop_record(result), picks))
    return pd.DataFrame(rows)


@dataclass
class DesignResult:
    """The three tables, the CPU seconds each took, and the options."""

    sizing: pd.DataFrame
    sensitivity: pd.DataFrame
    tracking: pd.DataFrame
    cpu_seconds: dict
    options: DesignOptions


def _loop_key(robot_key: tuple, model: str, law: str, loop, error, plant: str) -> tuple:
    """What makes two closed-loop runs the same run: the robot (name, varied mass, value), the model
    (canonical label), the law, the loop's settings, the controller's model error and the plant."""
    return (robot_key, control.model_label(*control.parse_model(model)), law, loop,
            None if error is None else tuple(sorted(error.items())), plant)


def _variant_unit(name, varied, value, robot, path, tracking):
    """A task of ``run_design``: one robot of the mass sweep (``sizing.variant_rows``), with its CPU."""
    started = time.process_time()
    frame, loops = sizing.variant_rows(name, varied, value, robot, path, tracking)
    return frame, loops, time.process_time() - started


def _loop_unit(robot, path, model, law, loop, error, plant):
    """A task of ``run_design``: one closed-loop run of the tracking table (``sizing.loop_record``), with
    its CPU."""
    started = time.process_time()
    result = control.simulate(robot, path.trajectory(robot), model, law, loop, error, 0.0, plant)
    return sizing.loop_record(result), time.process_time() - started


def run_design(options: DesignOptions | None = None, jobs: int = 1) -> DesignResult:
    """The three tables of ``options``, each run once.

    The work is planned before anything runs, so that nothing is computed twice: the sizing table is the
    nominal robots' rows of the mass sweep (the same ``demands`` call, its rows of ``sizing_models`` in
    their order), and a closed loop the sweep already runs (the nominal tracking robot's computed-torque
    runs at the default loop settings) is not run again for the tracking table. The independent tasks
    (one per robot of the sweep, one per closed loop) run in ``jobs`` worker processes; the tables are the
    same for any ``jobs`` (``sizing_table``, ``sensitivity_table`` and ``tracking_table`` compute each one
    alone). ``cpu_seconds``: per table, the CPU its tasks took (in whichever process ran them; a shared
    run counted once, in the mass sweep; the nominal demands counted in the sizing table).
    """
    from study.delta.library import load
    options = options or DesignOptions()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ParameterError(f"jobs must be a positive integer, got {jobs!r}")
    variants, tasks = [], []
    for name in options.robots:
        sweep = sizing.SensitivityOptions(robots=(name,), factors=options.factors,
                                          payload_fractions=options.payload_fractions, path=options.path,
                                          tracking=tuple(options.sensitivity_tracking.get(name, ())))
        for varied, value, robot in sizing.mass_variants(load(name), name, sweep):
            variants.append((name, varied, value, sweep.tracking))
            tasks.append((_variant_unit, (name, varied, value, robot, options.path, sweep.tracking)))
    shared = {_loop_key((name, varied, value), model, "computed-torque", control.ControlOptions(), None, "reference")
              for name, varied, value, tracked in variants for model in tracked}
    robot = load(options.tracking_robot)
    nominal = (options.tracking_robot, "nominal", 1.0)
    cases, loops = list(_tracking_cases(options)), []
    for plant, model, masses, error in cases:
        key = _loop_key(nominal, model, options.law, options.loop, error, plant)
        loops.append(key)
        if key not in shared:
            shared.add(key)
            tasks.append((_loop_unit, (robot, options.path, model, options.law, options.loop, error, plant)))
    results = run_ordered(tasks, jobs)

    cpu = {"sizing": 0.0, "sensitivity": 0.0, "tracking": 0.0}
    records, frames, sizing_frames = {}, [], []
    for (name, varied, value, tracked), (frame, runs, seconds) in zip(variants, results):
        for model, record in runs.items():
            records[_loop_key((name, varied, value), model, "computed-torque", control.ControlOptions(), None,
                              "reference")] = record
        if varied == "nominal":
            cpu["sizing"] += seconds  # the sizing table's demands; its tracking columns are the sweep's
            by_model = frame.drop(columns=["varied", "value", "max_tracking_error", "segment_end_tracking_error"])
            sizing_frames.append(pd.concat([by_model[by_model["model"] == label] for label in options.sizing_models],
                                           ignore_index=True))
        else:
            cpu["sensitivity"] += seconds
        frames.append(frame[frame["model"].isin(options.sizing_models)])
    for task, result in zip(tasks[len(variants):], results[len(variants):]):
        _, (robot_, path_, model, law, loop, error, plant) = task
        records[_loop_key(nominal, model, law, loop, error, plant)] = result[0]
        cpu["tracking"] += result[1]

    sensitivity = pd.concat(frames, ignore_index=True)
    masses = sensitivity["varied"].isin(control.MASS_KEYS)
    sensitivity.insert(3, "factor", np.where(masses, sensitivity["value"], 1.0))
    sensitivity.insert(4, "payload", np.where(sensitivity["varied"] == "payload", sensitivity["value"], 0.0))
    picks = pick_place_indices(options.path.trajectory(robot))
    tracking = pd.DataFrame([_tracking_row(options, plant, masses, error, records[key], picks)
                             for (plant, model, masses, error), key in zip(cases, loops)])
    return DesignResult(sizing=pd.concat(sizing_frames, ignore_index=True), sensitivity=sensitivity,
                        tracking=tracking, cpu_seconds=cpu, options=options)


def write_design(folder: str | Path, options: DesignOptions | None = None, jobs: int = 1) -> DesignResult:
    """Run the study (``run_design``, ``jobs`` worker processes) and write its three tables and manifest
    into ``folder`` (``DesignDir``), together."""
    from study.delta.library import load
    from study.io import atomic_paths, check_output, dump_csv, dump_json, sha256_file
    from study.pipelines import study_packages
    from study.provenance import provenance

    out = DesignDir(Path(folder))
    targets = (out.sizing, out.sensitivity, out.tracking, out.manifest)
    for target in targets:
        check_output(target)  # before any work: a folder that cannot be written is refused at once
    result = run_design(options, jobs)
    options = result.options
    with atomic_paths(*targets) as (sizing_tmp, sensitivity_tmp, tracking_tmp, manifest_tmp):
        files = {}
        for frame, tmp, target in ((result.sizing, sizing_tmp, out.sizing),
                                   (result.sensitivity, sensitivity_tmp, out.sensitivity),
                                   (result.tracking, tracking_tmp, out.tracking)):
            dump_csv(frame, tmp)
            files[target.name] = {"sha256": sha256_file(tmp), "rows": len(frame)}
        robots = dict.fromkeys((*options.robots, options.tracking_robot))
        dump_json({"kind": "design", "choices": options.choices(), "rated_payload": dict(sizing.RATED_PAYLOAD),
                   "mass_keys": list(control.MASS_KEYS), "pick_place_segments": list(PICK_PLACE_SEGMENTS),
                   "files": files, "cpu_seconds": result.cpu_seconds,
                   "robots": {name: load(name).to_dict() for name in robots},
                   "provenance": provenance(study_packages())}, manifest_tmp)
    return result


@dataclass
class DesignData:
    """What ``delta-study design`` wrote, as the report reads it."""

    sizing: pd.DataFrame
    sensitivity: pd.DataFrame
    tracking: pd.DataFrame
    manifest: dict

    @classmethod
    def load(cls, results: str | Path) -> "DesignData":
        """FileNotFoundError when the folder or a file is missing; StudyError when a table is not the one
        the manifest vouches for (SHA-256)."""
        import json

        from study.io import sha256_file
        from study.paths import ResultsDir
        folder = ResultsDir(Path(results)).design
        manifest = json.loads(folder.manifest.read_text())
        for path in (folder.sizing, folder.sensitivity, folder.tracking):
            if sha256_file(path) != manifest["files"][path.name]["sha256"]:
                raise StudyError(f"{path} is not the table its manifest vouches for (SHA-256): rerun delta-study design")
        read = lambda p: pd.read_csv(p, keep_default_na=False, na_values=[""])  # noqa: E731 (empty messages stay '')
        return cls(read(folder.sizing), read(folder.sensitivity), read(folder.tracking), manifest)


#: A torque error within this fraction of the reference's figure is no error: the simplified model's stated
#: torque accuracy (1e-6 of the chain's peak, its ``Options.rel_tau``); its measured errors are ~1e-12.
EXACT_REL = 1e-6
#: The side of a signed error range: ``exact`` (within EXACT_REL), ``over`` (never below: a motor chosen
#: with it is conservative), ``under`` (never above: it is not), ``both``.
SIDES = ("exact", "over", "under", "both")


def side(lo: float, hi: float) -> str:
    """The side (``SIDES``) of the signed relative errors in [lo, hi]."""
    if max(abs(lo), abs(hi)) <= EXACT_REL:
        return "exact"
    if lo >= -EXACT_REL:
        return "over"
    if hi <= EXACT_REL:
        return "under"
    return "both"


def error_ranges(sensitivity: pd.DataFrame) -> pd.DataFrame:
    """Per robot and model (the reference left out), the range over the mass sweep and the chains of the
    signed peak and RMS torque errors and of the tracking errors (``sizing.sensitivity_ranges``), with the
    side of each torque error (``peak_side``, ``rms_side``)."""
    ranges = sizing.sensitivity_ranges(sensitivity[sensitivity["model"] != "reference"])
    for key in ("peak", "rms"):
        ranges[f"{key}_side"] = [side(lo, hi) for lo, hi in zip(ranges[f"{key}_tau_error_min"],
                                                                 ranges[f"{key}_tau_error_max"])]
    return ranges
