"""The reference torques against two independent checks: the power balance along seeded rest-to-rest paths
(energy from the bodies' positions only, differentiated numerically) and the static torques as the gradient
of the potential energy through the mechanism (forward kinematics)."""

import dataclasses
import math

import numpy as np
import pytest

from study.delta import dynamics
from study.delta import kinematics as lc
from study.errors import UnreachableError
from study.delta.robot import E_Z, Inertia
from study.delta.trajectory import Trajectory


# ---- an analytic cycloidal rest-to-rest line, P(t), V(t), A(t) at any t ----
def cycloid(start, unit, distance, duration):
    def at(t):
        tau = np.asarray(t, dtype=float) / duration
        s = distance * (tau - np.sin(2 * math.pi * tau) / (2 * math.pi))
        ds = distance / duration * (1 - np.cos(2 * math.pi * tau))
        dds = distance / duration**2 * 2 * math.pi * np.sin(2 * math.pi * tau)
        return (start + s[..., None] * unit, ds[..., None] * unit, dds[..., None] * unit)
    return at


def random_mass_model(rng, robot):
    """Masses drawn at random, so that every body's term is exercised with its own weight."""
    m_arm, com = rng.uniform(0.2, 2.0), rng.uniform(0.02, 0.3)
    return dataclasses.replace(robot, inertia=Inertia(
        gravity=rng.uniform(5.0, 12.0), arm_mass=m_arm, arm_com=com,
        arm_inertia=m_arm * com**2 + rng.uniform(0.0, 0.05), forearm_mass=rng.uniform(0.05, 0.5),
        rod_mass=rng.uniform(0.0, 0.1), platform_mass=rng.uniform(0.1, 3.0)))


def random_paths(robot, count, seed):
    """Seeded reachable cycloidal lines from random starts, in random directions."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        start = lc.forward_kinematics(robot, rng.uniform(math.radians(-20), math.radians(40), 3))
        unit = rng.standard_normal(3)
        unit /= np.linalg.norm(unit)
        duration = rng.uniform(0.15, 0.4)
        at = cycloid(start, unit, rng.uniform(0.05, 0.2), duration)
        t = np.linspace(0.0, duration, 41)
        try:
            lc.check_reachable(robot, Trajectory(t, *at(t)))
        except UnreachableError:
            continue
        out.append((random_mass_model(rng, robot), at, duration))
    return out


# ---- energy of the mechanism from the bodies' positions alone (no torque code, no Jacobians) ----
def body_points(robot, P):
    """Positions along the path: arm centres of mass (n,3,3), forearm ends b, c (n,3,2,3), rod ends."""
    theta = lc.inverse_kinematics(robot, P)
    c_arm = robot.inertia.arm_com
    com = robot.a + c_arm * (np.cos(theta)[..., None] * robot.e_r - np.sin(theta)[..., None] * E_Z)
    b = np.array([robot.upper_joints(th) for th in theta])
    c = np.array([robot.lower_joints(p) for p in P])
    rods = [b + (d / robot.Lf) * (c - b) for d in (robot.d1, robot.d2)]  # s_ij, t_ij: (n, 3, 2, 3)
    return theta, com, b, c, rods


def energy(robot, at, t, h=1e-6, rods=True):
    """Kinetic + potential energy (J) at times t; velocities by central differences of positions (step h,
    error ~ h^2 x''' + eps |x| / h ~ 1e-10 m/s)."""
    (Pm, _, _), (P0, _, _), (Pp, _, _) = at(t - h), at(t), at(t + h)
    theta_m, _, b_m, c_m, rods_m = body_points(robot, Pm)
    theta_p, _, b_p, c_p, rods_p = body_points(robot, Pp)
    _, com, b, c, rod_ends = body_points(robot, P0)
    rate = lambda x_p, x_m: (x_p - x_m) / (2 * h)  # noqa: E731
    omega, v_b, v_c, V = rate(theta_p, theta_m), rate(b_p, b_m), rate(c_p, c_m), rate(Pp, Pm)
    v_rods = [rate(p, m) for p, m in zip(rods_p, rods_m, strict=True)]
    I = robot.inertia
    sq = lambda x: np.sum(x * x, axis=-1)  # noqa: E731
    # uniform slender rod with end velocities v1, v2: T = m/6 (v1^2 + v1.v2 + v2^2) (exact, no axial inertia)
    slender = lambda m, v1, v2: m / 6.0 * (sq(v1) + np.sum(v1 * v2, axis=-1) + sq(v2))  # noqa: E731
    T = 0.5 * I.arm_inertia * np.sum(omega**2, axis=-1)
    T += np.sum(slender(I.forearm_mass, v_b, v_c), axis=(-1, -2))
    T += 0.5 * I.platform_mass * sq(V)
    g = I.gravity
    U = g * I.arm_mass * np.sum(com[..., 2], axis=-1)
    U += g * I.forearm_mass * np.sum(0.5 * (b + c)[..., 2], axis=(-1, -2))
    U += g * I.platform_mass * P0[..., 2]
    if rods:
        for x, v in zip(rod_ends, v_rods, strict=True):
            # the rod between forearm 1 and forearm 2 of a chain, ends x[:, :, 0] and x[:, :, 1]
            T += np.sum(slender(I.rod_mass, v[:, :, 0], v[:, :, 1]), axis=-1)
            U += g * I.rod_mass * np.sum(0.5 * (x[:, :, 0, 2] + x[:, :, 1, 2]), axis=-1)
    return T + U


def torques_along(robot, at, t, rods=True):
    P, V, A = at(t)
    theta = lc.inverse_kinematics(robot, P)
    omega = lc.arm_rates(robot, P, theta, V)
    alpha = lc.arm_accelerations(robot, P, theta, omega, V, A)
    return dynamics.reference_torques(robot, P, V, A, theta, omega, alpha, rods=rods), omega


@pytest.mark.parametrize("rods", [True, False])
def test_power_balance_on_seeded_rest_to_rest_paths(robot, rods):
    for robot_m, at, duration in random_paths(robot, 8, seed=12 + rods):
        t = np.linspace(0.03, 0.97, 15) * duration
        result, omega = torques_along(robot_m, at, t, rods=rods)
        power = np.sum(result.tau * omega, axis=-1)
        # dE/dt by central differences at two steps; their difference is 3/4 of the error of the coarser
        # one (Richardson, error ~ delta^2 E'''), so 2 |D(delta) - D(2 delta)| bounds the finer one's error
        # with room; the floor is the noise of E (~1e-10 J from the inner differences) over delta.
        delta = 1e-4
        fine = (energy(robot_m, at, t + delta, rods=rods) - energy(robot_m, at, t - delta, rods=rods)) / (2 * delta)
        coarse = (energy(robot_m, at, t + 2 * delta, rods=rods)
                  - energy(robot_m, at, t - 2 * delta, rods=rods)) / (4 * delta)
        tolerance = 2 * np.abs(fine - coarse) + 1e-5
        assert np.all(np.abs(power - fine) <= tolerance), np.abs(power - fine).max()
        # and the check is not vacuous: the power is far above its tolerance
        assert np.abs(power).max() > 1e3 * tolerance.max()


