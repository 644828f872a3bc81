"""The closed loop (study.experiments.control): its per-state models against independent evaluations, the
loop itself with the exact model on the exact plant, the effect of model errors, the statuses, and the
command line's one-line errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from study.cli import main
from study.delta.dynamics import reference_torques
from study.delta.kinematics import arm_accelerations
from study.delta.kinematics import arm_rates, inverse_kinematics
from study.delta.library import load
from study.delta.trajectory import PathSpec
from study.experiments import control
from study.pipelines import run_pipeline


@pytest.fixture(scope="module")
def robot():
    return load("d3s800")


@pytest.fixture(scope="module")
def cycle(robot):
    return PathSpec(kind="cycle", law="cycloidal", duration=0.5).trajectory(robot)


@pytest.fixture(scope="module")
def exact_on_cycle(robot, cycle):
    return control.simulate(robot, cycle, "reference", "computed-torque")


@pytest.fixture(scope="module")
def line(robot):
    """A short aggressive path (0.1 m in 0.1 s, cycloidal: 63 m/s^2 peak) for the comparisons: a fifth of
    the cycle's cost."""
    return PathSpec(kind="line", law="cycloidal", distance=0.1, duration=0.1).trajectory(robot)


@pytest.fixture(scope="module")
def exact_on_line(robot, line):
    return control.simulate(robot, line, "reference", "computed-torque")


def _states(robot, trajectory, every=25):
    """theta, omega, alpha, P, V, A at every 25th sample of a path, in closed form."""
    P, V, A = (x[::every] for x in (trajectory.position, trajectory.velocity, trajectory.acceleration))
    theta = inverse_kinematics(robot, P)
    omega = arm_rates(robot, P, theta, V)
    return theta, omega, arm_accelerations(robot, P, theta, omega, V, A), P, V, A


def test_platform_motion_inverts_the_closed_form_kinematics(robot, cycle):
    # P, V, A from the arm state must give back the arm state through the independent closed forms of
    # kinematics (inverse kinematics, rates, accelerations): roundoff, ~1e-13 relative to the path's scale
    for theta, omega, alpha, P, V, A in zip(*_states(robot, cycle)):
        P2, V2, A2 = control.platform_motion(robot, theta, omega, alpha)
        assert np.max(np.abs(P2 - P)) < 1e-12
        assert np.max(np.abs(V2 - V)) < 1e-11
        assert np.max(np.abs(A2 - A)) < 1e-9 * max(1.0, np.max(np.abs(A)))


@pytest.mark.parametrize("rods", ["lumped", "ignored"])
def test_simplified_per_state_torque_matches_the_closed_form(robot, cycle, rods):
    # The simplified model's own multibody inverse dynamics (66 coordinates, driving multipliers) at one
    # state against the reference's virtual power in three angles: the same mass model (rods lumped = the
    # reference with rods, rods ignored = without), two formulations. Tolerance 1e-9 of the peak torque:
    # the 66 x 66 solve carries cond(C_qd) ~ 1e3 times roundoff.
    model = control.controller_model("simplified", {"rod_mass": rods}, robot, cycle.position[0])
    theta, omega, alpha, P, V, A = _states(robot, cycle)
    expected = reference_torques(robot, P, V, A, theta, omega, alpha, rods=rods == "lumped").tau
    got = np.array([model.torque(*s) for s in zip(theta, omega, alpha)])
    assert np.max(np.abs(got - expected)) < 1e-9 * np.max(np.abs(expected))
    assert model.worst_gap < 1e-12  # the closed-form pose satisfies every row of C (m, rad)


@pytest.mark.parametrize("split", ["half", "two-thirds"])
def test_lumped_per_state_torque_is_the_pipeline(robot, cycle, split):
    # The per-state evaluation must be the lumped-mass pipeline's own result on the same samples (the same
    # formula; roundoff of the forward kinematics, 1e-12 of the peak)
    trajectory = cycle.head(200)
    expected = run_pipeline("lumped-mass", robot, trajectory, {"split": split}).tau[::25]
    model = control.controller_model("lumped-mass", {"split": split}, robot, cycle.position[0])
    theta, omega, alpha, *_ = _states(robot, trajectory)
    got = np.array([model.torque(*s) for s in zip(theta, omega, alpha)])
    assert np.max(np.abs(got - expected)) < 1e-12 * np.max(np.abs(expected)) + 1e-12


