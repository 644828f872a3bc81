"""Pipeline ``exudyn``: the typical Delta model in Exudyn against the loop-closure reference.

Paths are short (0.05 s = 51 samples at dt = 1 ms) to keep the file fast; the paper's full path runs once.
"""

import dataclasses
import gc
import math
import weakref

import numpy as np
import pytest

from study.pipelines.exudyn import pipeline as exudyn_delta
from study.pipelines.exudyn.model import HermitePath, Options, initial_states
from study.errors import SolverError
from study.delta.kinematics import arm_rates, inverse_kinematics
from study.pipelines import describe_pipeline, run_pipeline
from study.delta.trajectory import Trajectory, straight_line
from paper_values import OMEGA_0
from reference_paths import cycloidal_line

# The acceptance thresholds at dt = 1 ms (measured: ~1e-10 rad and ~1e-10 rad/s at worst).
THETA_TOL = 1e-8  # rad
OMEGA_TOL = 1e-6  # rad/s

PATHS = [(0, -30), (30, 0), (45, 45), (150, 80), (270, 20)]  # (plan, elevation) in deg
TYPICAL = {"rods": "true", "velocity": "projected", "drive": "platform"}
RAW = {"rods": "true", "velocity": "raw", "drive": "platform"}
ALPHA_TOL = 1e-5  # rad/s^2, the stated figure for the projected accelerations (measured ~1e-8)


def _reference(robot, trajectory):
    theta = inverse_kinematics(robot, trajectory.position)
    return theta, arm_rates(robot, trajectory.position, theta, trajectory.velocity)


def _short(robot, plan_deg, elevation_deg, duration=0.05, dt=1e-3):
    return straight_line(robot, plan=math.radians(plan_deg), elevation=math.radians(elevation_deg),
                         duration=duration, dt=dt)


@pytest.mark.parametrize("rods", ["true", "false"])
@pytest.mark.parametrize("plan,elevation", PATHS)
def test_matches_loop_closure_on_short_paths(robot, rods, plan, elevation):
    trajectory = _short(robot, plan, elevation)
    result = run_pipeline("exudyn", robot, trajectory, {"rods": rods})
    theta, omega = _reference(robot, trajectory)
    assert result.theta.shape == result.omega.shape == (trajectory.n, 3)
    np.testing.assert_array_equal(result.t, trajectory.t)
    assert np.max(np.abs(result.theta - theta)) < THETA_TOL
    assert np.max(np.abs(result.omega - omega)) < OMEGA_TOL
    # Realised platform = the prescription; loop-closure gap of Exudyn's bodies at roundoff level
    # (Newton tolerance 1e-10 on residuals of order 1 m gives ~1e-13 m).
    np.testing.assert_allclose(result.platform, trajectory.position, rtol=0, atol=1e-12)
    assert result.residual.shape == (trajectory.n,)
    assert np.all(result.residual < 1e-10)


def test_paper_path_check_values(robot, paper_path):
    result = run_pipeline("exudyn", robot, paper_path)
    # Check values of the common brief, given to 4 decimals in deg and 6 decimals in rad/s.
    np.testing.assert_allclose(np.degrees(result.theta[-1]), [-37.3024, -19.1356, -12.3278], atol=6e-5)
    np.testing.assert_allclose(result.omega[0], OMEGA_0, atol=6e-7)
    theta, omega = _reference(robot, paper_path)
    assert np.max(np.abs(result.theta - theta)) < THETA_TOL
    assert np.max(np.abs(result.omega - omega)) < OMEGA_TOL
    assert result.status == "ok" and result.setup_seconds > 0 and result.solve_seconds > 0
    assert result.options == dataclasses.asdict(Options())
    assert result.extra["omega_integrator"].shape == (paper_path.n, 3)


def test_integrator_velocity_error_is_second_order_without_projection(robot):
    """Generalized-alpha index 3: positions exact, velocities O(dt^2) -- the reason for the projection."""
    errors = []
    for dt in (2e-3, 1e-3):
        trajectory = _short(robot, 45, 45, duration=0.1, dt=dt)
        result = exudyn_delta.run(robot, trajectory, RAW)
        theta, omega = _reference(robot, trajectory)
        assert np.max(np.abs(result.theta - theta)) < THETA_TOL
        errors.append(np.max(np.abs(result.omega - omega)))
    # The error is well above roundoff and shrinks by 4 when dt halves (measured ratio 4.0).
    assert errors[1] > 1e-8
    assert 3.5 < errors[0] / errors[1] < 4.5


