"""The robot file: Table 2 in SI units, validated once with clear errors."""

import dataclasses
import math

import numpy as np
import pytest

from study.errors import ParameterError
from study.params import load_robot

TOML = """
[robot]
name = "test"
[lengths]
R  = {{ value = {R}, unit = "{unit}" }}
r  = {{ value = 0.062, unit = "m" }}
L  = {{ value = 0.370, unit = "m" }}
Lf = {{ value = 0.960, unit = "m" }}
Lr = {{ value = 0.095, unit = "m" }}
d1 = {{ value = 0.045, unit = "m" }}
d2 = {{ value = 0.915, unit = "m" }}
[chains]
alpha = {{ value = [30.0, 150.0, 270.0], unit = "deg" }}
"""


def write(tmp_path, **kw):
    fields = {"R": 0.125, "unit": "m"} | kw
    path = tmp_path / "robot.toml"
    path.write_text(TOML.format(**fields))
    return path


def test_table2_values_in_si(robot):
    assert (robot.R, robot.r, robot.L, robot.Lf, robot.Lr, robot.d1, robot.d2) == (
        0.125, 0.062, 0.370, 0.960, 0.095, 0.045, 0.915)
    assert np.allclose(np.degrees(robot.alpha), [30, 150, 270])


def test_home_pose_matches_issue_value(robot):
    # Issue 2 states P_home = (0, 0, -0.845243) m; it follows from Lf^2 = (R + L - r cos delta)^2 + z^2.
    assert robot.home == pytest.approx([0.0, 0.0, -0.845243], abs=5e-7)


def test_lower_joints_on_platform_circle_and_rod_apart(robot):
    c = robot.lower_joint_offsets()
    assert np.allclose(np.linalg.norm(c, axis=-1), robot.r, atol=1e-15)
    assert np.allclose(np.linalg.norm(c[:, 0] - c[:, 1], axis=-1), robot.Lr, atol=1e-15)
    b = robot.upper_joints(np.zeros(3))
    assert np.allclose(np.linalg.norm(b[:, 0] - b[:, 1], axis=-1), robot.Lr, atol=1e-15)
    # every forearm has length Lf at home
    assert np.allclose(np.linalg.norm(b - robot.lower_joints(robot.home), axis=-1), robot.Lf, atol=1e-12)


def test_millimetres_are_converted(tmp_path):
    assert load_robot(write(tmp_path, R=125, unit="mm")).R == pytest.approx(0.125)


@pytest.mark.parametrize("kw, match", [
    ({"R": -0.1}, "positive length"),
    ({"R": 0.125, "unit": "inch"}, "unit 'inch'"),
    ({"R": 5.0}, "cannot reach home"),
])
def test_bad_parameters_are_refused(tmp_path, kw, match):
    with pytest.raises(ParameterError, match=match):
        load_robot(write(tmp_path, **kw))


def test_missing_key_and_file(tmp_path):
    path = write(tmp_path)
    path.write_text(path.read_text().replace('d2 = { value = 0.915, unit = "m" }', ""))
    with pytest.raises(ParameterError, match="missing key 'd2'"):
        load_robot(path)
    with pytest.raises(ParameterError, match="not found"):
        load_robot(tmp_path / "nope.toml")


def test_robot_is_frozen(robot):
    with pytest.raises(dataclasses.FrozenInstanceError):
        robot.L = 1.0
    assert math.isclose(math.sin(robot.delta), robot.Lr / 2 / robot.r)
