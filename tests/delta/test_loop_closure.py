"""The closed-form reference against the study's check values, finite differences and forward kinematics."""

import math

import numpy as np
import pytest

from study.delta import kinematics as lc
from study.pipelines import loop_closure as loop_closure_pipeline
from study.pipelines import run_pipeline
from study.delta.trajectory import straight_line
from paper_values import OMEGA_0, OMEGA_0_ATOL, THETA_END_DEG, THETA_END_DEG_ATOL


def test_check_values_of_the_paper_path(robot, paper_path):
    theta = lc.inverse_kinematics(robot, paper_path.position)
    omega = lc.arm_rates(robot, paper_path.position, theta, paper_path.velocity)
    assert np.degrees(theta[-1]) == pytest.approx(THETA_END_DEG, abs=THETA_END_DEG_ATOL)
    assert omega[0] == pytest.approx(OMEGA_0, abs=OMEGA_0_ATOL)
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


# ---- accelerations ----

def random_rest_to_rest_paths(robot, count, seed):
    """Seeded rest-to-rest lines (random start inside the workspace, direction, law, distance, duration)
    that stay well inside the workspace: each as a function t -> (P, v, a) and its duration."""
    from study.delta.trajectory import REST_TO_REST_LAWS, Trajectory, motion_law
    rng = np.random.default_rng(seed)
    paths = []
    while len(paths) < count:
        p0 = lc.forward_kinematics(robot, rng.uniform(math.radians(-20), math.radians(40), 3))
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
        law = REST_TO_REST_LAWS[rng.integers(len(REST_TO_REST_LAWS))]
        D, T = rng.uniform(0.05, 0.2), rng.uniform(0.2, 0.4)

        def motion(t, p0=p0, u=u, law=law, D=D, T=T):
            s, ds, dds = motion_law(law, np.asarray(t) / T)
            return p0 + np.outer(D * s, u), np.outer(D / T * ds, u), np.outer(D / T**2 * dds, u)

        t = np.linspace(0.0, T, 201)
        trajectory = Trajectory(t, *motion(t))
        try:
            conditioning = lc.check_reachable(robot, trajectory)
        except Exception:
            continue
        if not conditioning.flagged:
            paths.append((law, T, motion))
    return paths


def reference_rates(robot, motion, t):
    P, v, a = motion(t)
    theta = lc.inverse_kinematics(robot, P)
    omega = lc.arm_rates(robot, P, theta, v)
    return theta, omega, lc.arm_accelerations(robot, P, theta, omega, v, a)


def test_arm_accelerations_match_finite_differences_of_omega_and_theta(robot):
    for law, T, motion in random_rest_to_rest_paths(robot, 24, seed=5):
        # Interior times away from the trapezoid's corners (alpha jumps there with the platform's a).
        t = np.linspace(0.02, 0.98, 49) * T
        if law == "trapezoid":
            t = t[np.min(np.abs(t[:, None] / T - np.array([1, 2]) / 3), axis=1) > 0.01]
        theta, omega, alpha = reference_rates(robot, motion, t)
        # Central differences of omega at h and 2h. Their truncation error is c h^2 (c = omega'''/6), so
        # FD(2h) - FD(h) = 3 c h^2: the error of FD(h) is a third of that difference (Richardson),
        # allowed twice over; roundoff of omega (relative 1e-15 for these well-conditioned paths) over 2h
        # adds 1e-15 |omega| / h.
        fd = {}
        for h in (1e-4, 2e-4):
            fd[h] = (reference_rates(robot, motion, t + h)[1] - reference_rates(robot, motion, t - h)[1]) / (2 * h)
        truncation = np.abs(fd[2e-4] - fd[1e-4]) / 3
        roundoff = 1e-15 * np.abs(omega).max() / 1e-4
        assert np.all(np.abs(alpha - fd[1e-4]) <= 2 * truncation + roundoff + 1e-12), law
        # And second differences of theta at h and 2h (truncation h^2 theta''''/12, Richardson again;
        # roundoff 4e-16 |theta| / h^2).
        fd2 = {}
        for h in (1e-3, 2e-3):
            fd2[h] = (reference_rates(robot, motion, t + h)[0] - 2 * theta
                      + reference_rates(robot, motion, t - h)[0]) / h**2
        truncation = np.abs(fd2[2e-3] - fd2[1e-3]) / 3
        roundoff = 4e-16 * np.abs(theta).max() / 1e-6
        assert np.all(np.abs(alpha - fd2[1e-3]) <= 2 * truncation + roundoff + 1e-9), law
        # Not vacuous: the accelerations are large compared with the allowance.
        assert np.abs(alpha).max() > 1.0


