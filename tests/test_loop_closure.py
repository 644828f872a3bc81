"""The closed-form reference against the issue's check values, finite differences and forward kinematics."""

import math

import numpy as np
import pytest

from study import loop_closure as lc
from study.trajectory import straight_line


def test_check_values_of_the_paper_path(robot, paper_path):
    theta = lc.inverse_kinematics(robot, paper_path.position)
    omega = lc.arm_rates(robot, paper_path.position, theta, paper_path.velocity)
    # Issue 2 quotes 4 decimals in deg and 6 in rad/s: compare to half a unit of the last digit.
    assert np.degrees(theta[-1]) == pytest.approx([-37.3024, -19.1356, -12.3278], abs=5e-5)
    assert omega[0] == pytest.approx([-2.324111, -1.315798, -0.946730], abs=5e-7)
    assert np.abs(theta[0]).max() < 1e-15  # home is theta = 0


def random_reachable_points(robot, n, seed):
    rng = np.random.default_rng(seed)
    theta = rng.uniform(math.radians(-40), math.radians(60), size=(n, 3))
    return theta, np.array([lc.forward_kinematics(robot, th) for th in theta])


def test_forward_kinematics_round_trip(robot):
    theta, P = random_reachable_points(robot, 200, seed=1)
    # Exact algebra both ways: only roundoff of O(1e-15 rad) per operation, amplified by conditioning.
    assert np.abs(lc.inverse_kinematics(robot, P) - theta).max() < 1e-10


def test_arm_rates_match_central_differences(robot):
    theta, P = random_reachable_points(robot, 100, seed=2)
    rng = np.random.default_rng(3)
    v = rng.standard_normal((100, 3))
    h = 1e-6
    fd = (lc.inverse_kinematics(robot, P + h * v) - lc.inverse_kinematics(robot, P - h * v)) / (2 * h)
    # Central difference error ~ h^2 |theta'''| + eps/h ~ 1e-10; allow 1e-7 relative to |omega|+1.
    omega = lc.arm_rates(robot, P, theta, v)
    assert np.abs(omega - fd).max() < 1e-7 * (1 + np.abs(omega).max())


def test_elbow_out_branch_keeps_forearm_lengths(robot, paper_path):
    theta = lc.inverse_kinematics(robot, paper_path.position)
    b = np.array([robot.upper_joints(th) for th in theta])
    c = np.array([robot.lower_joints(p) for p in paper_path.position])
    assert np.abs(np.linalg.norm(b - c, axis=-1) - robot.Lf).max() < 1e-13
    # elbow-out: the arm tips stay outside the lower-joint circle
    tips = np.array([robot.arm_tips(th) for th in theta])
    radial = np.einsum("kij,ij->ki", tips, robot.e_r)
    assert radial.min() > robot.R


def test_path_along_a_chain_plane_keeps_others_symmetric(robot):
    # Along chain 1's plane (30 deg) the robot is symmetric about that plane: chains 2 and 3 mirror.
    path = straight_line(robot, plan=math.radians(30 + 180), elevation=0.3, duration=0.1)
    theta = lc.inverse_kinematics(robot, path.position)
    assert np.abs(theta[:, 1] - theta[:, 2]).max() < 1e-12
