"""Accelerations of the simplified model: the analytic second variation and gamma against
finite differences, the arms' alpha against the loop closure's closed form on rest-to-rest lines, and
the acceleration solve sharing the velocity solve's factorization in every solver."""

import math

import numpy as np
import pytest

from study.delta.kinematics import arm_rates, forearm_vectors, inverse_kinematics
from study.pipelines.simplified import model as mbs
from study.pipelines.simplified import solver as mbs_solver
from study.pipelines.simplified.pipeline import run
from study.pipelines.simplified.rotations import SEQUENCES, RotationBatch, RotationKernel
from study.delta.robot import E_Z
from study.delta.trajectory import Trajectory, direction, straight_line

# The stated accuracy for the default variant against the closed form.
THETA_TOL, OMEGA_TOL, ALPHA_TOL = 1e-9, 1e-8, 1e-7  # rad, rad/s, rad/s^2
ALL_MODELS = [(o, f) for o in mbs.ORIENTATIONS for f in mbs.FLARMS]


def cycloidal_line(robot, plan_deg, elevation_deg, distance, duration, t):
    """Rest-to-rest straight line from home, s(tau) = D (tau - sin(2 pi tau) / (2 pi)), tau = t / T,
    at the times ``t`` (s); position, velocity and acceleration analytic."""
    u = direction(math.radians(plan_deg), math.radians(elevation_deg))
    tau = np.asarray(t, dtype=float) / duration
    w = 2.0 * math.pi
    s = distance * (tau - np.sin(w * tau) / w)
    s_dot = distance / duration * (1.0 - np.cos(w * tau))
    s_ddot = distance / duration**2 * w * np.sin(w * tau)
    return Trajectory(np.asarray(t, dtype=float), robot.home + s[:, None] * u, s_dot[:, None] * u,
                      s_ddot[:, None] * u, {"kind": "cycloidal-test"})


def loop_closure_alpha(robot, P, v, a):
    """Closed-form arm accelerations (rad/s^2), an implementation independent of the MBS model.

    The forearm vector d = b(theta) - P - r_eff e_r keeps |d| = Lf: d . d_dot = 0 with
    d_dot = b' omega - v, and once more |d_dot|^2 + d . d_ddot = 0 with d_ddot = b'' omega^2 + b' alpha - a,
    so alpha = (d . a - omega^2 d . b'' - |d_dot|^2) / (d . b'), b' = L (-sin e_r - cos e_z),
    b'' = L (-cos e_r + sin e_z).
    """
    theta = inverse_kinematics(robot, P)
    omega = arm_rates(robot, P, theta, v)
    d = forearm_vectors(robot, P, theta)
    c, s = np.cos(theta)[..., None], np.sin(theta)[..., None]
    b1 = robot.L * (-s * robot.e_r - c * E_Z)
    b2 = robot.L * (-c * robot.e_r + s * E_Z)
    d_dot = b1 * omega[..., None] - v[..., None, :]
    numerator = (np.einsum("...ij,...j->...i", d, a) - omega**2 * np.sum(d * b2, axis=-1)
                 - np.sum(d_dot * d_dot, axis=-1))
    return theta, omega, numerator / np.sum(d * b1, axis=-1)


# ---- the rotation matrices' second derivatives ----
@pytest.mark.parametrize("sequence", list(SEQUENCES))
def test_rotation_variations_match_finite_differences(sequence):
    """[A, A_a, A_b, A_ab] against central differences along a, b (h = 1e-4: truncation ~h^2 = 1e-8 for
    O(1) third derivatives, roundoff ~1e-16/h^2 = 1e-8 in the mixed difference)."""
    rng = np.random.default_rng(11)
    batch = RotationBatch([sequence] * 4)
    angles, a, b = rng.uniform(-3, 3, (4, 3)), rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    V = batch.variations(angles, a, b)
    A, h = batch.matrices, 1e-4
    assert np.allclose(V[:, 0], A(angles), atol=1e-15)
    assert np.allclose(V[:, 1], (A(angles + h * a) - A(angles - h * a)) / (2 * h), atol=1e-7)
    mixed = (A(angles + h * (a + b)) - A(angles + h * (a - b)) - A(angles - h * (a - b))
             + A(angles - h * (a + b))) / (4 * h * h)
    assert np.allclose(V[:, 3], mixed, atol=1e-6)


