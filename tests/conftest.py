import pytest

from study.params import load_robot
from study.trajectory import straight_line


@pytest.fixture(scope="session")
def robot():
    return load_robot()


@pytest.fixture(scope="session")
def paper_path(robot):
    return straight_line(robot)
