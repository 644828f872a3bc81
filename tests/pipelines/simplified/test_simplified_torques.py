"""Torques of the simplified model with masses (``study.pipelines.simplified.dynamics``): the mass matrix against
the kinetic energy, the generalised forces against Lagrange's equations (finite differences), the arm
torques against the closed-form reference on seeded paths (rods lumped and ignored), the multipliers
against a dense solve of the whole system, and the torque status."""

import dataclasses
import math

import numpy as np
import pytest

from study.delta import kinematics as lc
from study.delta.dynamics import platform_jacobian, reference_torques
from study.errors import VariantError
from study.pipelines.simplified import dynamics as dyn
from study.pipelines.simplified import model as mbs
from study.pipelines.simplified.pipeline import SPEC, run
from study.pipelines.simplified.rotations import matrix_from_angles
from study.pipelines.simplified.solver import Options, solve_trajectory
from study.delta.trajectory import PathSpec, direction, straight_line

#: The stated accuracy figure for rod_mass=lumped (and rod_mass=ignored against the reference without rods).
TAU_REL = 1e-6


def _vee(S):
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def kinetic_energy(model, masses, q, qdot, h=1e-6):
    """T (J) of the 11 bodies from their point velocities: A_dot by central differences of the rotation
    matrices along the angle rates (step h: truncation ~h^2 |qdot|^3 ~ 1e-12, roundoff ~eps/h ~ 1e-10
    relative), v_c = R_dot + A_dot u_c, omega = vee(A_dot A^T). No Jacobian or G matrix involved."""
    T = 0.0
    for b in range(mbs.N_BODIES):
        seq = model.sequences[b]
        ang, rate = q[6 * b + 3: 6 * b + 6], qdot[6 * b + 3: 6 * b + 6]
        A = matrix_from_angles(seq, ang)
        A_dot = (matrix_from_angles(seq, ang + h * rate) - matrix_from_angles(seq, ang - h * rate)) / (2 * h)
        v_c = qdot[6 * b: 6 * b + 3] + A_dot @ masses.com[b]
        omega = _vee(A_dot @ A.T)
        T += 0.5 * masses.mass[b] * v_c @ v_c + 0.5 * omega @ (A @ masses.inertia[b] @ A.T) @ omega
    return T


def potential(model, masses, q):
    """sum m g z of the centres of mass (J), from the rotation matrices directly."""
    z = [q[6 * b + 2] + (matrix_from_angles(model.sequences[b], q[6 * b + 3: 6 * b + 6]) @ masses.com[b])[2]
         for b in range(mbs.N_BODIES)]
    return masses.gravity * float(np.dot(masses.mass, z))


@pytest.fixture(scope="module")
def setup(robot):
    model = mbs.build_model(robot)
    rng = np.random.default_rng(1201)
    # a generic configuration off the constraint manifold: M, Q_v and Q_e are defined everywhere
    q = model.q0 + rng.normal(scale=0.2, size=mbs.N_COORDINATES)
    return model, dyn.build_mass_model(model, robot.inertia, "lumped"), q, rng


def test_mass_matrix_is_the_kinetic_energy(setup):
    model, masses, q, rng = setup
    M = dyn.mass_matrix(model, masses, q)
    assert np.allclose(M, M.T, atol=1e-14)
    for _ in range(20):
        qdot = rng.normal(size=mbs.N_COORDINATES)
        T = kinetic_energy(model, masses, q, qdot)
        # the finite-difference A_dot: ~1e-9 relative (kinetic_energy's docstring)
        assert 0.5 * qdot @ M @ qdot == pytest.approx(T, rel=1e-8)


def test_generalised_forces_satisfy_lagrange(setup):
    """r = Q_e + Q_v - M qddot against Lagrange: Q_v = -M_dot qdot + dT/dq, Q_e = -dV/dq, with M_dot and
    the derivatives of T = 1/2 qdot^T M qdot and V by central differences (h = 1e-6: truncation ~1e-12,
    roundoff ~eps |M| / h ~ 1e-10 of |M|, tolerance 1e-7 of max |r|)."""
    model, masses, q, rng = setup
    qdot, qddot = rng.normal(size=(2, mbs.N_COORDINATES))
    h = 1e-6
    M = lambda x: dyn.mass_matrix(model, masses, x)  # noqa: E731
    M_dot = (M(q + h * qdot) - M(q - h * qdot)) / (2 * h)
    dT, dV = np.zeros(mbs.N_COORDINATES), np.zeros(mbs.N_COORDINATES)
    for j in range(mbs.N_COORDINATES):
        e = np.zeros(mbs.N_COORDINATES)
        e[j] = h
        dT[j] = 0.5 * qdot @ ((M(q + e) - M(q - e)) / (2 * h)) @ qdot
        dV[j] = (potential(model, masses, q + e) - potential(model, masses, q - e)) / (2 * h)
    expected = -M(q) @ qddot - M_dot @ qdot + dT - dV
    r = dyn.generalised_forces(model, masses, q[None], qdot[None], qddot[None])[0]
    assert np.max(np.abs(r - expected)) <= 1e-7 * np.max(np.abs(expected))
    # gravity alone (at rest) is -dV/dq
    r0 = dyn.generalised_forces(model, masses, q[None], 0 * q[None], 0 * q[None])[0]
    assert np.max(np.abs(r0 + dV)) <= 1e-7 * np.max(np.abs(dV))


