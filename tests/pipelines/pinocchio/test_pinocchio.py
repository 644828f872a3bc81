"""The Pinocchio pipeline against the closed-form reference: its model's counts, inverse torques on lines and
the cycle of every robot with a mass model, forward runs under the reference torques, and its statuses."""

import math

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from study.delta.library import load, reach, robot_names  # noqa: E402
from study.delta.trajectory import line, pick_and_place_cycle  # noqa: E402
from study.experiments.metrics import chain_metrics  # noqa: E402
from study.pipelines import describe_pipeline, get_spec, run_pipeline  # noqa: E402
from study.pipelines.pinocchio import pipeline as pp  # noqa: E402

ROBOTS_WITH_MASSES = [name for name in robot_names() if load(name).inertia is not None]


def test_the_model_has_the_stated_counts(robot):
    for rods in ("true", "false"):
        counts = describe_pipeline("pinocchio", robot, {"rods": rods})
        # 3 arms + 6 forearms + the platform; 3 + 6 x 2 + 6 velocity coordinates; six 3D ball joints
        assert counts["bodies"] == 10 and counts["velocity_coordinates"] == 21
        assert counts["constraints"]["rows"] == 18 and counts["rank"] == 18 and counts["dof"] == 3


def paths(robot):
    """A cycloidal line and the cycle scaled to the robot's reach (the D3S-800's: 1.33 m), 5 ms samples
    (the inverse solve is per sample: fewer samples, the same check)."""
    scale = reach(robot) / 1.33
    yield line(robot, law="cycloidal", plan=math.radians(117), elevation=math.radians(20),
               distance=0.2 * scale, duration=0.3, dt=5e-3)
    yield pick_and_place_cycle(robot, plan=math.radians(30), height=0.025 * scale, width=0.305 * scale,
                               duration=0.5, dt=5e-3)


@pytest.mark.parametrize("name", ROBOTS_WITH_MASSES)
def test_inverse_torques_match_the_reference(name):
    robot = load(name)
    assert len(ROBOTS_WITH_MASSES) >= 3  # d3s800, desktop_mc3, rl5_1450
    for trajectory in paths(robot):
        for rods in ("true", "false"):
            result = run_pipeline("pinocchio", robot, trajectory, {"rods": rods})
            reference = run_pipeline("loop-closure", robot, trajectory) if rods == "true" else None
            if reference is None:  # the reference torques without the rods' mass
                from study.delta.dynamics import reference_torques

                lc = run_pipeline("loop-closure", robot, trajectory)
                torques = reference_torques(robot, trajectory.position, trajectory.velocity,
                                            trajectory.acceleration, lc.theta, lc.omega, lc.alpha, rods=False)
                lc.tau = torques.tau
                reference = lc
            assert result.status == "ok", result.message
            metrics = chain_metrics(result, reference)
            # the brief's figure: 1e-9 of each chain's peak torque (measured a few 1e-14: Newton to 1e-13 m
            # and direct solves)
            assert metrics.rel_max_tau_error.max() <= 1e-9, (name, rods, metrics.rel_max_tau_error.max())
            accuracy = get_spec("pinocchio").stated_accuracy({"mode": "inverse"})
            assert metrics.max_abs_theta_error.max() <= accuracy.abs_theta
            assert metrics.rel_max_omega_error.max() <= accuracy.rel_omega
            assert metrics.rel_max_alpha_error.max() <= accuracy.rel_alpha
            assert metrics.max_platform_angle.max() <= 1e-12  # the parallelograms keep the platform level


@pytest.mark.parametrize("make", [
    lambda r: line(r, law="cycloidal", plan=math.radians(117), elevation=math.radians(20), distance=0.2,
                   duration=0.3),
    lambda r: pick_and_place_cycle(r, duration=0.5)], ids=["cycloidal line 0.3 s", "cycle 0.5 s"])
def test_forward_under_reference_torques_reproduces_the_motion(robot, make):
    trajectory = make(robot)
    reference = run_pipeline("loop-closure", robot, trajectory)
    result = run_pipeline("pinocchio", robot, trajectory, {"mode": "forward"})
    assert result.status == "ok", result.message
    assert result.tau is None and "tau_input" in result.extra
    metrics = chain_metrics(result, reference)
    # the table's figures at RK4 1e-4 s: 1e-9 rad, 1e-8 of the peak rate (measured 3e-12 rad, 2e-11)
    assert metrics.max_abs_theta_error.max() <= 1e-9
    assert metrics.rel_max_omega_error.max() <= 1e-8
    assert metrics.max_residual.max() <= 1e-10  # the ball-joint gaps stay closed (Baumgarte)
    # the status's indicator does not under-state the true error (factor 2, floor 1e-13 rad)
    assert np.abs(result.theta - reference.theta).max() <= 2 * result.extra["error_theta"].max() + 1e-13


def test_non_finite_solver_output_is_not_ok(robot, monkeypatch):
    trajectory = line(robot, law="cycloidal", distance=0.05, duration=0.05)
    calls = {"n": 0}
    original = pp._Forward.acceleration

    def sometimes_nan(self, q, v, tau):
        calls["n"] += 1  # what the proximal solver does with redundant rows at mu = 0: NaN, no error
        return original(self, q, v, tau) * (np.nan if calls["n"] == 50 else 1.0)

    monkeypatch.setattr(pp._Forward, "acceleration", sometimes_nan)
    result = run_pipeline("pinocchio", robot, trajectory, {"mode": "forward"}, pp.PinocchioOptions(estimate=False))
    assert result.status == "non-finite" and "\n" not in result.message


def test_non_finite_inverse_dynamics_is_not_ok(robot, monkeypatch):
    import pinocchio as pin

    trajectory = line(robot, law="cycloidal", distance=0.05, duration=0.02)
    monkeypatch.setattr(pin, "rnea", lambda *args: np.full(21, np.nan))
    result = run_pipeline("pinocchio", robot, trajectory)
    assert result.status == "non-finite" and "\n" not in result.message


def test_forward_mode_reports_no_torques():
    spec = get_spec("pinocchio")
    assert "tau" not in spec.quantities_for(spec.resolve({"mode": "forward"}))
    assert spec.quantities_for(spec.resolve({})) == ("theta", "omega", "alpha", "tau")


# ---- property: on random valid geometries and reachable lines, ok keeps its word (tests/pipelines/test_properties.py) ----
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import example, given  # noqa: E402
from test_properties import PAPER, PATHS, SETTINGS, keeps_its_word  # noqa: E402


@SETTINGS
@given(**PATHS)
@example(**PAPER)
def test_pinocchio_inverse_keeps_its_word(scales, law, plan, elevation, speed, samples):
    keeps_its_word("pinocchio", {}, scales, law, plan, elevation, speed, samples)


@SETTINGS
@given(**PATHS)
@example(**PAPER)
def test_forward_modes_keep_their_word(scales, law, plan, elevation, speed, samples):
    for name in ("loop-closure", "pinocchio"):
        keeps_its_word(name, {"mode": "forward"}, scales, law, plan, elevation, speed, samples)