def test_constant_speed_line_has_finite_arm_accelerations(robot, paper_path):
    # P has a = 0 but the arms accelerate: alpha is the velocity-product term alone.
    result = loop_closure_pipeline.run(robot, paper_path, {})
    assert result.alpha.shape == (251, 3) and np.isfinite(result.alpha).all()
    h = 1e-3  # the path's own samples: central differences, error dt^2/6 |omega'''| (measured 2.3e-5
    # rad/s^2; peak |alpha| 4.1, so an error of 0.01 % of alpha, 4e-4, would fail)
    fd = (result.omega[2:] - result.omega[:-2]) / (2 * h)
    assert np.abs(fd - result.alpha[1:-1]).max() < 1e-4
    assert np.abs(result.alpha).max() > 1.0


def test_arm_accelerations_on_a_csv_path_follow_its_spline(robot, tmp_path):
    # A user's path: alpha from the spline's accelerations must be the derivative of omega from the
    # spline's velocities, piece by piece (the spline is C2; its jerk jumps at the knots, so samples whose
    # difference stencil spans a knot are left out).
    from study.delta.trajectory import from_csv, line
    exact = line(robot, "cycloidal", plan=1.0, elevation=-0.3, distance=0.15, duration=0.3, dt=5e-3)
    file = tmp_path / "user.csv"
    file.write_text("t,x,y,z\n" + "".join(f"{t!r},{x!r},{y!r},{z!r}\n" for t, (x, y, z)
                                          in zip(exact.t.tolist(), exact.position.tolist())))
    dt = 1e-5
    path = from_csv(str(file), dt=dt)
    result = loop_closure_pipeline.run(robot, path, {})
    k = np.arange(2, path.n - 2)
    knots = np.round(path.t[k] / 5e-3)
    clear = np.abs(path.t[k] - knots * 5e-3) > 2.5 * dt
    k = k[clear]
    fd1 = (result.omega[k + 1] - result.omega[k - 1]) / (2 * dt)
    fd2 = (result.omega[k + 2] - result.omega[k - 2]) / (4 * dt)
    truncation = np.abs(fd2 - fd1) / 3
    roundoff = 1e-15 * np.abs(result.omega).max() / dt
    assert np.all(np.abs(result.alpha[k] - fd1) <= 2 * truncation + roundoff + 1e-12)
    # ...and close to the exact path's: the spline's acceleration error (not-a-knot ends) is the bound.
    exact_alpha = loop_closure_pipeline.run(robot, exact, {}).alpha
    assert np.abs(result.alpha[::500] - exact_alpha).max() < 0.05 * np.abs(exact_alpha).max()


# ---- conditioning along the path ----

def test_condition_number_against_a_finite_difference_jacobian(robot):
    theta, P = random_reachable_points(robot, 20, seed=8)
    cond, serial, parallel = lc.conditioning(robot, P, theta)
    h = 1e-7  # m: central differences of the inverse kinematics, relative error ~ (h/L)^2 + 1e-16/h ~ 1e-9
    for k in range(len(P)):
        J = np.column_stack([(lc.inverse_kinematics(robot, P[k] + h * e) - lc.inverse_kinematics(robot, P[k] - h * e))
                             / (2 * h) for e in np.eye(3)])
        # cond moves by at most cond x the relative perturbation of J (~1e-9 x cond <= 1e-7 here)
        assert cond[k] == pytest.approx(np.linalg.cond(J), rel=1e-6)
        d = lc.forearm_vectors(robot, P[k], theta[k])
        tips = robot.arm_tips(theta[k])
        # serial margin: cosine between forearm d_i and the tip velocity direction (normal to arm, in the
        # chain plane), computed here from the arm vector rotated by 90 deg in that plane
        arm = tips - robot.a
        motion = np.cross(robot.e_t, arm) / robot.L
        cosine = np.abs(np.einsum("ij,ij->i", d, motion)) / np.linalg.norm(d, axis=1)
        assert serial[k] == pytest.approx(cosine, rel=1e-12)
        assert parallel[k] == pytest.approx(np.linalg.svd(d / robot.Lf, compute_uv=False)[-1], rel=1e-9)


