import pytest

from study.delta.robot import load_robot
from study.delta.trajectory import straight_line


@pytest.fixture(scope="session")
def robot():
    return load_robot()


@pytest.fixture(scope="session")
def paper_path(robot):
    return straight_line(robot)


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
