"""Pipeline ``exudyn``, actuator torques: the typical model with the study's mass model against
the closed-form reference torques (``study.delta.dynamics.reference_torques``, an independent implementation:
virtual power on the closed-form kinematics; Exudyn: its own rigid bodies, mass matrix, forces and
constraint Jacobian).

Paths are sampled at dt = 5 ms: the projected torques are evaluated at consistent states, so their error does
not depend on dt (measured 3.7e-9 of peak at 5, 2, 1 and 0.5 ms), and the file stays fast.
"""

import dataclasses

import numpy as np
import pytest

from study.delta.dynamics import reference_torques
from study.pipelines.exudyn import pipeline as exudyn_delta
from study.pipelines.exudyn.model import Options, arm_motion
from study.delta.trajectory import PathSpec

# The stated figure for exudyn: within 1e-6 of each chain's peak |tau| (measured 3-4e-9 with rods, the
# forearms' and rods' tiny axial inertia, below 1e-9 without rods).
TAU_FIGURE = 1e-6


def _variant(**changes):
    return dict({"rods": "true", "velocity": "projected", "drive": "platform"}, **changes)


def _line(robot, plan, elevation, dt=5e-3):
    return PathSpec(law="cycloidal", distance=0.2, duration=0.25, plan=plan, elevation=elevation, dt=dt
                    ).trajectory(robot)


def _reference(robot, trajectory, rods=True):
    motion = arm_motion(robot, trajectory)
    return reference_torques(robot, trajectory.position, trajectory.velocity, trajectory.acceleration,
                             motion.position, motion.velocity, motion.acceleration, rods=rods).tau


def _relative(tau, reference):
    """Largest error of each chain over its peak |tau| on the path, worst chain."""
    return float(np.max(np.max(np.abs(tau - reference), axis=0) / np.max(np.abs(reference), axis=0)))


@pytest.mark.parametrize("drive, rods, plan, elevation", [
    ("platform", "true", 200, 45),
    ("arms", "true", 200, 45),
    ("platform", "false", 75, -20),
    ("arms", "false", 75, -20),
])
def test_projected_torques_match_the_reference_on_a_rest_to_rest_line(robot, drive, rods, plan, elevation):
    trajectory = _line(robot, plan, elevation)
    result = exudyn_delta.run(robot, trajectory, _variant(drive=drive, rods=rods))
    reference = _reference(robot, trajectory, rods=rods == "true")
    assert result.status == "ok" and result.tau.shape == (trajectory.n, 3)
    assert _relative(result.tau, reference) < TAU_FIGURE
    # Both drives keep the kinematics: arms follow the path (platform drive), the platform follows the
    # path (arm drive; the check the platform-driven model cannot make); index-3 positions at the Newton
    # tolerance, ~1e-11 rad and m (measured).
    motion = arm_motion(robot, trajectory)
    assert np.max(np.abs(result.theta - motion.position)) < 1e-8
    np.testing.assert_allclose(result.platform, trajectory.position, rtol=0, atol=1e-9)


def test_torques_on_the_pick_and_place_cycle(robot):
    """The cycle's corners (rest-to-rest segments, jerk jumps) are where the raw torques are worst."""
    trajectory = PathSpec(kind="cycle", law="cycloidal", plan=45, duration=0.5, dt=5e-3).trajectory(robot)
    result = exudyn_delta.run(robot, trajectory, _variant(drive="arms"))
    assert _relative(result.tau, _reference(robot, trajectory)) < TAU_FIGURE


def test_raw_torques_converge_at_first_order_and_are_reported(robot):
    """Exudyn's own drive multipliers carry the generalized-alpha acceleration error, first order in dt
    (measured 9.0, 4.5 and 2.3 % of peak at 2, 1 and 0.5 ms on a whole line): the reason for the consistent
    evaluation, and velocity=raw says so in its status."""
    errors = []
    for dt in (2e-3, 1e-3):
        trajectory = _line(robot, 200, 45, dt=dt)
        head = trajectory.head(int(round(0.04 / dt)) + 1)  # 40 ms: the raw error is largest at the start
        result = exudyn_delta.run(robot, head, _variant(velocity="raw"))
        reference = _reference(robot, head)
        errors.append(np.max(np.abs(result.tau - reference)))
        np.testing.assert_array_equal(result.tau, result.extra["tau_integrator"])
        assert result.status == "inaccurate" and "\n" not in result.message
    assert errors[1] > 1e3 * TAU_FIGURE * np.max(np.abs(reference))
    assert 1.7 < errors[0] / errors[1] < 2.3  # first order (measured ratio 2.0)