def report_paths(robot):
    angles = [(plan, 45) for plan in range(0, 360, 5)]
    angles += [(plan, el) for el in (0, 20, 45, 70) for plan in range(0, 360, 15)]
    for plan, elevation in angles:
        yield plan, elevation, straight_line(robot, plan=math.radians(plan), elevation=math.radians(elevation))


def test_no_report_path_is_flagged(robot):
    worst = max(lc.check_reachable(robot, path).max_cond for *_, path in report_paths(robot))
    # measured 3.3 (plan 270, elevation 70); the flag is set 9x above it
    assert 2.0 < worst < lc.COND_FLAG


def test_path_near_the_boundary_is_flagged(robot):
    # The regression example: MuJoCo 93 % off with status ok, kappa 1.5e3 at the last sample.
    path = straight_line(robot, plan=math.radians(224.24), elevation=math.radians(41.1),
                         speed=1.933969846232269, duration=0.25)
    conditioning = lc.check_reachable(robot, path)
    assert conditioning.flagged and conditioning.at_index == path.n - 1
    assert conditioning.serial_chain == 3 and conditioning.serial_margin < 1e-3
    message = conditioning.message
    assert "ill-conditioned" in message and "t = 0.2500 s" in message and "\n" not in message
    assert lc.check_reachable(robot, path.head(200)).message == ""


@pytest.mark.parametrize("extra, outcome", [(1e-12, "refused"), (1e-9, "flagged")])
def test_near_singular_geometry_is_refused_or_flagged(robot, extra, outcome):
    import dataclasses
    from study.errors import UnreachableError
    gap = robot.R + robot.L - robot.r_eff
    Lf = gap + extra
    near = dataclasses.replace(robot, Lf=Lf, d1=0.05 * Lf, d2=0.95 * Lf)
    for path in (straight_line(near, speed=0.0, duration=0.01), straight_line(near, elevation=-math.pi / 2,
                                                                               duration=0.01)):
        if outcome == "refused":
            with pytest.raises(UnreachableError, match="too ill-conditioned") as info:
                lc.check_reachable(near, path)
            assert "\n" not in str(info.value)
        else:
            assert lc.check_reachable(near, path).flagged


def boundary_distance(robot, p0, u):
    """Distance (m) from p0 along the unit vector u to the workspace boundary, by bisection to roundoff."""
    lo, hi = 0.0, 3.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        inside = np.isfinite(lc.inverse_kinematics(robot, (p0 + mid * u)[None])).all()
        lo, hi = (mid, hi) if inside else (lo, mid)
    return lo


def test_paths_ending_close_to_the_boundary_are_never_silently_ok(robot):
    """Property over seeded random lines from random starts that end 1e-6..1e-9 m inside the boundary."""
    from study.errors import UnreachableError
    from study.delta.trajectory import direction
    rng = np.random.default_rng(21)
    outcomes = []
    for _ in range(30):
        p0 = lc.forward_kinematics(robot, rng.uniform(math.radians(-20), math.radians(40), 3))
        plan, elevation = rng.uniform(0, 2 * math.pi), rng.uniform(-1.2, 1.2)
        u = direction(plan, elevation)
        lo = boundary_distance(robot, p0, u)
        gap = 10 ** rng.uniform(-9, -6)
        path = straight_line(robot, plan=plan, elevation=elevation, speed=(lo - gap) / 0.1, duration=0.1,
                             start=p0)
        try:
            outcomes.append("flagged" if lc.check_reachable(robot, path).flagged else "ok")
        except UnreachableError:
            outcomes.append("refused")
    assert "ok" not in outcomes
    assert "flagged" in outcomes  # not every one refused: the flag does its share


