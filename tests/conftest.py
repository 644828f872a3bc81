"""The session's shared fixtures: the robot and the paper's path; the small design study, the tiny maps and the
small study that holds every figure's input, with its report and the figures that report drew (each made once,
read-only); the Hypothesis profiles; the grouping of tests for pytest-xdist."""

from __future__ import annotations

import functools
import importlib
import json
import shutil
from pathlib import Path

import pytest

from study.delta.robot import load_robot
from study.delta.trajectory import PathSpec, straight_line
from study.experiments.design import PAPER_LITERAL
from study.experiments.maps import MapOptions


@pytest.fixture(scope="session")
def robot():
    return load_robot()


@pytest.fixture(scope="session")
def paper_path(robot):
    return straight_line(robot)


#: The controller models of the small design study: the exact model, the simplified model without its rods'
#: mass, and PD only.
DESIGN_TRACKED = ("reference", "simplified:rod_mass=ignored", "none")
#: Its path: the first 0.1 s of the paper's line (100 controller ticks: the study's 0.5 s cycle costs five times
#: as much; nothing the tests check depends on the path's length).
DESIGN_PATH = PathSpec(duration=0.1)


@pytest.fixture(scope="session")
def design_results(tmp_path_factory):
    """results/ holding one small design study (``write_design``), made once for the session and read by
    tests/experiments/test_design_study.py and the small study (below): one robot, one mass factor, one payload,
    three controller models, both plants (Pinocchio with the masses off only, the study's own cut), on
    DESIGN_PATH. Read-only: a test that edits it works on a copy."""
    from study.experiments.design_study import DesignOptions, write_design
    from study.paths import ResultsDir

    results = tmp_path_factory.mktemp("design") / "results"
    options = DesignOptions(robots=("d3s800",), factors=(2.0,), payload_fractions=(1.0,),
                            sensitivity_tracking={"d3s800": ("lumped-mass:split=half",)},
                            tracking_models=DESIGN_TRACKED, path=DESIGN_PATH)
    write_design(ResultsDir(results).design.root, options)
    return results, options


# Hypothesis profiles of tests/pipelines/test_properties.py (registered here: --hypothesis-profile is applied when pytest
# configures itself, before test modules are imported). default: few examples, derandomized and without the
# example database, so that `make test` is reproducible and fast; long: a real search (`make property`).
try:
    from hypothesis import settings as _hypothesis_settings
except ImportError:  # the property tests skip themselves without hypothesis
    pass
else:
    _hypothesis_settings.register_profile("default", max_examples=15, derandomize=True, database=None,
                                          deadline=None)
    _hypothesis_settings.register_profile("long", max_examples=300, deadline=None, database=None)
    _hypothesis_settings.load_profile("default")


#: The maps' tiny grid: 9 x 9 workspace points, 3 x 3 deviation points.
TINY_MAPS = MapOptions(points=9, deviation_points=3, prepass_points=61, height_points=60)


@pytest.fixture(scope="session")
def tiny_maps_results(tmp_path_factory):
    """results/ holding the D3S-800's maps on TINY_MAPS (``compute_maps``), made once for the session and read
    by tests/experiments/test_maps.py and the small study (a spawned worker costs ~1.5 s to start). Returns the
    folder, the MapsRun and the options. Read-only: a test that edits it works on a copy."""
    from study.delta.library import load
    from study.experiments.maps import compute_maps
    from study.paths import maps_dir

    options = TINY_MAPS
    results = tmp_path_factory.mktemp("maps") / "results"
    return results, compute_maps(load("d3s800"), "d3s800", maps_dir(results, "d3s800").root, options), options


# ---- the session's small study: every figure's input, its report, the figures it drew ----
#: Small but complete: two elevations (Figure 8), cycloidal lines and cycles with and without payload
#: (Figures 11 and 13), the torque pipelines including the two that take the kinematics from the closed form
#: (Figures 10-13), and 0.03 s paths (30 samples) so the sweep takes seconds.
SWEEP_CHOICES = ("loop-closure", "simplified", "simplified:position=integrate,solver=lu", "mujoco")
TORQUE_SMALL = ("loop-closure", "simplified", "lumped-mass", "lumped-mass:split=two-thirds",
                "mujoco:drive=arms,method=projected")