def test_second_order_kernel_matches_general_evaluator():
    # the solver's scatter kernel against the product-rule evaluator, derivative by derivative
    sequences = ["euler313", "bryant123", "euler313"]
    kernel, batch = RotationKernel(sequences), RotationBatch(sequences)
    angles = np.random.default_rng(12).uniform(-3, 3, (3, 3))
    S = kernel.second_order(angles)
    assert np.allclose(S[:, :4], batch.matrices_and_derivatives(angles), atol=1e-15)
    eye = np.broadcast_to(np.eye(3)[:, None, :], (3, 3, 3))
    for copy, orders in enumerate(RotationKernel.SECOND_ORDER[4:], start=4):
        k, l = [slot for slot, order in enumerate(orders) for _ in range(order)]
        assert np.allclose(S[:, copy], batch.variations(angles, eye[k], eye[l])[:, 3], atol=1e-15)


# ---- gamma and the second variation of C ----
@pytest.mark.parametrize("orientation, flarm", ALL_MODELS)
def test_gamma_matches_finite_differences_of_the_jacobian(robot, orientation, flarm):
    """gamma = -(C_q qdot)_q qdot against -(C_q(q + h qdot) qdot - C_q(q - h qdot) qdot) / (2 h) at a
    random configuration (not on C = 0) with random rates; h = 1e-5: truncation ~h^2 |C_qqqq| |qdot|^3
    (measured 2.5e-9 at most), roundoff ~1e-16 / h = 1e-11; 3e-8 leaves a decade."""
    model = mbs.build_model(robot, orientation, flarm, robot.home + [0.05, -0.03, 0.1])
    rng = np.random.default_rng(13)
    q = model.q0 + rng.normal(scale=0.05, size=mbs.N_COORDINATES)
    qdot, other = rng.normal(size=(2, mbs.N_COORDINATES))
    h = 1e-5

    def directional(a, b):
        return (mbs.full_jacobian(model, q + h * b)[:63] @ a - mbs.full_jacobian(model, q - h * b)[:63] @ a) / (2 * h)

    gamma = mbs.gamma(model, q, qdot)
    assert np.max(np.abs(gamma + directional(qdot, qdot))) < 3e-8
    assert np.max(np.abs(gamma)) > 1.0  # not trivially zero
    assert np.all(gamma[model.ang_rows] == 0.0) and np.all(gamma[:6] == 0.0)  # the linear rows
    # the bilinear form: B(a, b) = (C_q a)_q b, symmetric, and stacked directions give the same numbers
    B = mbs.second_variation(model, q, qdot, other)
    assert np.max(np.abs(B - directional(qdot, other))) < 3e-8
    assert np.allclose(mbs.second_variation(model, q, other, qdot), B, rtol=0, atol=1e-14)
    stacked = mbs.second_variation(model, q, np.stack([qdot, qdot]), np.stack([qdot, other]))
    assert np.allclose(stacked, [-gamma, B], rtol=0, atol=1e-14)


# ---- alpha along paths ----
def test_reference_alpha_matches_finite_differences_of_loop_closure_omega(robot):
    """The test's closed form against a five-point central difference of the loop-closure omega along
    the analytic path (h = 1e-4 s: truncation h^4 |omega^(5)| / 30 ~ 1e-10 for the 0.3 s cycloid,
    roundoff ~1e-16 |omega| / h ~ 1e-11)."""
    t = np.linspace(0.0, 0.3, 61)
    h = 1e-4

    def omega_at(times):
        path = cycloidal_line(robot, 117.0, 20.0, 0.2, 0.3, times)
        return arm_rates(robot, path.position, inverse_kinematics(robot, path.position), path.velocity)

    fd = (-omega_at(t + 2 * h) + 8 * omega_at(t + h) - 8 * omega_at(t - h) + omega_at(t - 2 * h)) / (12 * h)
    path = cycloidal_line(robot, 117.0, 20.0, 0.2, 0.3, t)
    _, _, alpha = loop_closure_alpha(robot, path.position, path.velocity, path.acceleration)
    assert np.max(np.abs(alpha - fd)) < 1e-8 and np.max(np.abs(alpha)) > 10.0


