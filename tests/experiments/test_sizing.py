"""Motor sizing (study.experiments.sizing) and the robot file's optional [motors] section."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from study.cli import main
from study.delta.library import load
from study.delta.robot import Motors, Robot, load_robot
from study.delta.trajectory import PathSpec
from study.errors import ParameterError
from study.experiments import sizing
from study.paths import MODELS

MOTORS_TOML = """
[motors]
source = "test motors"
peak_torque = {{ value = {peak}, unit = "N m", note = "largest torque at the arm" }}
rms_torque = {{ value = {rms}, unit = "N m", note = "rated continuous torque at the arm" }}
top_speed = {{ value = {speed}, unit = "{speed_unit}", note = "largest arm speed" }}
"""


def _robot_file(tmp_path, peak=60.0, rms=30.0, speed=300.0, speed_unit="deg/s", drop_unit=False):
    text = (MODELS / "d3s800.toml").read_text() + MOTORS_TOML.format(peak=peak, rms=rms, speed=speed,
                                                                      speed_unit=speed_unit)
    if drop_unit:
        text = text.replace('unit = "N m", note = "largest torque at the arm"', 'note = "largest torque at the arm"')
    path = tmp_path / "with_motors.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def robot():
    return load("d3s800")


def test_chain_figures_by_hand():
    # two samples: peaks with their sign, RMS over the samples, speed and power by hand
    tau = np.array([[1.0, -3.0, 2.0], [-4.0, 1.0, 0.0]])
    omega = np.array([[2.0, 1.0, -1.0], [0.5, -2.0, 3.0]])
    figures = sizing.chain_figures(tau, omega)
    assert figures["peak_tau"].tolist() == [-4.0, -3.0, 2.0]
    assert np.allclose(figures["rms_tau"], [math.sqrt(17 / 2), math.sqrt(10 / 2), math.sqrt(4 / 2)], rtol=1e-15)
    assert figures["peak_speed"].tolist() == [2.0, 2.0, 3.0]
    assert figures["peak_power"].tolist() == [2.0, 3.0, 2.0]


def test_demands_signs_on_a_short_line(robot):
    line = PathSpec(kind="line", law="cycloidal", distance=0.1, duration=0.1).trajectory(robot)
    frame = sizing.demands(robot, line).set_index(["model", "chain"])
    # the simplified model with the rods lumped is the reference's mass model in another formulation:
    # every figure within 1e-9 (its torques' stated accuracy is 1e-6 of peak; measured 1e-12)
    exact = frame.loc["simplified:rod_mass=lumped"]
    for key in sizing.FIGURES:
        assert np.max(np.abs(exact[f"{key}_error"])) < 1e-9
    # kinematics are exact in every model: the peak speed has no error
    assert np.max(np.abs(frame["peak_speed_error"])) < 1e-12
    # leaving the rods' mass out can only lower the torque the arms need against the same motion (a mass
    # lost on every point of the path): peak and RMS under-estimated, by less than the rods' share of the
    # moving mass (6 x 0.02 kg of about 2.8 kg: 4.3 %, bound 10 %)
    ignored = frame.loc["simplified:rod_mass=ignored"]
    assert np.all(ignored["rms_tau_error"] < 0) and np.all(ignored["rms_tau_error"] > -0.10)


def test_fastest_cycle_matches_the_time_scaling(robot):
    # Without gravity every torque of a time-scaled path scales exactly as 1/T^2 and every speed as 1/T
    # (the same poses, omega ~ 1/T, alpha ~ 1/T^2; the same number of samples), so the fastest cycle under
    # each limit alone has a closed form: T0 sqrt(peak0 / peak_limit), T0 sqrt(rms0 / rms_limit),
    # T0 speed0 / top_speed. The bisection must find the largest of the three within its rtol (1e-4).
    weightless = replace(robot, inertia=replace(robot.inertia, gravity=0.0))
    path = PathSpec(kind="line", law="cycloidal", distance=0.1, duration=0.1)
    figures = sizing.demands(weightless, path.trajectory(weightless), models=sizing.MODELS[:1])
    peak0, rms0, speed0 = (float(np.max(np.abs(figures[k]))) for k in ("peak_tau", "rms_tau", "peak_speed"))
    T0 = path.duration
    for targets in ((0.13, 0.08, 0.05), (0.05, 0.12, 0.07), (0.09, 0.05, 0.14)):
        motors = Motors(peak_torque=peak0 * (T0 / targets[0]) ** 2, rms_torque=min(rms0 * (T0 / targets[1]) ** 2,
                        peak0 * (T0 / targets[0]) ** 2), top_speed=speed0 * T0 / targets[2])
        expected = max(T0 * math.sqrt(peak0 / motors.peak_torque), T0 * math.sqrt(rms0 / motors.rms_torque),
                       T0 * speed0 / motors.top_speed)
        found = sizing.fastest_cycle(replace(weightless, motors=motors), path)
        assert abs(found - expected) <= 2e-4 * expected, (targets, found, expected)


def test_motors_section(tmp_path):
    robot = load_robot(_robot_file(tmp_path, speed=300.0, speed_unit="deg/s"))
    assert robot.motors.peak_torque == 60.0 and robot.motors.rms_torque == 30.0
    assert math.isclose(robot.motors.top_speed, math.radians(300.0), rel_tol=1e-15)
    assert Robot.from_dict(robot.to_dict()) == robot
    assert "motors" not in load("d3s800").to_dict()  # robots without motors keep their manifests


def test_motors_entry_without_unit(tmp_path):
    with pytest.raises(ParameterError, match="peak_torque"):
        load_robot(_robot_file(tmp_path, drop_unit=True))
    with pytest.raises(ParameterError, match="rms_torque"):
        load_robot(_robot_file(tmp_path, peak=10.0, rms=20.0))


def test_size_cli_a_cycle_the_motors_cannot_hold(tmp_path, capsys):
    # 0.5 N m is below the arms' gravity torque alone (about 6 N m at home): no cycle time helps
    robot_file = _robot_file(tmp_path, peak=0.5, rms=0.4)
    out = tmp_path / "size.csv"
    code = main(["size", "--robot", str(robot_file), "--path", "line", "--law", "cycloidal", "--duration", "0.1",
                 "--distance", "0.1", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("error: ") and "cannot hold" in err and "\n" not in err
    assert not out.exists()


def test_size_cli_without_unit(tmp_path, capsys):
    code = main(["size", "--robot", str(_robot_file(tmp_path, drop_unit=True)), "--out", str(tmp_path / "s.csv")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "peak_torque" in err and "\n" not in err
    assert not (tmp_path / "s.csv").exists()


def test_mass_sensitivity_on_a_robot_without_rods():
    # The RL5-1450 has no connecting rods (rod_mass 0): leaving them out changes nothing, so every figure
    # of simplified:rod_mass=ignored equals the reference's (1e-9: the simplified model's torques to roundoff)
    # at every mass of the sweep; its rod_mass is not varied (zero); the payload rows carry the kg.
    options = sizing.SensitivityOptions(robots=("rl5_1450",), factors=(2.0,), payload_fractions=(1.0,),
                                        path=PathSpec(kind="line", law="cycloidal", distance=0.1, duration=0.1),
                                        tracking=("simplified:rod_mass=ignored",))
    frame = sizing.mass_sensitivity(options)
    assert set(frame["varied"]) == {"nominal", "arm_mass", "arm_inertia", "forearm_mass", "platform_mass", "payload"}
    assert frame.loc[frame["varied"] == "payload", "value"].unique().tolist() == [sizing.RATED_PAYLOAD["rl5_1450"]]
    ignored = frame[frame["model"] == "simplified:rod_mass=ignored"]
    assert np.max(np.abs(ignored[["peak_tau_error", "rms_tau_error"]].to_numpy())) < 1e-9
    assert np.all(np.isfinite(ignored["max_tracking_error"])) and np.all(ignored["max_tracking_error"] > 0)
    assert frame.loc[frame["model"] == "reference", "max_tracking_error"].isna().all()  # not tracked
    ranges = sizing.sensitivity_ranges(frame)
    assert len(ranges) == len(sizing.MODELS)
