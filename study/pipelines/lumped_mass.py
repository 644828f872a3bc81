"""Pipeline ``lumped-mass``: the simplified dynamic model used in industry for computed-torque control of
Delta robots, on the closed-form kinematics.

The model (Codourey 1998, section on the Delta robot; the form used by Olsson 2009, ch. 4):

- the forearms' rotational inertia is neglected and each forearm's mass is split between its two ends: a
  share ``r`` at the elbow (the arm tip b_i, where it turns with the arm) and ``1 - r`` at the platform;
- each arm is then a body about its fixed axis with inertia I_b = arm_inertia + L^2 m_elbow and first
  moment m_arm arm_com + L m_elbow, where m_elbow = 2 r forearm_mass (+ the rods' share, below);
- the platform is a point mass m_nt = platform_mass + 3 (2 (1 - r) forearm_mass + the rods' share);
- by virtual power, with G = dV/d omega the platform's velocity Jacobian (``dynamics.platform_jacobian``),

      tau = I_b alpha - (m_arm arm_com + L m_elbow) g cos(theta) + G^T m_nt (A + g e_z),

  exact for that lumped model: an elbow point mass turns with its arm about a fixed axis (its centripetal
  force has no moment about the axis) and the platform mass only translates.

The split is the variant ``split``:

- ``half``: r = 1/2, the forearm's mass in two equal parts at its extremities, Codourey, A. (1998),
  "Dynamic modeling of parallel robots for computed-torque control implementation", Int. J. Robotics
  Research 17(12), 1325-1336 (Delta robot example). Exact for the gravity of a uniform rod (its centre
  of mass is the middle), not for its kinetic energy, m/6 (v_b^2 + v_b.v_c + v_c^2).
- ``two-thirds``: r = 2/3 at the elbow, 1/3 at the platform, the ratio of Olsson, A. (2009), "Modeling and
  control of a Delta-3 robot", MSc thesis, Lund University, ISRN LUTFD2/TFRT--5837--SE, who builds on
  Codourey's model (the same r = 2/3 "at the upper extremity" is what public implementations following
  Olsson use). Neither source's text was at hand in this study: the attributions are as the literature is
  commonly cited, and the split direction of ``two-thirds`` (elbow 2/3) should be checked against Olsson.

The connecting rods of the typical model (two per chain, at d1 and d2 along the forearms) are lumped the
same way as point masses on the forearm axis: by the lever rule, d/Lf of a rod's mass at the platform and
1 - d/Lf at the elbow (exact for their gravity). The industry model has no rods of its own; this keeps the
comparison with the reference about the lumping, not about a lost mass.
"""

from __future__ import annotations

import time

import numpy as np

from study.delta.dynamics import platform_jacobian, require_inertia
from study.errors import VariantError
from study.delta.kinematics import arm_accelerations, arm_rates, forearm_vectors, inverse_kinematics
from study.delta.robot import E_Z, Robot
from study.pipelines.result import PipelineResult
from study.pipelines.spec import Accuracy, PipelineSpec, Style, absolute
from study.delta.trajectory import Trajectory

#: Elbow share r of each forearm's mass, by variant value (sources in the module docstring).
SPLITS: dict[str, float] = {"half": 0.5, "two-thirds": 2.0 / 3.0}

VARIANTS: dict[str, tuple[str, ...]] = {"split": ("half", "two-thirds")}


def lumped_masses(robot: Robot, elbow_share: float) -> dict[str, float]:
    """The lumped model's parameters for an elbow share ``r`` of each forearm's mass.

    Returns
    -------
    dict
        ``elbow`` (kg, per chain, at the arm tip), ``platform`` (kg, the whole point mass at P, m_nt),
        ``arm_inertia`` (kg m^2, I_b about the arm axis), ``arm_moment`` (kg m, the arm's first moment
        m_arm arm_com + L m_elbow).
    """
    inertia = require_inertia(robot)
    rod_platform_share = (robot.d1 + robot.d2) / robot.Lf  # both rods of a chain, lever rule
    elbow = 2.0 * elbow_share * inertia.forearm_mass + inertia.rod_mass * (2.0 - rod_platform_share)
    per_chain_platform = 2.0 * (1.0 - elbow_share) * inertia.forearm_mass + inertia.rod_mass * rod_platform_share
    return {"elbow": elbow, "platform": inertia.platform_mass + 3.0 * per_chain_platform,
            "arm_inertia": inertia.arm_inertia + robot.L**2 * elbow,
            "arm_moment": inertia.arm_mass * inertia.arm_com + robot.L * elbow}