@pytest.mark.parametrize("plan, elevation", [(117, 20), (0, -30), (250, 60), (45, 45)])
def test_alpha_matches_the_closed_form_on_rest_to_rest_lines(robot, plan, elevation):
    """Cycloidal rest-to-rest lines of 0.2 m in 0.3 s (peak alpha 25-35 rad/s^2), sampled every 3 ms: the
    default variant meets the stated 1e-7 rad/s^2 (measured up to 5e-10) and its theta, omega figures
    on an accelerating path too."""
    path = cycloidal_line(robot, plan, elevation, 0.2, 0.3, 3e-3 * np.arange(101))
    theta, omega, alpha = loop_closure_alpha(robot, path.position, path.velocity, path.acceleration)
    result = run(robot, path, {})
    assert result.status == "ok" and result.alpha.shape == (101, 3)
    assert np.max(np.abs(result.theta - theta)) < THETA_TOL
    assert np.max(np.abs(result.omega - omega)) < OMEGA_TOL
    assert np.max(np.abs(result.alpha - alpha)) < ALPHA_TOL
    assert np.max(np.abs(alpha)) > 10.0
    assert np.allclose(result.omega[[0, -1]], 0.0, atol=1e-12)  # at rest at both ends


def test_alpha_on_the_constant_speed_paper_path(robot, paper_path):
    # a = 0: alpha is the velocity-squared part alone (the paper's path starts in motion, alpha finite)
    path = paper_path.head(40)
    _, _, alpha = loop_closure_alpha(robot, path.position, path.velocity, path.acceleration)
    result = run(robot, path, {})
    assert result.status == "ok" and np.max(np.abs(result.alpha - alpha)) < ALPHA_TOL
    assert np.max(np.abs(alpha)) > 1.0
    frame = result.to_frame()
    assert np.allclose(frame.alpha.to_numpy(), result.alpha.reshape(-1))


@pytest.mark.parametrize("overrides", [{"solver": "lstsq"}, {"solver": "linsolve"},
                                       {"orientation": "bryant123", "solver": "lu"}, {"orientation": "euler313", "solver": "lstsq"}])
def test_alpha_of_the_other_solvers_and_orientations(robot, overrides):
    # the same accelerations from every regular solve (euler313 lstsq: the minimum-norm solution of the
    # rank-62 system, exact arms as for omega)
    path = cycloidal_line(robot, 200.0, -20.0, 0.2, 0.3, 5e-3 * np.arange(61))
    _, _, alpha = loop_closure_alpha(robot, path.position, path.velocity, path.acceleration)
    result = run(robot, path, overrides)
    assert np.max(np.abs(result.alpha - alpha)) < ALPHA_TOL


class _CountingLapack:
    """Stands in for scipy.linalg.lapack in the solver module, counting the factorizations dgetrf."""

    def __init__(self, lapack, calls):
        self._lapack, self._calls = lapack, calls

    def __getattr__(self, name):
        return getattr(self._lapack, name)

    def dgetrf(self, *args, **kwargs):
        self._calls.append("dgetrf")
        return self._lapack.dgetrf(*args, **kwargs)


@pytest.mark.parametrize("solver", ["lu", "linsolve", "lstsq"])
def test_acceleration_solve_adds_no_factorization(robot, monkeypatch, solver):
    """Under position=integrate one factorization of C_qd per sample is all that is needed (the velocity
    solve's): counting every LAPACK dgetrf of the solver module and every numpy SVD / dense solve shows
    that the accelerations and the error estimates reuse it."""
    calls = []
    monkeypatch.setattr(mbs_solver, "lapack", _CountingLapack(mbs_solver.lapack, calls))
    for name in ("svd", "solve", "lstsq", "inv"):
        real = getattr(np.linalg, name)
        monkeypatch.setattr(np.linalg, name, lambda *a, _real=real, _name=name, **kw: (calls.append(_name),
                                                                                     _real(*a, **kw))[1])
    path = cycloidal_line(robot, 30.0, 10.0, 0.1, 0.2, 1e-2 * np.arange(21))
    result = run(robot, path, {"solver": solver, "position": "integrate"})
    assert len(calls) == path.n, calls
    assert np.all(np.isfinite(result.alpha)) and np.max(np.abs(result.alpha)) > 1.0