def test_redundant_rods_need_the_singular_tolerant_solver(robot):
    """The 18 redundant equations make the typical model's Jacobian singular; without rods it is regular
    (the idle forearm spins carry their axial inertia), so no setting is needed there."""
    trajectory = _short(robot, 45, 45, duration=0.01)
    strict = Options(ignore_singular_jacobian=False)
    # EigenDense without ignoreSingularJacobian cannot factor the redundant Newton matrix; Exudyn then
    # shrinks the step to its minimum and reports (measured): "reduction of step size reached minimum
    # step size; Newton has been stopped ...". The same model without rods solves (below).
    with pytest.raises(SolverError, match="Newton has been stopped"):
        exudyn_delta.run(robot, trajectory, TYPICAL, strict)
    result = exudyn_delta.run(robot, trajectory, dict(TYPICAL, rods="false"), strict)
    theta, _ = _reference(robot, trajectory)
    assert np.max(np.abs(result.theta - theta)) < THETA_TOL


def test_solver_failure_is_one_line_and_exudyn_stays_quiet(robot, capfd):
    trajectory = _short(robot, 45, 45, duration=0.01)
    with pytest.raises(SolverError) as info:
        exudyn_delta.run(robot, trajectory, TYPICAL, Options(linear_solver="EXUdense"))
    assert "\n" not in str(info.value)
    with pytest.raises(SolverError, match="unknown Exudyn linear solver"):
        exudyn_delta.run(robot, trajectory, TYPICAL, Options(linear_solver="Magic"))
    exudyn_delta.run(robot, trajectory, TYPICAL)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


@pytest.mark.parametrize("rods,bodies,revolute,dof,redundant,mobility", [
    ("true", 17, 15, 0, 18, 3),   # paper Table 1 (typical): 17 bodies, 15 revolute, 12 spherical
    ("false", 11, 3, 6, 0, 9),    # without rods: 6 idle forearm spins remain
])
def test_describe_counts(robot, rods, bodies, revolute, dof, redundant, mobility):
    info = describe_pipeline("exudyn", robot, {"rods": rods})
    assert info["bodies"] == bodies
    assert info["joints"] == {"revolute": revolute, "spherical": 12}
    assert info["dof"] == dof and info["redundant"] == redundant and info["mobility"] == mobility
    # Gruebler-Kutzbach with Exudyn's counts: coordinates - equations + redundant = dof.
    assert info["coordinates"] == 7 * (bodies - 1)
    assert info["coordinates"] - sum(info["constraints"].values()) + info["redundant"] == info["dof"]
    assert info["constraints"]["revolute"] == 5 * revolute and info["constraints"]["spherical"] == 36


def test_initial_velocities_match_finite_differences(robot):
    """The analytic body velocities of the initial state against central differences of the poses."""
    trajectory = _short(robot, 150, 30)
    P, v = trajectory.position[0] + np.array([0.01, -0.02, 0.03]), trajectory.velocity[0]
    h = 1e-6
    states = initial_states(robot, P, v, rods=True)
    ahead = initial_states(robot, P + h * v, v, rods=True)
    behind = initial_states(robot, P - h * v, v, rods=True)
    for name, state in states.items():
        velocity = (ahead[name].position - behind[name].position) / (2 * h)
        rotation_rate = (ahead[name].rotation - behind[name].rotation) / (2 * h)
        spin = rotation_rate @ state.rotation.T  # skew(omega)
        omega = np.array([spin[2, 1], spin[0, 2], spin[1, 0]])
        # central differences: O(h^2) truncation plus roundoff eps/h ~ 1e-10
        np.testing.assert_allclose(state.velocity, velocity, rtol=0, atol=1e-8, err_msg=name)
        np.testing.assert_allclose(state.angular_velocity, omega, rtol=0, atol=1e-8, err_msg=name)
        np.testing.assert_allclose(state.rotation.T @ state.rotation, np.eye(3), rtol=0, atol=1e-14)


def test_hermite_prescription_is_exact_at_samples_and_its_rate_is_the_derivative():
    """The platform offsets Exudyn evaluates: the path at every t_k, and a rate matching differences."""
    t = np.linspace(0.0, 0.1, 11)
    position = np.stack([np.sin(7 * t), t**3, np.cos(3 * t)], axis=1)
    velocity = np.stack([7 * np.cos(7 * t), 3 * t**2, -3 * np.sin(3 * t)], axis=1)
    path = HermitePath(Trajectory(t, position, velocity, np.zeros_like(position)), position[0])
    for k, t_k in enumerate(t):
        for axis in range(3):
            assert path.offset(t_k, axis) == pytest.approx(position[k, axis] - position[0, axis], abs=1e-15)
            assert path.offset_rate(t_k, axis) == pytest.approx(velocity[k, axis], abs=1e-12)
    h = 1e-7  # central difference inside a segment: truncation ~h^2 |p'''| ~ 1e-12, roundoff ~1e-9
    for t_mid in (0.0333, 0.0571, 0.0999):
        difference = (path.offset(t_mid + h, 0) - path.offset(t_mid - h, 0)) / (2 * h)
        assert path.offset_rate(t_mid, 0) == pytest.approx(difference, abs=1e-8)


# ---- accelerations ----