def lumped_torques(robot: Robot, P: np.ndarray, A: np.ndarray, theta: np.ndarray, alpha: np.ndarray,
                   elbow_share: float) -> np.ndarray:
    """Actuator torques of the lumped-mass model (N m), shape (n, 3), positive in the sense of theta.

    Parameters
    ----------
    P, A : ndarray, shape (n, 3)
        Platform centre (m) and acceleration (m/s^2).
    theta, alpha : ndarray, shape (n, 3)
        Arm angles (rad) and accelerations (rad/s^2).
    elbow_share : float
        Share r of each forearm's mass at the elbow (``SPLITS``).
    """
    inertia = require_inertia(robot)
    lumped = lumped_masses(robot, elbow_share)
    P, A, theta, alpha = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (P, A, theta, alpha))
    G = platform_jacobian(robot, P, theta)
    platform_force = lumped["platform"] * (A + inertia.gravity * E_Z)  # m_nt (A - g), g = -gravity e_z
    return (lumped["arm_inertia"] * alpha - lumped["arm_moment"] * inertia.gravity * np.cos(theta)
            + np.einsum("nxk,nx->nk", G, platform_force))


def run(robot: Robot, trajectory: Trajectory, variant: dict, options=None) -> PipelineResult:
    """Pipeline ``lumped-mass``: theta, omega, alpha in closed form, tau of the lumped model.

    ``options`` is accepted for the common face; the model has no tolerances or settings.
    """
    split = variant.get("split")
    if split not in SPLITS:
        raise VariantError(f"pipeline 'lumped-mass': variant split={split!r} unknown; allowed: "
                           f"{', '.join(SPLITS)}")
    require_inertia(robot)
    start = time.perf_counter()
    P, v, a = trajectory.position, trajectory.velocity, trajectory.acceleration
    theta = inverse_kinematics(robot, P)
    omega = arm_rates(robot, P, theta, v)
    alpha = arm_accelerations(robot, P, theta, omega, v, a)
    tau = lumped_torques(robot, P, a, theta, alpha, SPLITS[split])
    residual = np.max(np.abs(np.linalg.norm(forearm_vectors(robot, P, theta), axis=-1) - robot.Lf), axis=-1)
    elapsed = time.perf_counter() - start
    return PipelineResult("lumped-mass", dict(variant), trajectory.t, theta, omega, P.copy(), residual,
                          alpha=alpha, tau=tau, solve_seconds=elapsed,
                          options={"elbow_share": SPLITS[split]})


def describe(robot: Robot, variant: dict) -> dict:
    """Counts of the lumped model: three arms (with elbow point masses) and a platform point mass, in the
    three arm angles of the closed-form kinematics."""
    return {"pipeline": "lumped-mass", "bodies": 4, "coordinates": 3, "joints": {"revolute": 3},
            "constraints": {"loop_closure": 3}, "dof": 3, "redundant": 0,
            "note": (f"Codourey-type lumped masses, elbow share {SPLITS.get(variant.get('split'), float('nan')):.4g} "
                     "of each forearm, forearm rotation neglected; torques by the Jacobian transpose")}


SPEC = PipelineSpec(
    name="lumped-mass", run=run, describe=describe, variants=VARIANTS, label="lumped-mass (industry)",
    marker="D", styles={"split=two-thirds": Style("#808000", "d")},
    # theta, omega, alpha are the closed form's own (inverse_kinematics, arm_rates, arm_accelerations)
    from_reference=("theta", "omega", "alpha"),
    colour="tab:olive", summary="the lumped-mass inverse dynamics used for computed-torque control",
    quantities=("theta", "omega", "alpha", "tau"), sources=("study/pipelines/lumped_mass.py", "study/delta/dynamics.py"),
    needs_inertia=True,
    # kinematics in closed form (roundoff only); its torques are an approximation the study measures, so
    # no torque accuracy is promised
    accuracy=Accuracy(abs_theta=1e-12, abs_omega=1e-11),
    # closed forms throughout: deterministic to roundoff (torques of order 10 N m)
    tolerances=lambda variant: absolute(theta=1e-12, omega=1e-11, alpha=1e-9, tau=1e-9, residual=1e-12),
)
