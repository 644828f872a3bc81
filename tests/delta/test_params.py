"""The robot file: Table 2 in SI units, validated once with clear errors."""

import dataclasses
import math
import os
import re

import numpy as np
import pytest

from study.errors import ParameterError
from study.delta.robot import LENGTH_KEYS, LENGTH_MAX, ROBOT_FILE_MAX_BYTES, load_robot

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


def test_home_pose_matches_check_value(robot):
    # The study's check value P_home = (0, 0, -0.845243) m; it follows from Lf^2 = (R + L - r cos delta)^2 + z^2.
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


# ---- a robot file is read only if it is a small regular UTF-8 file of TOML numbers ----

def _run_cli_limited(*args):
    """``python -m study ARGS`` in a child with 2 GiB of address space and a time limit, so that an input
    that made the old reader block (a FIFO) or grow without end (/dev/zero) fails the test instead of
    hanging it or eating the machine's memory."""
    import resource
    import subprocess
    import sys

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (1 << 31, 1 << 31))

    env = {"PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1"}  # one BLAS thread fits the limit
    return subprocess.run([sys.executable, "-m", "study", *args], capture_output=True, text=True, timeout=60,
                          preexec_fn=limit, env=env)


@pytest.mark.parametrize("special, kind", [("fifo", "FIFO"), ("/dev/zero", "character device")])
def test_robot_file_must_be_a_regular_file(tmp_path, special, kind):
    if special == "fifo":
        special = tmp_path / "robot.toml"
        os.mkfifo(special)  # no writer: a blocking open would wait forever
    proc = _run_cli_limited("describe", "--pipeline", "loop-closure", "--robot", str(special))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and f"is not a regular file (it is a {kind})" in proc.stderr


def test_robot_file_that_is_a_folder_is_refused(tmp_path):
    with pytest.raises(ParameterError, match="is not a regular file \\(it is a directory\\)"):
        load_robot(tmp_path)


def test_robot_file_over_the_size_limit_is_refused(tmp_path):
    path = write(tmp_path)
    with open(path, "a") as fh:  # valid TOML (a comment) that is only too long
        fh.write("#" + "x" * ROBOT_FILE_MAX_BYTES + "\n")
    with pytest.raises(ParameterError, match=f"larger than {ROBOT_FILE_MAX_BYTES} bytes"):
        load_robot(path)


def test_robot_file_that_is_not_utf8_is_one_error(tmp_path):
    path = write(tmp_path)
    path.write_bytes(path.read_bytes().replace(b'name = "test"', b'name = "t\xffst"'))
    with pytest.raises(ParameterError, match="not UTF-8 text"):
        load_robot(path)


def write_lf(tmp_path, entry):
    """The test robot file with its forearm line replaced by ``Lf = <entry>``."""
    path = write(tmp_path)
    path.write_text(re.sub(r"^Lf +=.*$", lambda _: f"Lf = {entry}", path.read_text(), flags=re.M))
    return path


@pytest.mark.parametrize("entry, match", [
    ('{ value = true, unit = "m" }', "Lf value must be a number (not a bool), got True"),  # ran as 1 m
    ('{ value = "0.96", unit = "m" }', "Lf value must be a number (not a str), got '0.96'"),
    ('{ value = 0.96, unit = ["m"] }', "Lf has unit ['m']; expected one of"),  # was a TypeError, rc 3
    ('{ value = 0.96, unit = { name = "m" } }', "Lf has unit {'name': 'm'}"),
    ('{ value = 0.96, unit = 1 }', "Lf has unit 1"),
    ('{ value = nan, unit = "m" }', "Lf value must be finite"),
    ('{ value = inf, unit = "m" }', "Lf value must be finite"),
    ('{ value = [0.96], unit = "m" }', "lengths.Lf must be one number"),
])
def test_forearm_entry_must_be_a_number_with_a_unit_string(tmp_path, entry, match):
    with pytest.raises(ParameterError, match=re.escape(match)):
        load_robot(write_lf(tmp_path, entry))


@pytest.mark.parametrize("scale, unit", [(1e308, "m"), (1e-6, "m"), (1e6, "mm")])
def test_lengths_outside_the_sane_range_are_refused(tmp_path, scale, unit):
    # Every length scaled alike keeps the shape valid (the geometry checks hold at any scale), so only the
    # range bound [LENGTH_MIN, LENGTH_MAX] can refuse it. At 1e308 m the old code overflowed internally.
    path = tmp_path / "robot.toml"
    text = write(tmp_path).read_text()
    for key, value in (("R", 0.125), ("r", 0.062), ("L", 0.370), ("Lf", 0.960), ("Lr", 0.095), ("d1", 0.045),
                       ("d2", 0.915)):
        text = re.sub(rf'^{key} +=.*$', f'{key} = {{ value = {value * scale!r}, unit = "{unit}" }}', text,
                      flags=re.M)
    path.write_text(text)
    with pytest.raises(ParameterError, match=r"outside the accepted range \[0.0001, 100\] m"):
        load_robot(path)


def test_range_bounds_are_inclusive_and_scale_free(tmp_path):
    # The same robot at 100 m (the upper bound on its longest length, Lf) is accepted: its home depth is
    # Table 2's scaled, since z_home is homogeneous of degree one in the lengths (z = -sqrt(Lf^2 - h^2)).
    scale = LENGTH_MAX / 0.960
    robot = load_robot()
    big = dataclasses.replace(robot, **{k: getattr(robot, k) * scale for k in LENGTH_KEYS})
    assert big.Lf == pytest.approx(LENGTH_MAX, rel=1e-15)
    assert big.home[2] == pytest.approx(robot.home[2] * scale, rel=1e-12)  # a few ulps of sqrt and products
    with pytest.raises(ParameterError, match="outside the accepted range"):
        dataclasses.replace(robot, Lf=LENGTH_MAX * (1 + 1e-12))
    with pytest.raises(ParameterError, match="positive length"):
        dataclasses.replace(robot, Lf=True)


def test_chain_angles_given_in_rad_but_meant_in_deg_are_refused(tmp_path):
    path = write(tmp_path)
    path.write_text(path.read_text().replace('unit = "deg"', 'unit = "rad"'))
    with pytest.raises(ParameterError, match="beyond two turns"):
        load_robot(path)


def test_robot_name_must_be_a_string_and_nesting_is_bounded(tmp_path):
    path = write(tmp_path)
    path.write_text(path.read_text().replace('name = "test"', "name = { first = 1 }"))
    with pytest.raises(ParameterError, match="robot.name must be a string"):
        load_robot(path)
    path.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")  # tomllib recurses per bracket
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_robot(path)


@pytest.mark.parametrize("entry", ['{ value = true, unit = "m" }', '{ value = 0.96, unit = ["m"] }',
                                   '{ value = 0.96e308, unit = "m" }'])
def test_cli_bad_robot_entry_is_exit_2_and_one_line(tmp_path, capsys, entry):
    from study.cli import main

    path = write_lf(tmp_path, entry)
    assert main(["describe", "--pipeline", "loop-closure", "--robot", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {path}: ") and "Lf" in err