def random_paths(robot, seed, count):
    """Seeded cycloidal lines (0.2 m in 0.25 s from home, random plan and elevation) and one
    pick-and-place cycle in a random plan direction; every 2 ms (the accuracy does not depend on dt)."""
    rng = np.random.default_rng(seed)
    specs = [PathSpec(law="cycloidal", distance=0.2, duration=0.25, dt=2e-3,
                      plan=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-30, 80)))
             for _ in range(count)]
    specs.append(PathSpec(kind="cycle", law="cycloidal", plan=float(rng.uniform(0, 360)), duration=0.5,
                          dt=2e-3))
    return [s.trajectory(robot) for s in specs]


def reference(robot, trajectory, rods):
    P, V, A = trajectory.position, trajectory.velocity, trajectory.acceleration
    theta = np.unwrap(lc.inverse_kinematics(robot, P), axis=0)
    omega = lc.arm_rates(robot, P, theta, V)
    alpha = lc.arm_accelerations(robot, P, theta, omega, V, A)
    return reference_torques(robot, P, V, A, theta, omega, alpha, rods=rods).tau


@pytest.mark.parametrize("variant, seed, count", [({}, 77, 3), ({"orientation": "bryant123", "solver": "lu"}, 78, 2),
                                                  ({"solver": "lstsq"}, 79, 1)],
                         ids=["default", "bryant123", "lstsq"])
def test_torques_match_the_reference(robot, variant, seed, count):
    # rod_mass=lumped against the reference with rods, rod_mass=ignored against the reference without: both exact
    paths = random_paths(robot, seed=seed, count=count)
    for trajectory in paths:
        for rods, with_rods in (("lumped", True), ("ignored", False)):
            result = run(robot, trajectory, SPEC.resolve({**variant, "rod_mass": rods}))
            assert result.status == "ok", result.message
            tau = reference(robot, trajectory, with_rods)
            error = np.max(np.abs(result.tau - tau), axis=0) / np.max(np.abs(tau), axis=0)
            assert np.all(error <= TAU_REL), (rods, error)
            # and the state's own error estimate is far inside the accuracy it promises
            peak = np.max(np.abs(result.tau), axis=0)
            assert np.all(result.extra["predicted_tau_error"] <= 1e-3 * TAU_REL * peak)


def test_ignoring_the_rods_changes_the_torques(robot):
    # the simplification as it stands is measurably different (a few % of peak): the variant does something
    trajectory = random_paths(robot, seed=5, count=0)[0]
    tau = reference(robot, trajectory, True)
    ignored = run(robot, trajectory, SPEC.resolve({"rod_mass": "ignored"})).tau
    share = np.max(np.abs(ignored - tau), axis=0) / np.max(np.abs(tau), axis=0)
    assert np.all(share > 1e-3)


@pytest.fixture(scope="module")
def solved(robot):
    trajectory = random_paths(robot, seed=9, count=1)[0]
    model = mbs.build_model(robot, P0=trajectory.position[0])
    return model, trajectory, solve_trajectory(model, trajectory, velocity_jacobian=True)


def test_velocity_jacobian_of_the_solver(solved):
    # X = dq_d/dv from the solver's LU: reproduces the velocity solve, and a fresh LU gives the same X
    model, trajectory, solution = solved
    X = solution.velocity_jacobian
    qdot_d = np.einsum("nck,nk->nc", X, trajectory.velocity)
    scale = np.max(np.abs(solution.qdot))
    assert np.max(np.abs(qdot_d - solution.qdot[:, mbs.DEPENDENT])) <= 1e-12 * scale
    fresh = dyn.velocity_jacobians(model, solution.q[::10])
    assert np.max(np.abs(fresh - X[::10])) <= 1e-12 * np.max(np.abs(X))


def test_arm_transverse_inertia_does_not_matter(robot, solved):
    # the arm turns about its fixed axis only: its transverse inertia loads the revolute joint, not the motor
    model, _, solution = solved
    taus = [dyn.torques(model, dyn.build_mass_model(model, robot.inertia, arm_transverse=value),
                        solution.q, solution.qdot, solution.qddot, X=solution.velocity_jacobian).tau
            for value in (0.0, 0.05, 3.0)]
    scale = np.max(np.abs(taus[0]))
    assert np.max(np.abs(taus[1] - taus[0])) <= 1e-12 * scale
    assert np.max(np.abs(taus[2] - taus[0])) <= 1e-12 * scale


