"""The study as a Python library: load a robot, make a path, run a pipeline, compare it with the reference.

The same steps as the command line (``delta-study run`` and ``delta-study table``), as functions that return
the study's own objects (``Robot``, ``PathSpec``/``Trajectory``, ``PipelineResult``, a pandas frame of
per-chain metrics)::

    from study import load_robot, path, run, compare

    robot = load_robot("models/d3s800.toml")            # or load_robot() for the D3S-800
    line = path(plan=30.0, elevation=45.0, duration=0.1)  # the paper's kind of path (angles in deg)
    result = run("simplified", robot, line, flarm="azimuth", solver="lstsq")
    reference = run("loop-closure", robot, line)
    print(compare(result, reference)[["chain", "max_abs_omega_error", "rel_max_omega_error"]])
    samples = result.to_frame()                          # tidy: one row per sample and chain, SI units
    loop = control(robot, path(kind="cycle", duration=0.5), model="simplified:rod_mass=ignored",
                   model_error={"forearm_mass": 0.2})       # closed loop: loop.summary(), loop.to_frame()
    print(size(robot, path(kind="cycle", duration=0.5)))   # peak and RMS torque, speed, power per model

Every value is SI (m, rad, s, rad/s, N m) except the plan and elevation angles of a ``PathSpec``, which are
degrees as on the command line. Every error the user can fix is a ``study.errors.StudyError`` with a
one-line message. Importing this module is cheap: pandas and the engines (Exudyn, MuJoCo) are imported
only when a function needs them (an engine only when its pipeline is run).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from numbers import Real
from pathlib import Path
from typing import TYPE_CHECKING

from study.errors import ParameterError
from study.delta.trajectory import PathSpec, Trajectory

if TYPE_CHECKING:  # for annotations only: importing them costs pandas
    import pandas as pd

    from study.delta.robot import Robot
    from study.pipelines.result import PipelineResult
    from study.pipelines.spec import PipelineSpec

__all__ = ["load_robot", "path", "run", "compare", "validate", "control", "size", "pipeline_names", "pipeline_spec",
           "Validation"]



def __getattr__(name: str):
    """``REFERENCE`` (the pipeline every other is compared with) and ``TIME_MATCH_ATOL``, named where they
    are defined (the registry, the metrics) and imported only when asked for: importing this module stays
    cheap."""
    if name == "REFERENCE":
        from study.pipelines import REFERENCE

        return REFERENCE
    if name == "TIME_MATCH_ATOL":
        from study.experiments.metrics import TIME_MATCH_ATOL

        return TIME_MATCH_ATOL
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def load_robot(name_or_path: str | Path | None = None) -> "Robot":
    """Read and validate a robot parameter file.

    Parameters
    ----------
    name_or_path : str, Path or None
        A TOML robot file (see ``models/d3s800.toml`` for the keys and units), or the name of a robot file
        shipped in ``models/`` without its suffix (``"d3s800"``); None is the D3S-800 of the paper.

    Returns
    -------
    Robot
        The frozen, validated geometry (m, rad) and, if the file has an ``[inertia]`` section, its mass
        model (kg, kg m^2).

    Raises
    ------
    ParameterError
        A missing or unreadable file, a missing key, a wrong unit, or a geometry that cannot form a Delta.
    """
    from study.delta.library import load

    return load(name_or_path)  # the library's one rule: a name of models/ first, else a path


_PATH_FIELDS = tuple(f.name for f in dataclasses.fields(PathSpec))


def path(**fields) -> PathSpec:
    """A path of the platform centre, as the study labels it (``study.delta.trajectory.PathSpec``).

    Parameters
    ----------
    **fields
        Any field of ``PathSpec``; the defaults are the paper's path (section 9): a straight ``line`` from
        home under the ``constant`` law, plan 45 deg, elevation 45 deg, 0.8 m/s for 0.25 s, every 1 ms.
        ``plan`` and ``elevation`` are in degrees; ``speed`` m/s, ``distance`` m, ``duration`` and ``dt``
        s, ``start`` a point (x, y, z) in m or None for the robot's home.

    Returns
    -------
    PathSpec
        Hashable; ``spec.trajectory(robot)`` samples it (``run`` does that for you).

    Raises
    ------
    ParameterError
        A field ``PathSpec`` does not have, text where it has a number, or a start that is not a point.
    """
    unknown = sorted(set(fields) - set(_PATH_FIELDS))
    if unknown:
        raise ParameterError(f"path() has no field {unknown[0]!r}; fields: {', '.join(_PATH_FIELDS)}")
    defaults = PathSpec()
    for name, value in fields.items():
        # A number where the default is one (a bool is not: True would run as 1 m/s); the ranges are
        # checked where the path is sampled, with the other values.
        if isinstance(getattr(defaults, name), float) and (isinstance(value, bool) or not isinstance(value, Real)):
            raise ParameterError(f"path(): {name} must be a number, got {value!r}")
    if fields.get("start") is not None:
        try:
            start = tuple(float(x) for x in fields["start"])
        except (TypeError, ValueError):
            start = ()
        if len(start) != 3:
            raise ParameterError(f"path(): start must be a point (x, y, z) in m, got {fields['start']!r}")
        fields["start"] = start
    return PathSpec(**fields)


def _robot(robot) -> "Robot":
    from study.delta.robot import Robot

    return robot if isinstance(robot, Robot) else load_robot(robot)


def _trajectory(robot: "Robot", trajectory) -> Trajectory:
    if isinstance(trajectory, Trajectory):
        return trajectory
    if isinstance(trajectory, PathSpec):
        return trajectory.trajectory(robot)
    raise ParameterError(f"trajectory must be a PathSpec (from path()) or a Trajectory, got "
                         f"{type(trajectory).__name__}")


def run(pipeline: str, robot, trajectory, *, options=None, **variant: str) -> "PipelineResult":
    """Run one pipeline on one path.

    Parameters
    ----------
    pipeline : str
        A pipeline name (``pipeline_names()``), optionally with variant overrides as on the command line:
        ``"simplified:flarm=azimuth,solver=lstsq"``.
    robot : Robot, str or Path
        A robot, or what ``load_robot`` accepts.
    trajectory : PathSpec or Trajectory
        The path (``path(...)``), or an already sampled ``Trajectory`` (t (n,) s; position, velocity,
        acceleration (n, 3) in m, m/s, m/s^2).
    options : object, optional
        The pipeline's own options object (e.g. ``study.pipelines.simplified.solver.Options``); None for its defaults.
    **variant : str
        Variant overrides, ``key="value"`` (``pipeline_spec(name).variants`` lists them, the default
        first); they update those given in ``pipeline``.

    Returns
    -------
    PipelineResult
        ``t`` (n,) s; ``theta`` (n, 3) rad, ``omega`` (n, 3) rad/s of chains 1..3; ``alpha`` (rad/s^2) and
        ``tau`` (N m) where the pipeline computes them; ``platform`` (n, 3) m; ``residual`` (n,);
        ``status`` (``"ok"`` promises the pipeline's stated accuracy) and ``message``. ``to_frame()`` gives
        the tidy per-sample table.

    Raises
    ------
    VariantError
        An unknown pipeline, variant key or value.
    UnreachableError
        A path that leaves the robot's workspace.
    ParameterError
        A bad robot file or path.
    """
    from study.experiments.cases import PipelineChoice
    from study.pipelines import run_pipeline

    choice = PipelineChoice.parse(pipeline)
    overrides = {**dict(choice.overrides), **variant}
    robot = _robot(robot)
    return run_pipeline(choice.name, robot, _trajectory(robot, trajectory), overrides, options)


def compare(result: "PipelineResult", reference: "PipelineResult") -> "pd.DataFrame":
    """Per-chain deviation of ``result`` from ``reference`` (usually the loop closure, ``REFERENCE``).

    Parameters
    ----------
    result, reference : PipelineResult
        Two runs on the same trajectory (the same sample times).

    Returns
    -------
    pandas.DataFrame
        Three rows (``chain`` 1..3) with the columns of ``study.experiments.metrics.METRIC_COLUMNS``: e.g.
        ``max_abs_theta_error`` (rad), ``max_abs_omega_error`` and ``rms_omega_error`` (rad/s),
        ``rel_max_omega_error`` (the largest error over the chain's peak |omega| on the path),
        ``peak_omega`` (rad/s), the same for alpha and tau where both compute them (NaN otherwise),
        ``max_platform_error`` (m) and ``max_residual``. A sample a pipeline did not compute (NaN) makes
        its chain's errors NaN, never a small number.

    Raises
    ------
    ParameterError
        The two results are not sampled at the same times.
    """
    import numpy as np

    from study.experiments.metrics import TIME_MATCH_ATOL, chain_metrics

    if result.n != reference.n or not np.allclose(result.t, reference.t, rtol=0.0, atol=TIME_MATCH_ATOL):
        raise ParameterError(f"compare: {result.pipeline} ({result.n} samples) and {reference.pipeline} "
                             f"({reference.n} samples) are not sampled at the same times; run both on one path")
    return chain_metrics(result, reference)


@dataclass
class Validation:
    """One pipeline against the loop closure on one path (what ``validate`` returns).

    Attributes
    ----------
    result, reference : PipelineResult
        The pipeline's run and the loop closure's on the same trajectory.
    metrics : pandas.DataFrame
        ``compare(result, reference)``: one row per chain.
    """

    result: "PipelineResult"
    reference: "PipelineResult"
    metrics: "pd.DataFrame"

    @property
    def max_abs_omega_error(self) -> float:
        """The largest arm-rate error over the chains (rad/s)."""
        return float(self.metrics.max_abs_omega_error.max())


def validate(robot, trajectory=None, pipeline: str = "simplified", *, options=None,
             **variant: str) -> Validation:
    """Run ``pipeline`` and the loop closure on one path and compare them per chain.

    Parameters
    ----------
    robot : Robot, str or Path
        A robot, or what ``load_robot`` accepts.
    trajectory : PathSpec, Trajectory or None
        The path; None is the paper's path (``path()``).
    pipeline, options, **variant
        As for ``run``.

    Returns
    -------
    Validation
        The two results and their per-chain metrics.
    """
    from study.experiments.cases import PipelineChoice
    from study.experiments.compare import compare as compare_with_reference

    robot = _robot(robot)
    trajectory = _trajectory(robot, path() if trajectory is None else trajectory)
    choice = PipelineChoice.parse(pipeline)
    comparison = compare_with_reference(robot, trajectory, choice.name, {**dict(choice.overrides), **variant},
                                        options=options, record=False)
    return Validation(comparison.result, comparison.reference, comparison.metrics)


def control(robot, trajectory, *, model: str = "reference", law: str = "computed-torque", plant: str = "reference",
            model_error: dict[str, float] | None = None, payload: float = 0.0, options=None):
    """Closed-loop control along ``trajectory`` (``delta-study control``): a 1 kHz zero-order-hold
    controller whose model is ``model`` (``reference``, ``simplified[:rod_mass=...]``,
    ``lumped-mass[:split=...]``, ``gravity``, ``none``) driving ``plant`` (``reference`` or ``pinocchio``).
    ``model_error``: mass key of ``[inertia]`` -> relative change (0.2 = +20 %) in the controller's model
    only; ``payload`` (kg) on the plant only; ``options`` a ``study.experiments.control.ControlOptions``.
    Returns a ``ControlResult`` (tracking errors per sample and chain, ``summary()``, ``to_frame()``)."""
    from study.experiments import control as ctl

    robot = _robot(robot)
    return ctl.simulate(robot, _trajectory(robot, trajectory), model, law, options, model_error, payload, plant)


def size(robot, trajectory) -> "pd.DataFrame":
    """Motor sizing along ``trajectory`` (``delta-study size``): per model and chain the signed peak and
    RMS torque (N m), peak arm speed (rad/s) and peak power (W), and each model's signed error against
    the reference's (over = conservative)."""
    from study.experiments.sizing import demands

    robot = _robot(robot)
    return demands(robot, _trajectory(robot, trajectory))


def pipeline_names() -> list[str]:
    """The names of every pipeline, built in and registered, in the study's display order. Listing them
    imports no engine."""
    from study.pipelines import pipeline_names

    return pipeline_names()


def pipeline_spec(name: str) -> "PipelineSpec":
    """What pipeline ``name`` declares about itself: ``variants`` (each key's values, the default first),
    ``quantities``, ``summary``, ``stated_accuracy(variant)`` (see ``study.pipelines.spec.PipelineSpec``). Imports the
    pipeline's module (and so its engine).

    Raises
    ------
    VariantError
        An unknown name.
    """
    from study.pipelines import get_spec

    return get_spec(name)

