"""Accelerating test paths with an independent reference, shared by the engine tests."""

import math

import numpy as np

from study.delta.kinematics import arm_rates, inverse_kinematics
from study.delta.trajectory import Trajectory, direction


def cycloidal_line(robot, plan_deg, elevation_deg, distance=0.2, duration=0.3, dt=1e-3):
    """Rest-to-rest cycloidal line from home, s = D (tau - sin(2 pi tau) / (2 pi)), tau = t / T, built here
    from the analytic law, and the closed-form reference: theta, omega, and alpha by central differences
    (step 1e-6 s) of the closed-form rates along the law.

    Returns (trajectory, theta, omega, alpha), each (n, 3) but the first."""
    u = direction(math.radians(plan_deg), math.radians(elevation_deg))

    def law(t):
        tau = t / duration
        s = distance * (tau - np.sin(2 * np.pi * tau) / (2 * np.pi))
        s_dot = distance / duration * (1 - np.cos(2 * np.pi * tau))
        s_ddot = distance / duration**2 * 2 * np.pi * np.sin(2 * np.pi * tau)
        return robot.home + s[:, None] * u, s_dot[:, None] * u, s_ddot[:, None] * u

    def rates(t):
        P, v, _ = law(t)
        return arm_rates(robot, P, inverse_kinematics(robot, P), v)

    t = dt * np.arange(int(round(duration / dt)) + 1)
    P, v, a = law(t)
    trajectory = Trajectory(t, P, v, a, {"kind": "cycloidal line", "plan": plan_deg, "elevation": elevation_deg})
    h = 1e-6  # truncation h^2 |alpha''| / 6 ~ 1e-9, roundoff 1e-16 |omega| / h ~ 1e-9 rad/s^2
    return trajectory, inverse_kinematics(robot, P), rates(t), (rates(t + h) - rates(t - h)) / (2 * h)