#: The paper path's formulation variants of Figure 3 and the paper's own combination (its claim row); not the
#: azimuth diagnostic (1.5 s of Gauss-Newton on the paper's path, drawn by Figure 2 only, like any variant).
PAPER_SMALL = ("loop-closure", "simplified", "simplified:orientation=euler313,solver=lstsq",
               "simplified:orientation=euler313,solver=linsolve", PAPER_LITERAL)
CYCLE_SMALL = ("loop-closure", "simplified", "lumped-mass", "lumped-mass:split=two-thirds",
               "mujoco:drive=arms,method=projected")
#: The animation in a frame every 100th sample of the 0.5 s cycle (6 frames, not 26: its frames are drawn alike;
#: no claim or table reads it, and only its own caption quotes its frame count).
ANIMATION_STRIDE = 100


def build_small_results(robot, results: Path, design: Path, maps: Path) -> Path:
    """Every input of every figure, small: sweep, paper path and cycle, maps (copied from the results folder
    ``maps``, on TINY_MAPS), dt convergence, a bench, the design study (copied from the results folder ``design``)
    and the forward study."""
    from study.experiments import convergence as convergence_step
    from study.experiments.bench import bench
    from study.experiments.bench_growth import sample_growth
    from study.experiments.cases import PipelineChoice, build_cases, line_paths
    from study.experiments.forward_study import write_forward_study
    from study.experiments.paper_path import write_paper_data
    from study.experiments.sweep import sweep
    from study.io import write_csv
    from study.paths import ResultsDir, maps_dir

    parse = PipelineChoice.parse
    cases = build_cases([parse(c) for c in SWEEP_CHOICES], line_paths([30.0, 45.0], [20.0, 45.0], duration=0.03))
    cases += build_cases([parse(c) for c in TORQUE_SMALL],
                         [*line_paths([30.0, 45.0], [45.0], law="cycloidal", distance=0.02, duration=0.03),
                          PathSpec(kind="cycle", law="cycloidal", duration=0.5, dt=0.01)],
                         ("",), (0.0, 2.0))
    sweep(cases, robot, results / "sweep", progress=False)
    write_paper_data(robot, results / "paper", choices=PAPER_SMALL, cycle_choices=CYCLE_SMALL)
    shutil.copytree(maps_dir(maps, "d3s800").root, maps_dir(results, "d3s800").root)  # the session's tiny maps
    table = convergence_step.convergence(robot, choices=("simplified:position=integrate,solver=lu",),
                                         dts=(5e-3, 2.5e-3))
    folder = ResultsDir(results).convergence
    folder.root.mkdir(parents=True, exist_ok=True)
    write_csv(table, folder.table)
    short = PathSpec(duration=0.01).trajectory(robot)
    timing = bench(robot, short, ["loop-closure", "simplified"], repeats=1, cold_compile=False)
    # Figure 19: the growth of two cheap pipelines
    timing["growth"] = {"samples": sample_growth(robot, ["loop-closure", "lumped-mass"], dts=(1e-3, 5e-4), rounds=1)}
    ResultsDir(results).bench.write_text(json.dumps(timing))
    # the design study (Figures 15 and 16) on one robot, one factor, one payload, three controller models, both
    # plants: the session's small design study (above), which test_design_study.py checks
    shutil.copytree(ResultsDir(design).design.root, ResultsDir(results).design.root)
    # the forward study on a 0.03 s line, two cheap engines, a short swing
    write_forward_study(robot, ResultsDir(results).forward.root,
                        path=PathSpec(kind="line", law="cycloidal", distance=0.01, duration=0.03),
                        steps={"loop-closure": (5e-4, 2.5e-4)}, swing_seconds=0.03,
                        choices=("loop-closure:mode=forward", "pinocchio:mode=forward"))
    return results


@pytest.fixture(scope="session")
def small_results(robot, tmp_path_factory, design_results, tiny_maps_results):
    """The session's small study: results/ holding every figure's inputs (``build_small_results``; the design
    study and the maps are the session's, above). Read-only: a test that edits it works on a copy."""
    return build_small_results(robot, tmp_path_factory.mktemp("study") / "results", design_results[0],
                               tiny_maps_results[0])


