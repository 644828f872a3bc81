"""Guards every result passes: no ``ok`` with a non-finite number, absurd masses refused up front in one
line, MuJoCo's own warnings in one line, and one reachability rule for every command and the library."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from study.delta.kinematics import check_reachable, reachability
from study.delta.library import load, reachable_mask
from study.delta.robot import with_payload
from study.delta.trajectory import PathSpec
from study.errors import ParameterError, SolverError, UnreachableError
from study.pipelines import register, run_pipeline, unregister
from study.pipelines.result import PipelineResult
from study.pipelines.spec import Accuracy, PipelineSpec, relative


@pytest.fixture(scope="module")
def robot():
    return load()


@pytest.fixture(scope="module")
def short_path(robot):
    return PathSpec(duration=0.01).trajectory(robot)


@pytest.mark.parametrize("quantity", ["theta", "omega", "alpha", "tau", "platform"])
def test_a_non_finite_quantity_is_never_ok(robot, short_path, quantity):
    def run(robot_, trajectory, variant, options=None):
        n = trajectory.n
        values = {q: np.zeros((n, 3)) for q in ("theta", "omega", "alpha", "tau")}
        values["platform"] = trajectory.position.copy()
        values[quantity][n // 2, 1] = -np.inf
        return PipelineResult("broken", {}, trajectory.t, values["theta"], values["omega"], values["platform"],
                              np.zeros(n), alpha=values["alpha"], tau=values["tau"])

    register(PipelineSpec(name="broken", run=run, variants={}, label="broken", colour="red", summary="test",
                          quantities=("theta", "omega", "alpha", "tau"), accuracy=Accuracy(abs_theta=1.0),
                          tolerances=lambda variant: relative(0.0, 0.0)))
    try:
        result = run_pipeline("broken", robot, short_path)
    finally:
        unregister("broken")
    assert result.status == "non-finite"
    assert quantity in result.message and "\n" not in result.message


@pytest.mark.parametrize("kg", [1e308, 2e6])
def test_an_absurd_payload_is_refused_in_one_line(robot, kg):
    # Regression: lumped-mass --payload 1e308 wrote -inf torques with status ok.
    with pytest.raises(ParameterError, match="platform_mass") as info:
        with_payload(robot, kg)
    assert "\n" not in str(info.value)


def test_absurd_gravity_is_refused(robot):
    with pytest.raises(ParameterError, match="gravity"):
        dataclasses.replace(robot.inertia, gravity=1e300)


def test_the_largest_accepted_payload_gives_finite_torques(robot, short_path):
    heavy = with_payload(robot, 1e6 - robot.inertia.platform_mass)
    result = run_pipeline("lumped-mass", heavy, short_path)
    assert np.all(np.isfinite(result.tau))


def test_mujoco_warnings_are_one_line(robot, short_path):
    # A robot with every mass zero goes unstable at once in the tracking simulation; MuJoCo printed 7
    # lines of its own before the error.
    inertia = dataclasses.replace(robot.inertia, arm_mass=0.0, arm_inertia=0.0, forearm_mass=0.0, rod_mass=0.0,
                                  platform_mass=0.0)
    weightless = dataclasses.replace(robot, inertia=inertia)
    with pytest.raises(SolverError, match="MuJoCo warning") as info:
        run_pipeline("mujoco", weightless, short_path, {"drive": "arms", "method": "native"})
    assert "\n" not in str(info.value)


def test_mujoco_prints_nothing_of_its_own(robot, short_path, capfd):
    inertia = dataclasses.replace(robot.inertia, arm_mass=0.0, arm_inertia=0.0, forearm_mass=0.0, rod_mass=0.0,
                                  platform_mass=0.0)
    with pytest.raises(SolverError):
        run_pipeline("mujoco", dataclasses.replace(robot, inertia=inertia), short_path,
                     {"drive": "arms", "method": "native"})
    out, err = capfd.readouterr()
    assert "WARNING" not in out + err


def test_a_start_above_the_base_plane_is_refused_by_every_pipeline(robot):
    # Regression: --start 0,0,0.845 was accepted (MuJoCo then said ok with theta off by 4 pi); the robot
    # library's own mask excludes z >= 0.
    path = PathSpec(start=(0.0, 0.0, 0.845), duration=0.01).trajectory(robot)
    assert not reachable_mask(robot, path.position[0])
    for name in ("loop-closure", "mujoco", "lumped-mass"):
        with pytest.raises(UnreachableError, match="above the base plane"):
            run_pipeline(name, robot, path)


def test_one_reachability_rule(robot):
    """check_reachable refuses a sample exactly where the library's mask says unreachable."""
    rng = np.random.default_rng(3)
    P = rng.uniform([-1.5, -1.5, -1.8], [1.5, 1.5, 0.6], size=(2000, 3))
    mask = reachable_mask(robot, P)
    assert 100 < mask.sum() < 1900  # both kinds are sampled
    reason, _, _, _ = reachability(robot, P)
    assert np.array_equal(mask, reason == 0)
    from study.delta.trajectory import Trajectory
    for k in range(0, 2000, 20):
        one = Trajectory(np.array([0.0]), P[k:k + 1], np.zeros((1, 3)), np.zeros((1, 3)))
        try:
            check_reachable(robot, one, cond_limit=np.inf)
            refused = False
        except UnreachableError:
            refused = True
        assert refused == (not mask[k]), P[k]


def test_a_paths_conditioning_is_checked_once_for_its_pipelines_and_anew_for_any_other_path(robot, monkeypatch):
    # run_pipeline remembers a path's check by its content: the same samples (the sweep's pipelines on one
    # path) are checked once; another path, another robot, or a changed limit is checked anew, and a refusal
    # is raised every time (never remembered)
    import study.pipelines as pipelines
    from study.delta import kinematics
    from study.delta.trajectory import Trajectory

    calls = []
    real = pipelines.check_reachable
    monkeypatch.setattr(pipelines, "check_reachable", lambda *a: calls.append(a) or real(*a))
    pipelines.forget_conditioning()
    path = PathSpec(duration=0.01).trajectory(robot)
    first = run_pipeline("loop-closure", robot, path)
    again = run_pipeline("lumped-mass", robot, Trajectory(path.t.copy(), path.position.copy(),
                                                          path.velocity.copy(), path.acceleration.copy()))
    assert len(calls) == 1
    np.testing.assert_array_equal(first.extra["path_cond"], real(robot, path).cond)
    assert again.extra["path_cond"] is not first.extra["path_cond"]  # each result its own copy
    run_pipeline("loop-closure", robot, PathSpec(duration=0.02).trajectory(robot))
    run_pipeline("loop-closure", with_payload(robot, 0.5), path)
    monkeypatch.setattr(kinematics, "COND_FLAG", 2.0)
    assert run_pipeline("lumped-mass", robot, path).status == "ill-conditioned"  # the new flag applies
    assert len(calls) == 4
    far = Trajectory(np.array([0.0]), np.array([[0.0, 0.0, -5.0]]), np.zeros((1, 3)), np.zeros((1, 3)))
    for _ in range(2):
        with pytest.raises(UnreachableError):
            run_pipeline("loop-closure", robot, far)
    assert len(calls) == 6