def potential(robot, theta):
    """Potential energy (J) with the platform placed by forward kinematics."""
    P = lc.forward_kinematics(robot, theta)
    _, com, b, c, rods = body_points(robot, P[None])
    I = robot.inertia
    U = I.arm_mass * com[0, :, 2].sum() + I.forearm_mass * (0.5 * (b + c))[0, ..., 2].sum()
    # each rod's centre of mass is the middle of its two ends x[:, i, 0] and x[:, i, 1]
    U += I.rod_mass * sum(0.5 * x[0, ..., 2].sum() for x in rods) + I.platform_mass * P[2]
    return I.gravity * U


def test_static_torques_are_the_gradient_of_the_potential(robot):
    rng = np.random.default_rng(7)
    for _ in range(20):
        robot_m = random_mass_model(rng, robot)
        theta = rng.uniform(math.radians(-30), math.radians(50), 3)
        P = lc.forward_kinematics(robot_m, theta)
        zero = np.zeros((1, 3))
        result = dynamics.reference_torques(robot_m, P[None], zero, zero, theta[None], zero, zero)
        h = 1e-6
        grad = np.array([(potential(robot_m, theta + h * e) - potential(robot_m, theta - h * e)) / (2 * h)
                         for e in np.eye(3)])
        # central differences: truncation h^2 U''' / 6 ~ 1e-11, roundoff eps |U| / h ~ 3e-9 N m (|U| ~ 30 J)
        assert result.tau[0] == pytest.approx(grad, abs=1e-7)
        assert np.abs(result.tau - result.gravity).max() == 0.0  # at rest only gravity acts


def test_arm_accelerations_match_differences_of_the_closed_form_rates(robot):
    for robot_m, at, duration in random_paths(robot, 4, seed=3):
        t = np.linspace(0.05, 0.95, 9) * duration
        P, V, A = at(t)
        theta = lc.inverse_kinematics(robot_m, P)
        alpha = lc.arm_accelerations(robot_m, P, theta, lc.arm_rates(robot_m, P, theta, V), V, A)
        h = 1e-5

        def omega(s):
            Ps, Vs, _ = at(s)
            return lc.arm_rates(robot_m, Ps, lc.inverse_kinematics(robot_m, Ps), Vs)
        fd = (omega(t + h) - omega(t - h)) / (2 * h)
        # truncation h^2 omega''' / 6 with omega''' ~ alpha (2 pi / T)^2 ~ 1e5 rad/s^4: ~2e-6 rad/s^2
        assert np.abs(alpha - fd).max() < 1e-4
        assert np.abs(alpha).max() > 1.0