@pytest.mark.parametrize("plan, elevation, rods", [(117, 20, "true"), (270, 80, "false")])
def test_projected_accelerations_match_the_closed_form_on_rest_to_rest_lines(robot, plan, elevation, rods):
    """0.2 m in 0.3 s (peak alpha 28 and 65 rad/s^2): alpha projected onto Exudyn's acceleration-level
    constraints (gamma by differences of its velocity-level equations) against the closed form."""
    trajectory, theta, omega, alpha = cycloidal_line(robot, plan, elevation)
    result = exudyn_delta.run(robot, trajectory, dict(TYPICAL, rods=rods))
    assert result.status == "ok" and "acceleration-level" in result.message
    assert np.max(np.abs(result.theta - theta)) < THETA_TOL
    assert np.max(np.abs(result.omega - omega)) < OMEGA_TOL
    assert result.alpha.shape == (trajectory.n, 3)
    assert np.max(np.abs(result.alpha - alpha)) < ALPHA_TOL
    # Exudyn's own index-3 accelerations are not consistent with the acceleration-level constraints
    # (measured 1.4-2 rad/s^2 off): the reason for the projection.
    assert np.max(np.abs(result.extra["alpha_integrator"] - alpha)) > 1e3 * ALPHA_TOL


def test_raw_rates_on_an_accelerating_path_are_reported_inaccurate(robot):
    """velocity=raw keeps the integrator's rates and accelerations; on a rest-to-rest line its rate error
    (measured 1e-4 rad/s) misses the promise, and the status says so, in one line."""
    trajectory, _, omega, alpha = cycloidal_line(robot, 117, 20, duration=0.3)
    result = exudyn_delta.run(robot, trajectory.head(40), RAW)
    assert np.max(np.abs(result.omega - omega[:40])) > OMEGA_TOL
    assert result.status == "inaccurate" and "raw rate" in result.message and "\n" not in result.message
    np.testing.assert_array_equal(result.alpha, result.extra["alpha_integrator"])


def test_arm_rates_from_euler_parameters_are_exudyns_own(robot):
    """The map qdot -> omega_i the projections use (2 e_t . G(p) p_dot) against Exudyn's AngularVelocity
    sensor: unprojected, both read the same state, so they agree to roundoff."""
    result = exudyn_delta.run(robot, _short(robot, 150, 30), RAW)
    np.testing.assert_allclose(result.extra["omega_integrator"], result.omega, rtol=0, atol=1e-12)


# ---- honest status ----

def _near_singular(robot, excess):
    """The default robot with Lf = excess m longer than the horizontal gap R + L - r cos(delta) at home
    (d2 moved inside the shorter forearm, as check_robot requires): home sqrt(2 gap excess) below the base
    plane, forearms nearly horizontal, arms near a singular pose. Straight down stays reachable."""
    gap = robot.R + robot.L - robot.r_eff
    singular = dataclasses.replace(robot, Lf=gap + excess, d2=0.95 * gap)
    return singular, straight_line(singular, plan=0.0, elevation=-math.pi / 2, speed=0.5, duration=0.01)


def test_a_near_singular_geometry_is_ill_conditioned(robot):
    """1e-6 m: the projection amplifies residuals by ~2e3 (rate amplification; 8 on the paper's path), and
    the status says the promise is not kept; the alpha error is indeed 4e-4 rad/s^2 > 1e-5."""
    singular, trajectory = _near_singular(robot, 1e-6)
    result = exudyn_delta.run(singular, trajectory, TYPICAL)
    assert result.status == "ill-conditioned" and "\n" not in result.message
    u = trajectory.velocity[0]
    rates = lambda t: arm_rates(singular, singular.home + t[:, None] * u,  # noqa: E731
                                inverse_kinematics(singular, singular.home + t[:, None] * u),
                                np.broadcast_to(u, (len(t), 3)))
    h = 1e-7  # closed-form alpha by central differences: roundoff ~1e-9 |omega| / h ~ 1e-7 rad/s^2
    alpha = (rates(trajectory.t + h) - rates(trajectory.t - h)) / (2 * h)
    assert np.max(np.abs(result.alpha - alpha)) > ALPHA_TOL


def test_a_singular_geometry_is_refused_in_one_line(robot):
    """1e-9 m (the near-singular example): Exudyn's Newton gives up at the first step: a one-line SolverError."""
    singular, trajectory = _near_singular(robot, 1e-9)
    with pytest.raises(SolverError) as info:
        exudyn_delta.run(singular, trajectory, TYPICAL)
    assert "\n" not in str(info.value)


# ---- resources ----

def test_the_system_is_freed_after_a_run(robot, monkeypatch):
    """Regression: the post-step user function kept the monitor, and with it the whole Exudyn system,
    alive after the run (~2.2 MiB per case)."""
    monitors = []

    class Tracked(exudyn_delta.StepMonitor):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            monitors.append(weakref.ref(self))

    monkeypatch.setattr(exudyn_delta, "StepMonitor", Tracked)
    exudyn_delta.run(robot, _short(robot, 45, 45, duration=0.005), TYPICAL)
    gc.collect()
    assert len(monitors) == 1 and monitors[0]() is None