def test_exact_loop_tracks_the_paper_line_below_a_micrometre(robot):
    # Exact model, exact plant, masses right: the error is the zero-order hold's alone. On the paper's
    # constant-speed line (0.8 m/s, gentle arm jerk) it is 3.6e-8 m measured; anything above 1e-6 m would be
    # a mismatch between the controller's model and the plant, i.e. a bug of the loop.
    result = control.simulate(robot, PathSpec().trajectory(robot), "reference", "computed-torque")
    assert result.status == "ok", result.message
    assert result.summary()["max_position_error"] < 1e-6


def test_exact_loop_error_is_the_hold_second_order(robot, line):
    # On an aggressive path the exact loop's error is the hold's: with the desired motion taken at the
    # middle of each hold its error is O(T^2) (module docstring), so doubling the rate divides it by 4
    # (measured 4.0 on the 0.5 s cycle); timing it at the start leaves an O(T) lag (ratio 2). A model or
    # plant mismatch would leave a floor that does not shrink with T (ratio near 1). Bounds 3..5 and 1.6..2.4.
    def error(rate, hold):
        options = control.ControlOptions(rate=rate, hold=hold, plant_step=0.25 / rate)
        return control.simulate(robot, line, "reference", options=options).summary()["max_position_error"]
    assert 3.0 < error(1000, "midpoint") / error(2000, "midpoint") < 5.0
    assert 1.6 < error(1000, "start") / error(2000, "start") < 2.4


def test_exact_loop_on_the_cycle(exact_on_cycle):
    # 0.5 s cycle (7.7 g peak): the hold's O(T^2) error, 3.8e-5 m measured at 1 kHz; bounded at 1e-4 m (a
    # mismatch of the model's masses by 20 % gives 3e-4 m, below); the plant's own error estimate stays at
    # roundoff level, far below its 1e-9 rad promise
    assert exact_on_cycle.status == "ok", exact_on_cycle.message
    assert exact_on_cycle.summary()["max_position_error"] < 1e-4
    assert exact_on_cycle.plant_error < 1e-10
    assert np.all(np.isfinite(exact_on_cycle.segment_end_errors()))
    assert len(exact_on_cycle.segment_end_errors()) == 6


def test_model_error_and_pd_only_are_worse(robot, line, exact_on_line):
    exact = exact_on_line.summary()["max_position_error"]
    wrong = control.simulate(robot, line, "reference", model_error={"forearm_mass": 0.2})
    pd_only = control.simulate(robot, line, "none")
    # measured on the line: 0.26 mm with the forearms 20 % heavy in the model against 0.023 mm (11 x), 3.1
    # mm with PD only (12 x again); on the 0.5 s cycle 0.30 against 0.038 mm, and 5.2 mm
    assert wrong.summary()["max_position_error"] > 3.0 * exact
    assert pd_only.summary()["max_position_error"] > 3.0 * wrong.summary()["max_position_error"]


def test_feedforward_with_the_exact_model_tracks(robot, line, exact_on_line):
    # Feed-forward of the exact torques along the path plus PD: as close as computed torque (measured
    # 0.022 against 0.023 mm on the line, 0.037 against 0.038 mm on the cycle): within 20 % of it
    result = control.simulate(robot, line, "reference", "feedforward")
    assert result.status == "ok"
    exact = exact_on_line.summary()["max_position_error"]
    assert result.summary()["max_position_error"] < 1.2 * exact


def test_frame_has_one_row_per_time_and_chain(exact_on_cycle):
    frame = exact_on_cycle.to_frame()
    assert len(frame) == 3 * len(exact_on_cycle.t)
    for column in ("t", "chain", "theta", "theta_d", "omega", "tau", "x", "x_d", "position_error"):
        assert column in frame
    assert frame["tick"].sum() == 3 * 501  # 500 ticks and the end