def test_parts_add_up_and_torques_are_linear_in_the_masses(robot):
    robot_m, at, duration = random_paths(robot, 1, seed=5)[0]
    t = np.linspace(0.0, duration, 21)
    full, _ = torques_along(robot_m, at, t)
    assert np.allclose(full.gravity + full.inertia + full.velocity, full.tau, rtol=0, atol=1e-12)
    # the rods' contribution equals the torques of a robot with only the rods' mass (linear in masses)
    no_rods, _ = torques_along(robot_m, at, t, rods=False)
    zero = {k: 0.0 for k in ("arm_mass", "arm_com", "arm_inertia", "forearm_mass", "platform_mass")}
    only_rods = dataclasses.replace(robot_m, inertia=dataclasses.replace(robot_m.inertia, **zero))
    rods_alone, _ = torques_along(only_rods, at, t)
    assert np.abs(full.tau - no_rods.tau - rods_alone.tau).max() < 1e-12 * np.abs(full.tau).max()
    assert np.abs(rods_alone.tau).max() > 0.0
    assert full.closure.max() < 1e-10  # consistent inputs close the loop to second order


def test_shares_add_up_on_the_paper_path(robot, paper_path):
    P, V, A = paper_path.position, paper_path.velocity, paper_path.acceleration
    theta = lc.inverse_kinematics(robot, P)
    omega = lc.arm_rates(robot, P, theta, V)
    alpha = lc.arm_accelerations(robot, P, theta, omega, V, A)
    result = dynamics.reference_torques(robot, P, V, A, theta, omega, alpha)
    # A = 0 on the constant-speed line, but omega changes along it: inertia and velocity parts are both
    # nonzero (the platform's G alpha and A - G alpha cancel); the three shares add up to one.
    shares = result.shares()
    assert sum(shares.values()) == pytest.approx(np.ones(3), abs=1e-12)
    assert np.all(shares["inertia"] > 0) and np.all(shares["velocity"] > 0)


def test_robot_without_mass_model_is_refused(robot):
    from study.errors import ParameterError
    bare = dataclasses.replace(robot, inertia=None)
    zero = np.zeros((1, 3))
    with pytest.raises(ParameterError, match=r"no \[inertia\] section"):
        dynamics.reference_torques(bare, robot.home[None], zero, zero, zero, zero, zero)


# ---- the mass model in the robot file ----
def robot_file(tmp_path, old="", new=""):
    from study.paths import DEFAULT_ROBOT
    text = DEFAULT_ROBOT.read_text()
    assert old in text
    path = tmp_path / "robot.toml"
    path.write_text(text.replace(old, new))
    return path


def test_mass_model_is_read_in_si_and_written_to_manifests(robot, tmp_path):
    I = robot.inertia
    # the study's assumed D3S-800 values
    assert (I.gravity, I.arm_mass, I.arm_com, I.arm_inertia, I.forearm_mass, I.rod_mass, I.platform_mass) == (
        9.81, 1.2, 0.15, 0.06, 0.18, 0.02, 0.6)
    assert robot.to_dict()["inertia"]["platform_mass"] == 0.6
    from study.delta.robot import load_robot
    mm = load_robot(robot_file(tmp_path, 'value = 0.15, unit = "m"', 'value = 150, unit = "mm"'))
    assert mm.inertia.arm_com == pytest.approx(0.15, rel=1e-15)
    start = robot_file(tmp_path).read_text().index("[inertia]")
    bare = tmp_path / "bare.toml"
    bare.write_text(robot_file(tmp_path).read_text()[:start])
    assert load_robot(bare).inertia is None and load_robot(bare).to_dict()["inertia"] is None


@pytest.mark.parametrize("old, new, match", [
    ("value = 1.2,", "value = -1.2,", "arm_mass must be a finite number >= 0 in kg"),
    ("value = 9.81,", "value = nan,", "gravity value must be finite"),
    ("value = 0.06,", "value = 0.02,", "below arm_mass \\* arm_com\\^2"),
    ('unit = "kg m^2"', 'unit = "g cm^2"', "arm_inertia has unit 'g cm\\^2'"),
    ("rod_mass      = {", "rod_mass_typo = {", "missing key 'rod_mass'"),
    ("value = 0.6,", "value = [0.6, 0.1],", "platform_mass must be one number"),
])
def test_bad_mass_model_is_a_one_line_error(tmp_path, old, new, match):
    from study.errors import ParameterError
    from study.delta.robot import load_robot
    with pytest.raises(ParameterError, match=match) as info:
        load_robot(robot_file(tmp_path, old, new))
    assert "\n" not in str(info.value)


def test_payload_adds_to_the_platform(robot):
    from study.errors import ParameterError
    from study.delta.robot import with_payload
    heavy = with_payload(robot, 2.0)
    assert heavy.inertia.platform_mass == pytest.approx(robot.inertia.platform_mass + 2.0)
    assert heavy.inertia.arm_mass == robot.inertia.arm_mass and heavy.L == robot.L
    for bad in (-0.1, math.inf, "2"):
        with pytest.raises(ParameterError, match="payload must be a finite mass >= 0"):
            with_payload(robot, bad)
    with pytest.raises(ParameterError, match=r"no \[inertia\] section"):
        with_payload(dataclasses.replace(robot, inertia=None), 1.0)
