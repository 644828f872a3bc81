"""The reference pipeline ``loop-closure``: the closed form of ``study.delta.kinematics`` (theta, omega,
alpha at every sample) and the reference torques of ``study.delta.dynamics`` (virtual power on those
kinematics), behind the one pipeline face."""

from __future__ import annotations

import time

import numpy as np

from study.delta.dynamics import reference_torques
from study.delta.kinematics import arm_accelerations, arm_rates, forearm_vectors, inverse_kinematics
from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.pipelines.result import PipelineResult
from study.pipelines.spec import Accuracy, PipelineSpec, absolute


def run(robot: Robot, trajectory: Trajectory, variant: dict, options=None) -> PipelineResult:
    """Pipeline ``loop-closure``: theta, omega and alpha in closed form at every sample (no options)."""
    start = time.perf_counter()
    P, v, a = trajectory.position, trajectory.velocity, trajectory.acceleration
    # Continuous in time: a chain whose arm passes theta = pi (pointing inward, far off axis) would jump
    # by 2 pi in (-pi, pi]; np.unwrap adds nothing anywhere else.
    theta = np.unwrap(inverse_kinematics(robot, P), axis=0)
    omega = arm_rates(robot, P, theta, v)
    alpha = arm_accelerations(robot, P, theta, omega, v, a)
    # Loop-closure gap: forearm length error of the closed-form pose (roundoff only).
    residual = np.max(np.abs(np.linalg.norm(forearm_vectors(robot, P, theta), axis=-1) - robot.Lf), axis=-1)
    tau, extra = None, {}
    if robot.inertia is not None:
        # The reference torques of the mass model (study.delta.dynamics: virtual power on these kinematics),
        # with their gravity, inertia and velocity terms for the report's shares.
        torques = reference_torques(robot, P, v, a, theta, omega, alpha)
        tau = torques.tau
        extra = {f"tau_{term}": getattr(torques, term) for term in ("gravity", "inertia", "velocity")}
    elapsed = time.perf_counter() - start
    return PipelineResult("loop-closure", dict(variant), trajectory.t, theta, omega, P.copy(), residual,
                          alpha=alpha, tau=tau, solve_seconds=elapsed, extra=extra)


def describe(robot: Robot, variant: dict) -> dict:
    """Counts of the minimal-coordinate model: three loop-closure equations in three arm angles."""
    return {"pipeline": "loop-closure", "bodies": None, "coordinates": 3,
            "joints": {}, "constraints": {"loop_closure": 3}, "dof": 3, "redundant": 0,
            "note": "closed form: one loop-closure equation per chain, tangent half-angle solution"}


SPEC = PipelineSpec(
    name="loop-closure", run=run, describe=describe, variants={}, label="loop closure", colour="black",
    marker="",
    summary="closed-form inverse kinematics and velocity Jacobian (the reference)", reference=True,
    quantities=("theta", "omega", "alpha", "tau"), sources=("study/pipelines/loop_closure.py", "study/delta/kinematics.py", "study/delta/dynamics.py"),
    # closed forms evaluated in floating point: roundoff only
    accuracy=Accuracy(abs_theta=1e-12, abs_omega=1e-11, abs_alpha=1e-9, abs_tau=1e-9),
    # it agrees with itself exactly; the tolerances only absorb roundoff of another BLAS or CPU (alpha of
    # order 10-100 rad/s^2 and tau of order 10 N m carry a few 1e-14 relative)
    tolerances=lambda variant: absolute(theta=1e-12, omega=1e-11, alpha=1e-10, tau=1e-10, residual=1e-12),
)