def test_statuses(robot, line, exact_on_line):
    # 400 Hz at 1 kHz: Kd T = 5 > 2, the sampled PD is unstable (a discrete double integrator needs Kd T < 2)
    unstable = control.simulate(robot, line, "reference", options=control.ControlOptions(bandwidth=400.0))
    assert unstable.status == "unstable" and "diverged" in unstable.message
    limit = 0.9 * float(np.max(np.abs(exact_on_line.tau)))
    saturated = control.simulate(robot, line, "reference", options=control.ControlOptions(torque_limit=limit))
    assert saturated.status == "saturated" and "clipped" in saturated.message
    assert np.max(np.abs(saturated.tau)) <= limit
    coarse = control.ControlOptions(plant_step=5e-4, plant_tolerance=1e-15)
    assert control.simulate(robot, line, "reference", options=coarse).status == "plant-inaccurate"


def test_model_error_parsing(robot):
    assert control.parse_model_error(["forearm_mass=+20%", "rod_mass=-0.5"]) == {"forearm_mass": 0.2, "rod_mass": -0.5}
    changed = control.with_model_error(robot, {"forearm_mass": 0.2})
    assert math.isclose(changed.inertia.forearm_mass, 1.2 * robot.inertia.forearm_mass)
    assert changed.inertia.platform_mass == robot.inertia.platform_mass
    assert control.parse_model("simplified:rod_mass=ignored") == ("simplified", {"rod_mass": "ignored"})
    assert control.parse_model("lumped-mass") == ("lumped-mass", {"split": "half"})


@pytest.mark.parametrize("flags", [
    ["--bandwidth", "0"], ["--bandwidth", "-5"], ["--bandwidth", "nan"], ["--damping", "inf"], ["--damping", "0"],
    ["--rate", "-1"], ["--model", "magic"], ["--model", "simplified:rod_mass=maybe"], ["--plant", "mujoco-x"],
    ["--law", "bang-bang"], ["--model-error", "forearm_mass=abc"], ["--model-error", "gravity=+10%"],
    ["--model-error", "forearm_mass=-100%"],
])
def test_bad_input_is_one_line_and_no_file(tmp_path, capsys, flags):
    out = tmp_path / "loop.csv"
    code = main(["control", "--path", "cycle", "--duration", "0.5", *flags, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("error: ") and "\n" not in err
    assert not out.exists() and not (tmp_path / "loop.json").exists()


def test_pinocchio_plant_agrees_with_the_reference_plant(robot, line):
    # Two formulations of the same mass model as plants (minimal coordinates in closed form; Pinocchio's
    # tree closed by six ball joints): the same controller must track alike. Each plant promises its arm
    # angles to 1e-9 rad or better against tracking errors of ~1e-4 rad here, so the two tracking errors
    # agree to 1e-4 relative at least (measured 1.7e-11 on the 0.5 s cycle)
    runs = [control.simulate(robot, line, "simplified:rod_mass=ignored", plant=plant) for plant in control.PLANTS]
    assert all(r.status == "ok" for r in runs), [r.message for r in runs]
    errors = [r.summary()["max_position_error"] for r in runs]
    assert abs(errors[1] / errors[0] - 1.0) < 1e-4
    assert runs[1].plant_gap < 1e-10


def test_cli_writes_the_tracking_table(tmp_path, capsys):
    out = tmp_path / "loop.csv"
    code = main(["control", "--path", "line", "--motion-law", "cycloidal", "--distance", "0.1", "--duration", "0.1",
                 "--model", "lumped-mass:split=two-thirds", "--model-error", "forearm_mass=+20%", "--payload", "0.5",
                 "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0 and "platform: max |P - P_d|" in printed and "chain" in printed
    import pandas as pd
    frame = pd.read_csv(out)
    assert {"t", "chain", "theta", "theta_d", "tau", "x", "x_d"} <= set(frame.columns)
    assert (tmp_path / "loop.json").exists()


def test_tracking_under_model_error(robot, line, exact_on_line):
    frame = control.tracking_under_model_error(robot, line, models=("reference",), masses=("forearm_mass",),
                                               payload=0.5)
    assert frame["mass"].tolist() == ["none", "forearm_mass", "forearm_mass", "payload"]
    assert frame["change"].tolist() == [0.0, 0.2, -0.2, 0.5]
    assert (frame["status"] == "ok").all()
    # the masses right: the same run as the fixture's, to the last bit (deterministic)
    assert frame["max_position_error"].iloc[0] == exact_on_line.summary()["max_position_error"]
    # forearms off by 20 % either way, or an unknown 0.5 kg: several times the hold's own error
    assert (frame["max_position_error"].iloc[1:] > 3.0 * frame["max_position_error"].iloc[0]).all()