def test_condition_limit_refuses_in_one_line(robot):
    from study.errors import UnreachableError
    path = straight_line(robot, plan=math.radians(224.24), elevation=math.radians(41.1),
                         speed=1.933969846232269, duration=0.25)
    with pytest.raises(UnreachableError, match="too ill-conditioned") as info:
        lc.check_reachable(robot, path, cond_limit=100.0)
    message = str(info.value)
    assert "t = 0.2500 s" in message and "chain 3" in message and "\n" not in message


# ---- the branch, defined geometrically ----

def test_inverse_kinematics_is_on_the_elbow_out_branch_everywhere(robot):
    # Seeded points over the whole reachable set, above the base plane too (~40 % of them).
    rng = np.random.default_rng(13)
    P = rng.uniform([-1.2, -1.2, -1.7], [1.2, 1.2, 0.8], size=(40_000, 3))
    P = P[(lc.discriminant(robot, P) > 0).all(axis=1)]
    assert len(P) > 5000 and np.mean(P[:, 2] >= 0) > 0.3
    theta = lc.inverse_kinematics(robot, P)
    # The cross-product form of the definition, from the geometry alone: knee b, joint a, lower end c.
    b = robot.a + robot.L * (np.cos(theta)[..., None] * robot.e_r - np.sin(theta)[..., None] * np.array([0, 0, 1.0]))
    c = P[:, None, :] + robot.r_eff * robot.e_r
    sigma = np.einsum("kij,ij->ki", np.cross(b - robot.a, c - robot.a), robot.e_t) / (robot.L * robot.Lf)
    assert sigma.min() > 0
    assert np.allclose(sigma, lc.branch_indicator(robot, P, theta), rtol=1e-9, atol=1e-13)
    # The other root of A cos + B sin + C = 0 (theta = atan2(B, A) -/+ arccos(-C / hypot(A, B))) is on
    # the other side; ours is atan2(B, A) + arccos(-C / hypot(A, B)).
    A, B, C = lc._loop_coefficients(robot, P)
    ours = np.arctan2(B, A) + np.arccos(-C / np.hypot(A, B))
    other = np.arctan2(B, A) - np.arccos(-C / np.hypot(A, B))
    assert np.abs(np.angle(np.exp(1j * (ours - theta)))).max() < 1e-7  # arccos loses digits near D = 0
    assert lc.branch_indicator(robot, P, other).max() < 0


def test_branch_is_continuous_through_the_base_plane(robot):
    # The "inner knee above the base plane" case: the knee farther from the axis switches root at z = 0.
    from study.delta.trajectory import Trajectory
    n, rho = 401, 0.7
    z = np.linspace(-0.1, 0.1, n)
    P = np.column_stack([np.full(n, rho * math.cos(math.radians(30))), np.full(n, rho * math.sin(math.radians(30))), z])
    t = np.linspace(0.0, 0.2, n)  # 1 m/s upward
    v = np.tile([0.0, 0.0, 1.0], (n, 1))
    path = Trajectory(t, P, v, np.zeros_like(P))
    # Above the base plane the robot library calls it unreachable, so every command refuses the path; the
    # closed form itself stays on one continuous root through z = 0 (run without the check).
    from study.errors import UnreachableError
    with pytest.raises(UnreachableError, match="above the base plane"):
        lc.check_reachable(robot, path, cond_flag=np.inf)
    result = loop_closure_pipeline.run(robot, path, {})
    step = np.abs(np.diff(result.theta, axis=0))
    # Consecutive samples move by the rates times dt (to first order; 1 % for the curvature over 0.5 ms).
    assert np.all(step <= 1.01 * np.maximum(np.abs(result.omega[1:]), np.abs(result.omega[:-1])) * 5e-4 + 1e-12)
    A, B, C = lc._loop_coefficients(robot, P)
    other = np.arctan2(B, A) - np.arccos(-C / np.hypot(A, B))
    outer = np.where(np.cos(other) > np.cos(result.theta), other, result.theta)
    # the rule not taken jumps from theta to -theta at z = 0: 2 x 45 deg for chains 2 and 3
    assert np.abs(np.angle(np.exp(1j * np.diff(outer, axis=0))))[:, 1:].max() > 1.5