def test_multipliers_of_the_whole_system(robot, solved):
    """A dense LU of the 66 x 66 C_q^T: the driving multipliers are -F of the factorization route, and the
    spin FLARM rows carry no torque (the spin has neither inertia nor load)."""
    model, _, solution = solved
    masses = dyn.build_mass_model(model, robot.inertia)
    result = dyn.torques(model, masses, solution.q, solution.qdot, solution.qddot, X=solution.velocity_jacobian)
    for k in (0, len(solution.q) // 3, len(solution.q) - 1):
        lam = dyn.multipliers(model, masses, solution.q[k], solution.qdot[k], solution.qddot[k])
        size = np.max(np.abs(lam.values))
        assert lam.residual <= 1e-12 * size
        # roundoff of two different factorizations of a matrix with cond ~1e2: 1e-12 of the multipliers
        assert np.max(np.abs(lam.of("driving") + result.driving_force[k])) <= 1e-12 * size
        assert np.max(np.abs(lam.of("flarm"))) <= 1e-12 * size


def test_fallback_without_solver_jacobians(robot, solved):
    # a solver that does not record X (e.g. a compiled one) gets the same torques from a fresh LU
    model, _, solution = solved
    masses = dyn.build_mass_model(model, robot.inertia)
    a = dyn.torques(model, masses, solution.q, solution.qdot, solution.qddot, X=solution.velocity_jacobian).tau
    b = dyn.torques(model, masses, solution.q[:20], solution.qdot[:20], solution.qddot[:20]).tau
    assert np.max(np.abs(a[:20] - b)) <= 1e-12 * np.max(np.abs(a))


def test_static_torques_balance_the_driving_force(robot, solved):
    # at rest (the path's first sample) tau = G^T F with G = dV/domega of the closed form, F = the weight
    # carried at the platform: an independent Jacobian
    model, trajectory, solution = solved
    masses = dyn.build_mass_model(model, robot.inertia)
    zero = np.zeros_like(solution.q[:1])
    result = dyn.torques(model, masses, solution.q[:1], zero, zero)
    theta = lc.inverse_kinematics(robot, trajectory.position[:1])
    G = platform_jacobian(robot, trajectory.position[:1], theta)
    assert np.allclose(result.tau[0], G[0].T @ result.driving_force[0], rtol=1e-10, atol=0)


def test_torque_status_and_variants(robot):
    trajectory = random_paths(robot, seed=3, count=0)[0]
    # a stated accuracy no computation meets: ill-conditioned, the message names the torque
    strict = run(robot, trajectory, SPEC.resolve({}), Options(rel_tau=1e-18))
    assert strict.status == "ill-conditioned" and "tau" in strict.message
    assert strict.options["rel_tau"] == 1e-18
    with pytest.raises(VariantError, match="rod_mass"):
        SPEC.resolve({"rod_mass": "massless"})
    # a robot without a mass model: no torques, the kinematics as before
    bare = run(dataclasses.replace(robot, inertia=None), trajectory, SPEC.resolve({}))
    assert bare.tau is None and bare.status == "ok" and "predicted_tau_error" not in bare.extra
    assert SPEC.stated_accuracy(SPEC.resolve({})).rel_tau == TAU_REL
    assert SPEC.stated_accuracy(SPEC.resolve({"rod_mass": "ignored"})).rel_tau is None
    assert math.isfinite(float(np.max(strict.tau)))


def line_near_boundary(robot, plan_deg, elevation_deg, gap, length=0.02, n=11):
    """A line of ``length`` m at 1 m/s from home's direction whose end is ``gap`` m inside the workspace
    boundary (first chain's discriminant turning negative, found by bisection)."""
    u = direction(math.radians(plan_deg), math.radians(elevation_deg))
    reachable = lambda s: np.min(lc.discriminant(robot, robot.home + s * u)) > 0.0  # noqa: E731
    low, high = 0.0, 0.05
    while reachable(high):
        low, high = high, 2.0 * high
    for _ in range(100):
        low, high = ((low + high) / 2, high) if reachable((low + high) / 2) else (low, (low + high) / 2)
    start = robot.home + (low - gap - length) * u
    return straight_line(robot, math.radians(plan_deg), math.radians(elevation_deg), speed=1.0,
                         duration=length, dt=length / (n - 1), start=start)


@pytest.mark.parametrize("plan, elevation", [(224.24, 41.1), (120, 10)])
def test_the_torque_estimate_predicts_the_measured_error(robot, plan, elevation):
    """Near the boundary (1e-6 and 1e-8 m inside) the torque error is well above roundoff (~1e-5 and
    ~1e-3 of peak); the first-order estimate is within a factor 1.5 of it (measured: 0.95 to 1.25)
    wherever it exceeds 1e-9 of peak, and the status is not ok."""
    for gap in (1e-6, 1e-8):
        path = line_near_boundary(robot, plan, elevation, gap)
        result = run(robot, path, SPEC.resolve({}))
        tau = reference(robot, path, True)
        peak = np.max(np.abs(tau), axis=0)
        measured = np.abs(result.tau - tau)
        large = measured > 1e-9 * peak
        assert np.max(measured / peak) > TAU_REL and result.status == "ill-conditioned"
        ratio = result.extra["predicted_tau_error"][large] / measured[large]
        assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), (gap, ratio.min(), ratio.max())
