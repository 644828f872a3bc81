"""The lumped-mass pipeline against the reference torques: exact where the lumping is exact, and its face."""

import dataclasses
import math

import numpy as np
import pytest

from study.delta import dynamics
from study.pipelines import lumped_mass
from study.delta import kinematics as lc
from study.errors import ParameterError, VariantError
from study.delta.robot import Inertia
from study.delta.trajectory import Trajectory
from test_dynamics import cycloid, random_paths, torques_along


def equivalent_robot(robot, elbow_share):
    """The reference's mass model with the lumped masses as bodies of their own: forearms and rods massless,
    the elbow mass moved into the arm (inertia + L^2 m, first moment + L m) and the rest onto the platform."""
    lumped = lumped_mass.lumped_masses(robot, elbow_share)
    I = robot.inertia
    arm_mass = I.arm_mass + lumped["elbow"]
    return dataclasses.replace(robot, inertia=Inertia(
        gravity=I.gravity, arm_mass=arm_mass, arm_com=lumped["arm_moment"] / arm_mass,
        arm_inertia=lumped["arm_inertia"], forearm_mass=0.0, rod_mass=0.0, platform_mass=lumped["platform"]))


@pytest.mark.parametrize("split", sorted(lumped_mass.SPLITS))
def test_lumped_model_is_the_reference_of_its_own_point_masses(robot, split):
    # A second implementation: the reference's virtual-power code, on a robot whose masses are the lumped
    # ones, must give the lumped model's torques (two code paths, same mechanics): roundoff only.
    share = lumped_mass.SPLITS[split]
    for robot_m, at, duration in random_paths(robot, 4, seed=21):
        t = np.linspace(0.0, duration, 31)
        reference, _ = torques_along(equivalent_robot(robot_m, share), at, t)
        P, V, A = at(t)
        theta = lc.inverse_kinematics(robot_m, P)
        alpha = lc.arm_accelerations(robot_m, P, theta, lc.arm_rates(robot_m, P, theta, V), V, A)
        tau = lumped_mass.lumped_torques(robot_m, P, A, theta, alpha, share)
        assert np.abs(tau - reference.tau).max() < 1e-11 * np.abs(reference.tau).max()


def test_half_split_is_exact_at_rest_and_two_thirds_is_not(robot):
    # The centre of mass of a uniform forearm is its middle, and the rods' lever rule puts their mass where
    # it weighs: at rest the half split has the reference's gravity torques exactly.
    rng = np.random.default_rng(4)
    theta = rng.uniform(math.radians(-30), math.radians(50), (10, 3))
    P = np.array([lc.forward_kinematics(robot, th) for th in theta])
    zero = np.zeros_like(P)
    reference = dynamics.reference_torques(robot, P, zero, zero, theta, zero, zero).tau
    half = lumped_mass.lumped_torques(robot, P, zero, theta, zero, lumped_mass.SPLITS["half"])
    assert np.abs(half - reference).max() < 1e-12 * np.abs(reference).max()
    thirds = lumped_mass.lumped_torques(robot, P, zero, theta, zero, lumped_mass.SPLITS["two-thirds"])
    assert np.abs(thirds - reference).max() > 1e-3 * np.abs(reference).max()


def test_robot_without_forearm_or_rod_mass_is_exact_for_both_splits(robot):
    for robot_m, at, duration in random_paths(robot, 2, seed=8):
        robot_m = dataclasses.replace(robot_m, inertia=dataclasses.replace(robot_m.inertia, forearm_mass=0.0,
                                                                           rod_mass=0.0))
        traj = Trajectory(np.linspace(0.0, duration, 51), *at(np.linspace(0.0, duration, 51)))
        reference, _ = torques_along(robot_m, at, traj.t)
        for split in lumped_mass.SPLITS:
            result = lumped_mass.run(robot_m, traj, {"split": split})
            assert np.abs(result.tau - reference.tau).max() < 1e-11 * np.abs(reference.tau).max()


def test_run_fills_the_result(robot):
    duration = 0.25
    unit = np.array([1.0, 1.0, math.sqrt(2.0)]) / 2.0
    at = cycloid(robot.home, unit, 0.2, duration)
    t = np.linspace(0.0, duration, 251)
    traj = Trajectory(t, *at(t))
    result = lumped_mass.run(robot, traj, {"split": "half"})
    assert result.pipeline == "lumped-mass" and result.tau.shape == (251, 3) and result.alpha.shape == (251, 3)
    assert np.array_equal(result.theta, lc.inverse_kinematics(robot, traj.position))
    assert result.residual.max() < 1e-12  # closed-form pose: roundoff in m
    # rest-to-rest: alpha vanishes at both ends only where the acceleration does (cycloid: yes)
    assert np.abs(result.alpha[[0, -1]]).max() < 1e-9
    assert lumped_mass.describe(robot, {"split": "half"})["dof"] == 3


def test_bad_variant_and_missing_masses_are_refused(robot, paper_path):
    with pytest.raises(VariantError, match="split='thirds'"):
        lumped_mass.run(robot, paper_path, {"split": "thirds"})
    with pytest.raises(ParameterError, match=r"no \[inertia\] section"):
        lumped_mass.run(dataclasses.replace(robot, inertia=None), paper_path, {"split": "half"})
