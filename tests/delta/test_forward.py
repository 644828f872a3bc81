"""The reference forward dynamics (study.delta.forward): M and h against the reference torques and the kinetic
energy, the compiled kernel against the vectorised form, the motion laws it evaluates at any time, and the
integration under the reference torques, a power balance and a free swing."""

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest

from study.delta import dynamics
from study.delta import forward as fw
from study.delta import kinematics as lc
from study.delta.robot import with_payload
from study.delta.trajectory import line, pick_and_place_cycle, straight_line
from study.errors import ParameterError, UnreachableError
from study.pipelines import get_spec, run_pipeline
from study.experiments.metrics import chain_metrics
from test_dynamics import random_mass_model


def seeded_states(robot, n, seed):
    """Arm angles inside the workspace (from reachable platform points) and random rates and accelerations."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(math.radians(-20), math.radians(45), (n, 3))
    return theta, rng.uniform(-6.0, 6.0, (n, 3)), rng.uniform(-150.0, 150.0, (n, 3)), rng


@pytest.mark.parametrize("rods", [True, False])
def test_M_alpha_plus_h_is_the_reference_torque(robot, rods):
    theta, omega, alpha, rng = seeded_states(robot, 40, seed=3 + rods)
    for robot_m in (robot, random_mass_model(rng, robot), with_payload(robot, 1.5)):
        P = fw.platform_positions(robot_m, theta)
        G = dynamics.platform_jacobian(robot_m, P, theta)
        V = np.einsum("nxk,nk->nx", G, omega)
        # the platform acceleration of (theta, omega, alpha) from the loop closure: J_P A = J_theta alpha + w
        w, d, db, _ = dynamics._velocity_product(robot_m, P, V, theta, omega)
        J_theta = np.einsum("nij,nij->ni", d, db)
        A = np.linalg.solve(d, (J_theta * alpha + w)[..., None])[..., 0]
        reference = dynamics.reference_torques(robot_m, P, V, A, theta, omega, alpha, rods=rods)
        assert reference.closure.max() < 1e-9  # the inputs are one consistent motion
        M = fw.mass_matrix(robot_m, theta, rods=rods)
        h = fw.bias(robot_m, theta, omega, rods=rods)
        tau = np.einsum("nij,nj->ni", M, alpha) + h
        # two evaluations of one model in floating point: roundoff of torques of order 10-100 N m
        scale = np.abs(reference.tau).max()
        assert np.abs(tau - reference.tau).max() <= 1e-13 * scale
        assert np.abs(h - reference.gravity - reference.velocity).max() <= 1e-13 * scale
        assert np.abs(M - M.transpose(0, 2, 1)).max() <= 1e-15 * np.abs(M).max()
        assert np.linalg.eigvalsh(M).min() > 0.0


def kinetic_energy_from_positions(robot, theta, omega, h=1e-6):
    """T (J) from the bodies' velocities by central differences of their positions along theta + omega t
    (platform by forward kinematics; no Jacobian, no M): arms I omega^2 / 2, each forearm a uniform slender
    rod m/6 (v_b^2 + v_b.v_c + v_c^2), each rod the same between its two attachment points, the platform
    m V^2 / 2."""
    I = robot.inertia

    def points(th):
        P = lc.forward_kinematics(robot, th)
        b, c = robot.upper_joints(th), robot.lower_joints(P)
        rods = [b + (d / robot.Lf) * (c - b) for d in (robot.d1, robot.d2)]
        return P, b, c, rods

    (P_p, b_p, c_p, r_p), (P_m, b_m, c_m, r_m) = points(theta + h * omega), points(theta - h * omega)
    rate = lambda p, m: (p - m) / (2 * h)  # noqa: E731
    sq = lambda x: np.sum(x * x, axis=-1)  # noqa: E731
    slender = lambda m, v1, v2: m / 6 * (sq(v1) + np.sum(v1 * v2, axis=-1) + sq(v2))  # noqa: E731
    v_b, v_c = rate(b_p, b_m), rate(c_p, c_m)
    T = 0.5 * I.arm_inertia * omega @ omega + slender(I.forearm_mass, v_b, v_c).sum()
    T += 0.5 * I.platform_mass * sq(rate(P_p, P_m))
    for p, m in zip(r_p, r_m, strict=True):
        v = rate(p, m)
        T += slender(I.rod_mass, v[:, 0], v[:, 1]).sum()
    return T


def test_mass_matrix_is_the_kinetic_energy(robot):
    theta, omega, _, rng = seeded_states(robot, 12, seed=5)
    robot_m = random_mass_model(rng, robot)
    M = fw.mass_matrix(robot_m, theta)
    for th, om, M_k in zip(theta, omega, M, strict=True):
        T = kinetic_energy_from_positions(robot_m, th, om)
        # central differences at 1e-6: truncation ~ h^2 |x'''| ~ 1e-12 relative, roundoff eps / h ~ 1e-10
        assert fw.kinetic_energy(M_k, om) == pytest.approx(T, rel=1e-8)


def test_compiled_kernel_is_the_vectorised_form(robot):
    theta, omega, _, rng = seeded_states(robot, 20, seed=9)
    for rods in (True, False):
        model = fw._Model.of(random_mass_model(rng, robot), rods)
        M, h, P = fw._terms(model, theta, omega)
        params = fw._kernel_parameters(model)
        for k in range(len(theta)):
            M_k, h_k, P_k = np.empty((3, 3)), np.empty(3), np.empty(3)
            assert fw._state_kernel(*params, theta[k], omega[k], M_k, h_k, P_k) == 0
            # the same formulas in another order of operations: roundoff
            assert np.abs(M_k - M[k]).max() <= 1e-14 * np.abs(M[k]).max()
            assert np.abs(h_k - h[k]).max() <= 1e-13 * np.abs(h[k]).max()
            assert np.abs(P_k - P[k]).max() <= 1e-15


def test_platform_positions_are_the_forward_kinematics(robot):
    theta, _, _, _ = seeded_states(robot, 10, seed=1)
    expected = np.array([lc.forward_kinematics(robot, th) for th in theta])
    assert np.abs(fw.platform_positions(robot, theta) - expected).max() <= 1e-15
    assert np.abs(lc.inverse_kinematics(robot, expected) - theta).max() <= 1e-13  # the elbow-out branch


def test_states_outside_the_workspace_are_one_line(robot):
    # chain 1 on the other (elbow-in) root of its loop closure at home: the same platform, past the
    # boundary of the elbow-out branch
    A, B, C = (x[0] for x in lc._loop_coefficients(robot, robot.home))
    theta_in = 2.0 * math.atan((-B + math.sqrt(A * A + B * B - C * C)) / (C - A))
    theta = np.array([[theta_in, 0.0, 0.0]])
    assert np.abs(fw.platform_positions(robot, theta)[0] - robot.home).max() < 1e-12
    for call in (lambda: fw.mass_matrix(robot, theta), lambda: fw.bias(robot, theta, np.zeros(3))):
        with pytest.raises(UnreachableError) as error:
            call()
        assert "\n" not in str(error.value) and "chain 1" in str(error.value)


# ---- the motion law at any time ----
@pytest.mark.parametrize("make", [
    lambda r: line(r, law="cycloidal", plan=0.4, elevation=0.3, distance=0.2, duration=0.3),
    lambda r: line(r, law="trapezoid", plan=2.0, elevation=-0.3, distance=0.15, duration=0.25, accel_fraction=0.25),
    lambda r: line(r, law="poly345", plan=4.0, elevation=1.0, distance=0.1, duration=0.2, dt=5e-4),
    lambda r: straight_line(r),
    lambda r: pick_and_place_cycle(r, duration=0.5),
    lambda r: pick_and_place_cycle(r, law="trapezoid", plan=1.0, duration=0.6),
])
def test_path_motion_reproduces_the_sampled_path(robot, make):
    trajectory = make(robot)
    motion, breaks = fw.path_motion(trajectory)
    P, V, A = motion(trajectory.t)
    # the same formulas evaluated at the same times: equal to the last bit
    assert np.array_equal(P, trajectory.position) and np.array_equal(V, trajectory.velocity)
    assert np.array_equal(A, trajectory.acceleration)
    assert all(trajectory.t[0] < b < trajectory.t[-1] for b in breaks)


def test_a_csv_path_is_refused_in_forward_mode(robot, tmp_path):
    trajectory = line(robot, law="cycloidal", distance=0.1, duration=0.2)
    trajectory = dataclasses.replace(trajectory, label={"kind": "csv"})
    with pytest.raises(ParameterError, match="any time"):
        fw.path_motion(trajectory)


# ---- the integration ----
CYCLOIDAL_LINE = dict(law="cycloidal", plan=math.radians(117), elevation=math.radians(20), distance=0.2,
                      duration=0.25)


@pytest.mark.parametrize("make", [lambda r: line(r, **CYCLOIDAL_LINE), lambda r: pick_and_place_cycle(r, duration=0.5)],
                         ids=["cycloidal line 0.25 s", "cycle 0.5 s"])
def test_forward_under_reference_torques_reproduces_the_motion(robot, make):
    trajectory = make(robot)
    reference = run_pipeline("loop-closure", robot, trajectory)
    result = run_pipeline("loop-closure", robot, trajectory, {"mode": "forward"})
    assert result.status == "ok", result.message
    assert result.tau is None and "tau_input" in result.extra  # the torques are its input, not a result
    metrics = chain_metrics(result, reference)
    accuracy = get_spec("loop-closure").stated_accuracy({"mode": "forward"})
    # the table's figures: 1e-10 rad, 1e-9 of the peak rate (alpha 1e-8 of its peak)
    assert metrics.max_abs_theta_error.max() <= accuracy.abs_theta
    assert metrics.rel_max_omega_error.max() <= accuracy.rel_omega
    assert metrics.rel_max_alpha_error.max() <= accuracy.rel_alpha
    assert metrics.max_platform_error.max() <= 1e-10 and metrics.max_residual.max() <= 1e-14
    assert metrics.max_abs_tau_error.isna().all()
    # the status rests on the step-halving estimate: it must not under-state the true error (Richardson
    # is asymptotically exact; a factor 2 of room, and a roundoff floor of 1e-13 rad)
    error = np.abs(result.theta - reference.theta).max()
    assert error <= 2.0 * result.extra["error_theta"].max() + 1e-13


def test_a_coarse_step_is_not_ok_unless_refined(robot):
    trajectory = pick_and_place_cycle(robot, duration=0.5)
    coarse = fw.ForwardOptions(step=1e-3, max_halvings=0)
    result = run_pipeline("loop-closure", robot, trajectory, {"mode": "forward"}, coarse)
    # measured: step halving estimates 7e-9 rad at 5e-4 s (an even number of steps per 1 ms sample)
    assert result.status == "inaccurate" and "theta" in result.message and "\n" not in result.message
    reference = run_pipeline("loop-closure", robot, trajectory)
    stated = get_spec("loop-closure").stated_accuracy({"mode": "forward"}).abs_theta
    assert np.abs(result.theta - reference.theta).max() > stated  # and it really is outside the stated accuracy
    # with halvings allowed, the run halves its step until the estimate meets the figure (5e-4 -> 1.25e-4 s)
    refined = run_pipeline("loop-closure", robot, trajectory, {"mode": "forward"}, fw.ForwardOptions(step=1e-3))
    assert refined.status == "ok" and refined.options["halvings"] == 2
    assert np.abs(refined.theta - reference.theta).max() <= stated


def test_rk4_converges_at_fourth_order(robot):
    trajectory = pick_and_place_cycle(robot, duration=0.5)
    reference = run_pipeline("loop-closure", robot, trajectory)
    errors = [np.abs(fw.forward_along(robot, trajectory, fw.ForwardOptions(step=h, estimate=False)).theta
                     - reference.theta).max() for h in (5e-4, 2.5e-4)]
    # halving the step divides a global h^4 error by 16 (measured 7.3e-9 -> 4.6e-10)
    assert 12.0 < errors[0] / errors[1] < 20.0


def test_power_balance_along_a_forward_run(robot):
    trajectory = line(robot, **CYCLOIDAL_LINE)
    run = fw.forward_along(robot, trajectory)
    # E = T + U of the integrated states against the actuators' work W = int tau . omega dt (integrated with
    # the state): no reference motion involved; the balance holds to the integration error (6e-14 J of a
    # 5.7 J swing measured)
    swing = np.ptp(run.energy) + np.ptp(run.work)
    assert swing > 1.0  # J: the check is not vacuous
    assert np.abs(run.energy_error).max() <= 1e-10 * swing
    # and the power tau . omega is dE/dt at the samples (central differences of E over 2 ms, error
    # ~ dt^2 E''' / 6: 1.8e-4 of the peak power measured)
    power = np.sum(run.tau * run.omega, axis=1)
    dE = (run.energy[2:] - run.energy[:-2]) / (run.t[2:] - run.t[:-2])
    assert np.abs(dE - power[1:-1]).max() <= 1e-3 * np.abs(power).max()


def test_free_swing_keeps_its_energy(robot):
    theta0 = np.radians([10.0, 25.0, 40.0])  # at rest, inside the workspace; no torque: gravity swings it
    zero = lambda t: np.zeros((len(np.atleast_1d(t)), 3))  # noqa: E731
    t = np.linspace(0.0, 0.1, 101)
    for options in (fw.ForwardOptions(), fw.ForwardOptions(method="DOP853", rtol=1e-11, atol=1e-12)):
        run = fw.forward(robot, zero, (0.0, 0.1), theta0, np.zeros(3), options, t_eval=t)
        assert np.abs(run.omega[-1]).max() > 1.0  # rad/s: it does swing
        # a conservative system: E stays constant to the integrator's error; measured drift 1.2e-14 J (RK4)
        # and 6.9e-11 J (DOP853 at rtol 1e-11) while 1.4 J of potential energy turns kinetic
        assert np.abs(run.energy - run.energy[0]).max() <= 1e-9
        assert np.all(run.work == 0.0)


def test_leaving_the_workspace_stops_with_one_line(robot):
    push = lambda t: np.full((len(np.atleast_1d(t)), 3), 150.0)  # noqa: E731 (N m: every arm driven down)
    with pytest.raises(UnreachableError) as error:
        fw.forward(robot, push, (0.0, 1.0), np.zeros(3), np.zeros(3), fw.ForwardOptions(estimate=False))
    assert "\n" not in str(error.value) and "t = " in str(error.value)


def test_non_finite_torques_are_refused(robot):
    bad = lambda t: np.full((len(np.atleast_1d(t)), 3), np.nan)  # noqa: E731
    with pytest.raises(ParameterError, match="not finite"):
        fw.forward(robot, bad, (0.0, 0.01), np.zeros(3), np.zeros(3))


def test_forward_mode_does_not_report_torques(robot):
    spec = get_spec("loop-closure")
    assert "tau" in spec.quantities_for(spec.resolve({})) and "tau" not in spec.quantities_for(
        spec.resolve({"mode": "forward"}))
    assert spec.resolve({}) == {"mode": "inverse"}


# ---- delta-study simulate ----
SHORT_LINE = ["--law", "cycloidal", "--plan", "117", "--elevation", "20", "--distance", "0.1", "--duration", "0.1"]


def test_simulate_under_reference_torques_is_the_forward_mode(tmp_path):
    from study.cli import main

    out = tmp_path / "sim.csv"
    args = ["simulate", "--pipeline", "loop-closure", "--torque", "reference", *SHORT_LINE, "--out", str(out)]
    assert main(args) == 0
    frame = pd.read_csv(out)
    assert frame.tau.isna().all() and set(frame.variant) == {"mode=forward"}
    inverse = tmp_path / "inv.csv"
    assert main(["run", "--pipeline", "loop-closure", *SHORT_LINE, "--out", str(inverse)]) == 0
    # the table's figure for the reference forward dynamics
    assert np.abs(frame.theta - pd.read_csv(inverse).theta).max() <= 1e-10
    meta = json.loads((tmp_path / "sim.json").read_text())
    assert meta["status"] == "ok" and meta["options"]["torque"] == "reference"


def test_simulate_from_a_torque_file_two_engines_agree(tmp_path):
    from study.cli import main

    inverse = tmp_path / "inv.csv"
    assert main(["run", "--pipeline", "loop-closure", *SHORT_LINE, "--out", str(inverse)]) == 0
    # a run output's tau column, linear between its 1 ms samples: not the path's torque any more (the open
    # loop drifts off the path), but the same input to both engines
    runs = {}
    for name in ("loop-closure", "pinocchio"):
        out = tmp_path / f"{name}.csv"
        assert main(["simulate", "--pipeline", name, "--torque", str(inverse), *SHORT_LINE, "--out", str(out)]) == 0
        runs[name] = pd.read_csv(out)
        assert json.loads((tmp_path / f"{name}.json").read_text())["status"] == "ok"
    # two models of one mass model under one input: each within its stated 1e-10 / 1e-9 rad of the exact
    # motion, so within 1.1e-9 of each other
    assert np.abs(runs["loop-closure"].theta - runs["pinocchio"].theta).max() <= 1.1e-9
    # the wide form t,tau1,tau2,tau3 of the same torques gives the same run
    tidy = pd.read_csv(inverse)
    wide = pd.DataFrame({"t": tidy.t[0::3].to_numpy(), **{f"tau{i}": tidy.tau[i - 1::3].to_numpy() for i in (1, 2, 3)}})
    wide.to_csv(tmp_path / "wide.csv", index=False)
    out = tmp_path / "wide_run.csv"
    assert main(["simulate", "--pipeline", "loop-closure", "--torque", str(tmp_path / "wide.csv"), *SHORT_LINE,
                 "--out", str(out)]) == 0
    assert np.array_equal(pd.read_csv(out).theta, runs["loop-closure"].theta)


@pytest.mark.parametrize("content, message", [
    ("t,tau1,tau2,tau3\n0,1,2,3\n0.1,1,2\n", "line 3"),
    ("t,tau1,tau2,tau3\n0,1,2,3\n0,1,2,3\n", "strictly increasing"),
    ("t,x,y,z\n0,1,2,3\n0.1,1,2,3\n", "needs the columns"),
    ("t,tau1,tau2,tau3\n0,1,2,nan\n0.1,1,2,3\n", "NaN"),
    ("t,tau1,tau2,tau3\n0,1,2,3\n0.05,1,2,3\n", "no extrapolation"),  # shorter than the 0.1 s path
])
def test_a_bad_torque_file_is_one_line_and_no_file(tmp_path, capsys, content, message):
    from study.cli import main

    bad = tmp_path / "torque.csv"
    bad.write_text(content)
    out = tmp_path / "out.csv"
    assert main(["simulate", "--pipeline", "loop-closure", "--torque", str(bad), *SHORT_LINE, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists() and not (tmp_path / "out.json").exists()


def test_simulate_refuses_a_pipeline_without_forward_mode(tmp_path, capsys):
    from study.cli import main

    out = tmp_path / "x.csv"
    assert main(["simulate", "--pipeline", "lumped-mass", "--torque", "reference", "--out", str(out)]) == 2
    assert "no forward mode" in capsys.readouterr().err


def test_at_rest_under_the_static_torques_it_stays_at_rest(robot):
    trajectory = straight_line(robot, speed=0.0, duration=0.05)
    result = run_pipeline("loop-closure", robot, trajectory, {"mode": "forward"})
    # the gravity torques hold the pose: no motion, no error (and a zero peak rate is no reason to fail)
    assert result.status == "ok", result.message
    assert np.abs(result.theta - result.theta[0]).max() <= 1e-14 and np.abs(result.omega).max() <= 1e-12
