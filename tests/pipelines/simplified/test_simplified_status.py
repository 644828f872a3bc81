"""The simplified model's status promises its accuracy: the first-order error estimate
against the loop closure near the workspace boundary and for a near-singular geometry, and the
ill-conditioned status where the estimate says the stated accuracy is not met."""

import dataclasses
import math

import numpy as np
import pytest

from study.delta.kinematics import arm_rates, discriminant, inverse_kinematics
from study.pipelines.simplified.pipeline import run
from study.pipelines.simplified.solver import Options
from study.delta.trajectory import direction, straight_line

LIMITS = {"theta": Options().abs_theta, "omega": Options().abs_omega}  # rad, rad/s


def boundary_distance(robot, start, u):
    """Distance (m) from ``start`` along the unit vector ``u`` to the workspace boundary, where the first
    chain's loop-closure discriminant D turns negative (bisection to roundoff)."""
    reachable = lambda s: np.min(discriminant(robot, start + s * u)) > 0.0  # noqa: E731
    low, high = 0.0, 0.05
    while reachable(high):
        low, high = high, 2.0 * high
    for _ in range(100):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if reachable(middle) else (low, middle)
    return low


def line_ending_near_boundary(robot, plan_deg, elevation_deg, gap, length=0.02, n=11):
    """A straight line of ``length`` m at 1 m/s whose end is ``gap`` m inside the boundary."""
    u = direction(math.radians(plan_deg), math.radians(elevation_deg))
    s_end = boundary_distance(robot, robot.home, u) - gap
    start = robot.home + (s_end - length) * u
    return straight_line(robot, math.radians(plan_deg), math.radians(elevation_deg), speed=1.0,
                         duration=length, dt=length / (n - 1), start=start)


def errors(robot, path, result):
    theta = inverse_kinematics(robot, path.position)
    omega = arm_rates(robot, path.position, theta, path.velocity)
    return {"theta": np.abs(result.theta - theta), "omega": np.abs(result.omega - omega)}


def test_a_path_ending_1e_8_m_inside_the_boundary_is_ill_conditioned(robot):
    """Regression: status was ok at 6.7e-4 relative error 1e-8 m from the boundary. Here the
    error is ~1e-2 rad/s on arm rates of ~1e4 rad/s, far above 1e-8: the status must say so, in one line."""
    path = line_ending_near_boundary(robot, 224.24, 41.1, 1e-8)
    result = run(robot, path, {})
    measured = errors(robot, path, result)
    assert np.max(measured["omega"]) > 100 * LIMITS["omega"]  # the sample really is inaccurate
    assert result.status == "ill-conditioned"
    assert "stated accuracy" in result.message and "\n" not in result.message


def test_a_near_singular_geometry_is_ill_conditioned(robot):
    """A forearm 1e-9 m longer than the horizontal gap at home puts home next to the singular
    pose (forearms horizontal); going down from there the rates are off by ~1e-5 relative."""
    gap = robot.R + robot.L - robot.r_eff
    Lf = gap + 1e-9
    near = dataclasses.replace(robot, Lf=Lf, d1=0.1 * Lf, d2=0.9 * Lf)
    path = straight_line(near, elevation=-0.5 * math.pi, speed=0.1, duration=0.01)
    result = run(near, path, {})
    assert np.max(errors(near, path, result)["omega"]) > LIMITS["omega"]
    assert result.status == "ill-conditioned"


@pytest.mark.parametrize("plan, elevation", [(224.24, 41.1), (0, -30), (120, 10)])
def test_the_error_estimate_predicts_the_measured_error(robot, plan, elevation):
    """Where the error is well above roundoff (1e-6 m and 1e-8 m from the boundary), the first-order
    estimate is within a factor 1.5 of the error measured against the closed form (measured: within 1 %),
    chain by chain; the status's safety factor 2 covers that."""
    for gap in (1e-6, 1e-8):
        path = line_ending_near_boundary(robot, plan, elevation, gap)
        result = run(robot, path, {})
        measured = errors(robot, path, result)
        for name in ("theta", "omega"):
            predicted = result.extra[f"predicted_{name}_error"]
            large = measured[name] > LIMITS[name]  # above 1e-9 rad, 1e-8 rad/s: not roundoff
            assert large.any()
            ratio = predicted[large] / measured[name][large]
            assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), (name, gap, ratio.min(), ratio.max())


def test_ok_is_a_promise_on_random_paths_ending_near_the_boundary(robot):
    """Property: on seeded random directions with an end 1e-9 to 1e-1 m inside the boundary,
    whenever the status is ok the measured errors meet the stated accuracy; paths far inside are ok."""
    rng = np.random.default_rng(16)
    statuses = []
    for _ in range(12):
        plan, elevation = rng.uniform(0.0, 360.0), rng.uniform(-40.0, 60.0)
        gap = 10.0 ** rng.uniform(-9.0, -1.0)
        path = line_ending_near_boundary(robot, plan, elevation, gap, n=6)
        result = run(robot, path, {})
        measured = errors(robot, path, result)
        statuses.append(result.status)
        assert result.status in ("ok", "ill-conditioned")
        if result.status == "ok":
            assert np.max(measured["theta"]) < LIMITS["theta"] and np.max(measured["omega"]) < LIMITS["omega"]
    assert {"ok", "ill-conditioned"} <= set(statuses)  # both outcomes are exercised


def test_ordinary_paths_stay_ok_with_a_margin(robot, paper_path):
    """The paper's path and a fast off-home line: predicted errors at least 5 x inside the accuracy / the
    safety factor (predicted on 192 report-like paths: at most 9.3e-11 rad, 3.1e-10 rad/s, 6.9e-9
    rad/s^2)."""
    options = Options()
    for path in (paper_path.head(120), straight_line(robot, plan=2.0, elevation=-0.3, speed=1.5, duration=0.05,
                                           start=robot.home + np.array([0.1, -0.05, 0.1]))):
        result = run(robot, path, {})
        assert result.status == "ok"
        for name, limit in (("theta", options.abs_theta), ("omega", options.abs_omega),
                            ("alpha", options.abs_alpha)):
            assert np.max(result.extra[f"predicted_{name}_error"]) * options.estimate_safety < limit / 5