@pytest.fixture(scope="session")
def written_report(small_results, tmp_path_factory):
    """The report written from ``small_results`` (``write_report``, its figures drawn in this process), once,
    and what it drew: ``(folder, made, figures)``, ``made[name] = (figure module, what its ``make`` returned or
    {"missing": why})`` and ``figures[name]`` the matplotlib figure the module saved (closed for pyplot, kept
    with its canvas) for test_figures.py to measure. Read-only: a test that writes into a report
    folder works on a copy."""
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from study.report import figures as figure_modules
    from study.report.figures import anim_cycle
    from study.report.writer import write_report

    made, figures, current = {}, {}, [None]

    def keeping(name, module):
        make = module.make

        @functools.wraps(make)  # its signature too: the report reads Figure 5's default elevation from it
        def make_and_keep(results, out, **kw):
            current[0] = name
            try:
                made[name] = (module, make(results, out, **kw))
            except FileNotFoundError as exc:  # the report says it is not drawn; the figures' test fails on it
                made[name] = (module, {"missing": str(exc)})
                raise
            return made[name][1]
        return make_and_keep

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(anim_cycle, "STRIDE", ANIMATION_STRIDE)
        for name in figure_modules.FIGURES:  # each module's make, as the report calls it, keeps what it drew
            module = importlib.import_module(f"study.report.figures.{name}")
            patch.setattr(module, "make", keeping(name, module))
        close = plt.close

        def keep_and_close(fig=None):
            # pyplot forgets the figure (no open-figures warning in later tests); it is kept, on a canvas of the
            # report's own backend (Agg) for the boxes test_figures.py measures, since closing took pyplot's
            figures.setdefault(current[0], fig)
            close(fig)
            if isinstance(fig, Figure):
                FigureCanvasAgg(fig)
        patch.setattr(plt, "close", keep_and_close)
        folder = write_report(small_results, tmp_path_factory.mktemp("small-report") / "report").parent
    return folder, made, figures


@pytest.fixture(scope="session")
def study_report(written_report):
    """The folder of the session's report (``written_report``)."""
    return written_report[0]


# ---- parallel runs (pytest-xdist, `make test`: -n 2 --dist loadgroup) ----
#: Test files whose tests must run in one worker, so that a fixture they share is built once: files sharing a
#: session fixture are one group (its name), a file with an expensive module fixture is a group of its own
#: (its path). Every other test is handed to whichever worker is free, one by one. Without xdist (one file
#: run by hand, `make property`) the marks do nothing.
XDIST_GROUPS = {
    # the small design study and the tiny maps (above), and the session's small study that copies both, its
    # report and the figures that report drew (above)
    "tests/experiments/test_design_study.py": "small-study",
    "tests/experiments/test_maps.py": "small-study",
    "tests/report/test_figures.py": "small-study",
    "tests/report/test_report.py": "small-study",
    "tests/report/test_html.py": "small-study",
}
#: Files whose module fixtures take a quarter of a second or more (measured: forward study 2.5 s, design jobs and
#: store 0.6 s, control 0.3 s; the contract's comparisons, each pipeline on each path once for the file's two
#: tests, 4.4 s for Exudyn's cycle alone); each would be computed once per worker that runs one of the file's tests.
XDIST_OWN_GROUP = ("tests/experiments/test_forward_study.py", "tests/experiments/test_design_jobs.py",
                   "tests/experiments/test_store.py", "tests/experiments/test_control.py", "tests/test_contract.py")


#: In a worker, the longest units first (measured, seconds of one quiet worker): xdist hands units out in the
#: order collected, and the small study's group (~30 s) or the notebook (~5 s) collected last kept one worker
#: busy while the other had finished. Every other test keeps its place.
XDIST_FIRST = ("small-study", "tests/test_examples.py",
               "tests/experiments/test_sweep_signals.py", "tests/pipelines/test_toy_pipeline.py")


def pytest_collection_modifyitems(config, items):
    for item in items:
        path = item.nodeid.split("::", 1)[0]
        group = XDIST_GROUPS.get(path) or (path if path in XDIST_OWN_GROUP else None)
        if group:
            item.add_marker(pytest.mark.xdist_group(group))
    if hasattr(config, "workerinput"):  # an xdist worker: every worker sorts alike (the collections must agree)
        def rank(item):
            path = item.nodeid.split("::", 1)[0]
            key = XDIST_GROUPS.get(path, path)
            return XDIST_FIRST.index(key) if key in XDIST_FIRST else len(XDIST_FIRST)
        items.sort(key=rank)  # stable: the order within a file and among the rest is kept
