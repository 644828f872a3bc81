import pytest

from study.delta.robot import load_robot
from study.delta.trajectory import straight_line


@pytest.fixture(scope="session")
def robot():
    return load_robot()


@pytest.fixture(scope="session")
def paper_path(robot):
    return straight_line(robot)


#: The controller models of the small design study: the exact model, the simplified model without its rods'
#: mass, and PD only.
DESIGN_TRACKED = ("reference", "simplified:rod_mass=ignored", "none")


@pytest.fixture(scope="session")
def design_results(tmp_path_factory):
    """results/ holding one small design study (``write_design``), made once for the session and read by
    tests/experiments/test_design_study.py and the figures' small results (tests/report/test_figures.py): one
    robot, one mass factor, one payload, three controller models, both plants (Pinocchio with the masses off
    only, the study's own cut), on the paper's path. Read-only: a test that edits it works on a copy."""
    from study.delta.trajectory import PathSpec
    from study.experiments.design_study import DesignOptions, write_design
    from study.paths import ResultsDir

    results = tmp_path_factory.mktemp("design") / "results"
    options = DesignOptions(robots=("d3s800",), factors=(2.0,), payload_fractions=(1.0,),
                            sensitivity_tracking={"d3s800": ("lumped-mass:split=half",)},
                            tracking_models=DESIGN_TRACKED, path=PathSpec())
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


@pytest.fixture(scope="session")
def tiny_maps_results(tmp_path_factory):
    """results/ holding the D3S-800's maps on a tiny grid (``compute_maps``: 9 x 9 workspace points, 3 x 3
    deviation points), made once for the session and read by tests/experiments/test_maps.py and the figures'
    small results (a spawned worker costs ~1.5 s to start). Returns the folder, the MapsRun and the options.
    Read-only: a test that edits it works on a copy."""
    from study.delta.library import load
    from study.experiments.maps import MapOptions, compute_maps
    from study.paths import maps_dir

    options = MapOptions(points=9, deviation_points=3, prepass_points=61, height_points=60)
    results = tmp_path_factory.mktemp("maps") / "results"
    return results, compute_maps(load("d3s800"), "d3s800", maps_dir(results, "d3s800").root, options), options


# ---- parallel runs (pytest-xdist, `make test`: -n 2 --dist loadgroup) ----
#: Test files whose tests must run in one worker, so that a fixture they share is built once: files sharing a
#: session fixture are one group (its name), a file with an expensive module fixture is a group of its own
#: (its path). Every other test is handed to whichever worker is free, one by one. Without xdist (one file
#: run by hand, `make property`) the marks do nothing.
XDIST_GROUPS = {
    # the small design study and the tiny maps (above), and the figures' small results that copy both
    "tests/experiments/test_design_study.py": "design-maps-figures",
    "tests/experiments/test_maps.py": "design-maps-figures",
    "tests/report/test_figures.py": "design-maps-figures",
    # the small study and its report (tests/report/conftest.py)
    "tests/report/test_report.py": "small-report",
    "tests/report/test_html.py": "small-report",
}
#: Files whose module fixtures take a quarter of a second or more (measured: forward study 2.5 s, design jobs and
#: store 0.6 s, control 0.3 s; the contract's comparisons, each pipeline on each path once for the file's two
#: tests, 4.4 s for Exudyn's cycle alone); each would be computed once per worker that runs one of the file's tests.
XDIST_OWN_GROUP = ("tests/experiments/test_forward_study.py", "tests/experiments/test_design_jobs.py",
                   "tests/experiments/test_store.py", "tests/experiments/test_control.py", "tests/test_contract.py")


#: In a worker, the longest units first (measured, seconds of one quiet worker): xdist hands units out in the
#: order collected, and the figures' group (~35 s) or the notebook (~5 s) collected last kept one worker busy
#: while the other had finished. Every other test keeps its place.
XDIST_FIRST = ("design-maps-figures", "small-report", "tests/test_examples.py",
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