def test_the_raw_torque_is_what_the_status_reports_on_a_constant_speed_path(robot, paper_path):
    """Paper's path, raw: the rates are within the promise (9.3e-7 rad/s) but the torques are not."""
    result = exudyn_delta.run(robot, paper_path.head(60), _variant(velocity="raw"))
    assert result.status == "inaccurate" and "raw torque" in result.message


def test_torques_do_not_depend_on_how_the_redundancy_is_resolved(robot, monkeypatch):
    """The rods make 18 equations redundant: modified and full Newton make EigenDense's pivoting LU pick
    different multipliers for the same motion (measured up to 6.8 N apart, of 75 N, in the rod and upper
    joints, and 0.7 N m in the arm bearings), while the drive reactions, hence the torques, agree (measured
    1e-11 N m consistent, 2e-6 N m raw: the Newton tolerance)."""
    multipliers = {}

    class Recording(exudyn_delta.StepMonitor):
        def step(self, mbs, k):
            super().step(mbs, k)
            multipliers.setdefault(self.tag, []).append(np.array(mbs.systemData.GetAECoordinates()))

    monkeypatch.setattr(exudyn_delta, "StepMonitor", Recording)
    trajectory = _line(robot, 200, 45, dt=2e-3).head(25)
    results = {}
    for tag, modified in (("modified", True), ("full", False)):
        Recording.tag = tag
        results[tag] = exudyn_delta.run(robot, trajectory, _variant(), Options(modified_newton=modified))
    split = np.max(np.abs(np.array(multipliers["modified"]) - np.array(multipliers["full"])))
    assert split > 0.1  # N or N m: a different particular solution, not roundoff
    peak = np.max(np.abs(results["full"].tau))
    np.testing.assert_allclose(results["modified"].tau, results["full"].tau, rtol=0, atol=1e-9 * peak)
    raw = [results[tag].extra["tau_integrator"] for tag in ("modified", "full")]
    np.testing.assert_allclose(raw[0], raw[1], rtol=0, atol=1e-6 * peak)


def test_axial_inertia_device_has_a_small_linear_effect(robot):
    """The forearms and rods get Options.axial_inertia about their own axes (the mass model has none): the
    torque change is linear in it (measured 3.7e-9 of peak at 1e-9 kg m^2), so 100x gives ~100x."""
    trajectory = _line(robot, 200, 45).head(25)
    reference = _reference(robot, trajectory)
    small = exudyn_delta.run(robot, trajectory, _variant(drive="arms"), Options(axial_inertia=1e-9))
    large = exudyn_delta.run(robot, trajectory, _variant(drive="arms"), Options(axial_inertia=1e-7))
    effect_small = _relative(small.tau, reference)
    effect_large = _relative(large.tau, reference)
    assert effect_small < 1e-2 * TAU_FIGURE
    assert 30 < effect_large / effect_small < 300


def test_without_a_mass_model_there_are_no_torques(robot):
    bare = dataclasses.replace(robot, inertia=None)
    trajectory = _line(robot, 200, 45).head(10)
    result = exudyn_delta.run(bare, trajectory, _variant())
    assert result.tau is None and "tau_integrator" not in result.extra


def test_spec_declares_torques():
    spec = exudyn_delta.SPEC
    assert "tau" in spec.quantities and spec.defaults()["drive"] == "platform"
    assert spec.stated_accuracy(spec.defaults()).rel_tau == TAU_FIGURE


def test_describe_counts_with_the_arms_driven(robot):
    """The arm drives replace the arm revolute joints (5 equations + 1 drive each): the same 18 redundant
    equations and no dof left with rods."""
    info = exudyn_delta.describe(robot, {"rods": "true", "drive": "arms"})
    assert info["dof"] == 0 and info["redundant"] == 18
    assert info["constraints"]["prescribed_arms"] == 3 and info["constraints"]["revolute"] == 75
