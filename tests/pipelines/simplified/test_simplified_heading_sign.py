"""The diagnostic variant jacobian=heading-sign ("a candidate root cause" in docs/simplified-model-notes.md):
the sign error in each forearm's heading column of the point-constraint Jacobian, and the pattern it gives
under the paper's direct approach (position=integrate)."""

import math

import numpy as np
import pytest

from study.errors import SolverError
from study.delta.kinematics import arm_rates, inverse_kinematics
from study.pipelines.simplified import model as mbs
from study.pipelines.simplified.pipeline import run
from study.pipelines.simplified.rotations import matrix_from_angles
from study.pipelines.simplified.solver import solve_trajectory
from study.delta.trajectory import straight_line

#: Rows of the twelve spherical joints' point constraints (paper eq. 2 order: 6 + 15 = 21 first).
SPHERICAL_ROWS = slice(21, 57)


def G313(theta: float, psi: float) -> np.ndarray:
    """Shabana's 3-1-3 matrix mapping (phi, theta, psi) rates to the body-frame angular velocity
    (*Computational Dynamics*, eq. 2.127), written out independently of the model's code."""
    return np.array([[math.sin(theta) * math.sin(psi), math.cos(psi), 0.0],
                     [math.sin(theta) * math.cos(psi), -math.sin(psi), 0.0],
                     [math.cos(theta), 0.0, 1.0]])


def test_the_typo_is_one_entry_of_the_angular_velocity_matrix(robot):
    """The heading column of a forearm's point rows equals -A u~ G' e_1, with G' the 3-1-3 matrix whose
    (2, 1) entry is -sin(theta) cos(psi); every other entry of C_q is the exact one."""
    model_exact = mbs.build_model(robot, P0=robot.home + [0.03, 0.02, 0.05])
    model_typo = mbs.build_model(robot, P0=robot.home + [0.03, 0.02, 0.05], jacobian="heading-sign")
    q = model_exact.q0 + np.random.default_rng(21).normal(scale=0.05, size=mbs.N_COORDINATES)
    exact, typo = mbs.full_jacobian(model_exact, q), mbs.full_jacobian(model_typo, q)
    heading = [6 * mbs.forearm_body(i, j) + 3 for i in range(3) for j in range(2)]
    changed = np.argwhere(exact != typo)
    assert set(changed[:, 1]) == set(heading)
    assert np.all((changed[:, 0] >= SPHERICAL_ROWS.start) & (changed[:, 0] < SPHERICAL_ROWS.stop))
    assert np.array_equal(mbs.constraints(model_exact, q), mbs.constraints(model_typo, q))
    # the independent formula, attachment by attachment: d(A u)/d angles = -A u~ G
    for a in model_typo._typo_att:
        body, u = model_typo.att_body[a], model_typo.att_u[a]
        phi, theta, psi = q[6 * body + 3: 6 * body + 6]
        A = matrix_from_angles("euler313", np.array([phi, theta, psi]))
        G_typo = G313(theta, psi)
        G_typo[1, 0] *= -1.0
        u_skew = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        difference = (-A @ u_skew @ G_typo)[:, 0] - (-A @ u_skew @ G313(theta, psi))[:, 0]
        first = model_typo.pt_rows[a // 2]  # attachments come in pairs, one pair per point constraint
        assert np.allclose(typo[first:first + 3, 6 * body + 3] - exact[first:first + 3, 6 * body + 3],
                           difference, rtol=0, atol=1e-15)
        assert np.max(np.abs(difference)) > 1e-3


def test_the_typo_is_invisible_at_exact_poses(robot, paper_path):
    """At the loop-closure configurations (velocity level) the typo only flips the sign of each forearm's
    heading rate (its spin is 0, so the wrong column is the exact one negated): arm rates exact."""
    path = paper_path.head(30)
    solution = solve_trajectory(mbs.build_model(robot, P0=path.position[0]), path)  # exact poses
    model = mbs.build_model(robot, P0=path.position[0], jacobian="heading-sign")
    data = model.create_data()
    reference = arm_rates(robot, path.position, inverse_kinematics(robot, path.position), path.velocity)
    heading = [6 * mbs.forearm_body(i, j) + 3 for i in range(3) for j in range(2)]
    for k in (0, 10, 29):
        mbs.evaluate(model, data, solution.q[k])
        qdot = np.zeros(mbs.N_COORDINATES)
        qdot[mbs.DEPENDENT] = np.linalg.solve(data.C_qd, -data.C_qi @ path.velocity[k])
        qdot[mbs.INDEPENDENT] = path.velocity[k]
        _, omega = mbs.arm_angles(model, solution.q[k][None], qdot[None])
        assert np.allclose(omega[0], reference[k], rtol=0, atol=1e-12)
        assert np.allclose(qdot[heading], -solution.qdot[k][heading], rtol=0, atol=1e-12)
    assert np.max(np.abs(solution.qdot[:, heading])) > 1e-3  # the headings do turn on this path


@pytest.mark.parametrize("plan, chain", [(30, 0), (150, 1), (270, 2)])
def test_heading_sign_with_integrate_reproduces_the_paper_pattern(robot, plan, chain):
    """The paper's pattern, on a path in each chain's plane (elevation 45, 0.8 m/s, first 0.12 s, 2 ms):
    the in-plane chain at the drift level of the clean direct approach (measured equal to 3 digits:
    9.3e-4 rad/s at 0.25 s for both), the other two off by more than 0.1 of their peak rate (measured
    0.59 of it at 0.25 s, 0.21 at 0.12 s); every chain exact at t = 0; the platform exact (driven)."""
    path = straight_line(robot, plan=math.radians(plan), elevation=math.radians(45), duration=0.12, dt=2e-3)
    reference = arm_rates(robot, path.position, inverse_kinematics(robot, path.position), path.velocity)
    typo = run(robot, path, {"position": "integrate", "jacobian": "heading-sign", "solver": "lu"})
    clean = run(robot, path, {"position": "integrate", "solver": "lu"})
    d_typo = np.max(np.abs(typo.omega - reference), axis=0)
    d_clean = np.max(np.abs(clean.omega - reference), axis=0)
    peak = np.max(np.abs(reference), axis=0)
    others = [c for c in range(3) if c != chain]
    assert abs(d_typo[chain] - d_clean[chain]) < 0.01 * d_clean[chain] and d_typo[chain] < 1e-3 * peak[chain]
    assert np.all(d_typo[others] > 0.1 * peak[others])
    assert np.all(d_clean < 1e-3 * peak)
    assert np.max(np.abs(typo.omega[0] - reference[0])) < 1e-12
    assert np.max(np.abs(typo.platform - path.position)) < 1e-12
    assert np.max(np.abs(typo.extra["platform_angles"])) < 1e-12
    assert typo.status == "drift" and typo.residual[-1] > 1e-2  # the joints come apart (centimetres)


def test_heading_sign_with_newton_does_not_converge(robot, paper_path):
    # the wrong heading column points each Newton step the wrong way: under lu a one-line refusal
    with pytest.raises(SolverError, match="did not converge") as info:
        run(robot, paper_path.head(5), {"jacobian": "heading-sign", "solver": "lu"})
    assert "\n" not in str(info.value)
