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

    options = MapOptions(points=9, deviation_points=3, prepass_points=61, height_points=60)
    results = tmp_path_factory.mktemp("maps") / "results"
    return results, compute_maps(load("d3s800"), "d3s800", results, options), options