def test_path_leaving_the_workspace_between_samples_is_refused(robot):
    from study.errors import UnreachableError
    from study.delta.trajectory import Trajectory, direction
    u = direction(math.radians(10), 0.0)
    lo = boundary_distance(robot, robot.home, u)
    # Out and back within one 10 ms interval: both samples 1 mm inside, the cubic through them peaks
    # (v0 - v1) h / 8 = 2 mm further out, 1 mm beyond the boundary.
    p = robot.home + (lo - 1e-3) * u
    V = 0.8
    path = Trajectory(np.array([0.0, 0.01]), np.array([p, p]), np.array([V * u, -V * u]), np.zeros((2, 3)))
    with pytest.raises(UnreachableError, match="between t = 0.0000 and 0.0100 s") as info:
        lc.check_reachable(robot, path)
    assert "branch change" in str(info.value) and "\n" not in str(info.value)
    # The same samples at rest are fine (flagged: 1 mm from the boundary)
    assert lc.check_reachable(robot, Trajectory(path.t, path.position, 0 * path.velocity, path.acceleration)).flagged


def _extended(robot, P, v, a):
    """The same closed form evaluated in numpy's extended longdouble (80-bit on x86: 64-bit mantissa)."""
    P, v, a = (np.asarray(x, dtype=np.longdouble) for x in (P, v, a))
    theta = lc.inverse_kinematics(robot, P)
    omega = lc.arm_rates(robot, P, theta, v)
    return theta, omega, lc.arm_accelerations(robot, P, theta, omega, v, a)


@pytest.mark.skipif(np.finfo(np.longdouble).eps > 1e-18, reason="longdouble is not extended precision here")
def test_the_reference_keeps_its_cond_scaled_promise_against_an_extended_evaluation(robot):
    """Seeded lines from home ending 1e-1 to 1e-9 m short of the boundary, cycloidal: the float64 closed
    form against its own 80-bit evaluation, within the promise at the path's cond (loop_closure's
    REFERENCE_ACCURACY), and the fixed bounds alone are broken on some of them (why the promise scales)."""
    from study.delta.trajectory import Trajectory, direction
    from study.errors import UnreachableError
    from study.pipelines.loop_closure import REFERENCE_ACCURACY
    rng = np.random.default_rng(5)
    worst_cond, fixed_broken, checked = 0.0, 0, 0
    for _ in range(60):
        u = direction(rng.uniform(0.0, 2.0 * math.pi), rng.uniform(-1.4, 1.4))
        distance = boundary_distance(robot, robot.home, u) - 10.0 ** rng.uniform(-9.0, -1.0)
        if distance <= 0.01:
            continue
        duration = rng.uniform(0.05, 0.5)
        t = np.linspace(0.0, duration, 51)
        s = t / duration
        S = distance * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
        S_dot = distance / duration * (1 - np.cos(2 * np.pi * s))
        S_ddot = distance / duration**2 * 2 * np.pi * np.sin(2 * np.pi * s)
        path = Trajectory(t, robot.home + S[:, None] * u, S_dot[:, None] * u, S_ddot[:, None] * u)
        try:
            result = run_pipeline("loop-closure", robot, path)
        except UnreachableError:
            continue
        checked += 1
        cond = float(np.max(result.extra["path_cond"]))
        worst_cond = max(worst_cond, cond)
        exact = _extended(robot, path.position, path.velocity, path.acceleration)
        for name, ours, ref in zip(("theta", "omega", "alpha"), (result.theta, result.omega, result.alpha), exact):
            error = np.max(np.abs(ours - ref).astype(float), axis=0)
            peak = np.max(np.abs(ref).astype(float), axis=0)
            bound = REFERENCE_ACCURACY.bound(name, cond, peak)
            assert np.all(error <= bound), (name, cond, error, bound)
            fixed = getattr(REFERENCE_ACCURACY, "abs_" + name)
            fixed_broken += bool(np.any(error > fixed))
    assert checked >= 30 and worst_cond > 1e3
    assert fixed_broken > 0
