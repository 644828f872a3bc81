"""``simplified:mode=forward``: the paper's absolute-coordinate model reduced to its arm angles and driven by
torques, against the closed-form reference forward dynamics (its M and h, and its integration), against
the reference motion, against a power balance of the model's own 66 coordinates, and its statuses."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from study.delta import forward as fw
from study.delta.trajectory import line, pick_and_place_cycle, straight_line
from study.errors import ParameterError, UnreachableError, VariantError
from study.experiments.metrics import chain_metrics
from study.pipelines import get_spec, run_pipeline
from study.pipelines.simplified import dynamics as mbs_dynamics
from study.pipelines.simplified import forward as sf

FORWARD = {"mode": "forward"}


def cycloidal_line(robot):
    """The 0.3 s cycloidal line of the forward-dynamics figures."""
    return line(robot, law="cycloidal", plan=math.radians(117), elevation=math.radians(20), distance=0.2,
                duration=0.3)


def cycle(robot):
    return pick_and_place_cycle(robot, duration=0.5)


class Constant:
    """tau(t) = a constant (N m), no breaks."""

    breaks: list = []

    def __init__(self, value, label="constant"):
        self.value, self.label = value, label

    def __call__(self, t):
        return np.full((len(np.atleast_1d(t)), 3), self.value, dtype=float)


# ---- the reduced equations against the reference's mass model ----
def test_reduced_terms_are_the_references_mass_matrix_and_bias(robot):
    trajectory = cycle(robot)
    theta, omega, _ = fw.reference_motion(robot, trajectory.position, trajectory.velocity,
                                          trajectory.acceleration)
    theta, omega = theta[::5], omega[::5]  # 101 states over the cycle
    model = sf.ArmDrivenModel(robot, trajectory.position[0])
    states = model.states(theta, omega)
    M, h = fw.mass_matrix(robot, theta, rods=True), fw.bias(robot, theta, omega, rods=True)
    # the same mass model (rods lumped at d1, d2: exact for translating rods), two formulations: 66 absolute
    # coordinates projected on the arm rates, and the closed form in joint space. Newton stops at
    # max |C| <= 1e-13 m on coordinates of order 1 m, so they agree to ~1e-13 relative (measured 5e-13 of
    # max |M|, 2e-13 of max |h|); 1e-10 is the brief's bound
    assert np.abs(states["M_r"] - M).max() <= 1e-10 * np.abs(M).max()
    assert np.abs(states["h_r"] - h).max() <= 1e-10 * np.abs(h).max()
    # the model's platform is the closed form's forward kinematics of theta (measured 2.3e-13 m)
    assert np.abs(states["q"][:, 60:63] - fw.platform_positions(robot, theta)).max() <= 1e-11
    assert states["info"][:, 0].max() <= sf.ForwardSettings().tol_residual


def test_reduction_is_n_transpose_m_n_of_the_singular_mass_matrix(robot):
    trajectory = cycle(robot)
    theta, omega, _ = fw.reference_motion(robot, trajectory.position[200:201], trajectory.velocity[200:201],
                                          trajectory.acceleration[200:201])
    model = sf.ArmDrivenModel(robot, trajectory.position[0])
    state = model.states(theta, omega)
    q = state["q"][0]
    # N's columns: the model's velocity solution for unit arm rates
    N = np.stack([model.states(theta, np.eye(3)[k][None])["qdot"][0] for k in range(3)], axis=1)
    M = mbs_dynamics.mass_matrix(model.model, model.masses, q)  # the 66 x 66 M, assembled body by body in numpy
    # M is singular: the forearms' spin and the platform's angles carry no inertia (66 - 18 = 48: per arm 3
    # translations and 2 rotations, per forearm 3 and 2, the platform 3)
    s = np.linalg.svd(M, compute_uv=False)
    assert int(np.sum(s > 1e-12 * s[0])) == 48
    # ... but N' M N is the kernel's M_r (another assembly of the same sums: roundoff, measured 3e-16)
    assert np.abs(N.T @ M @ N - state["M_r"][0]).max() <= 1e-12 * np.abs(M).max()
    assert np.linalg.cond(state["M_r"][0]) < 10.0  # positive definite, well conditioned (the arms' inertia)
    # the torques' generalised force B' tau projects onto the arm rates as the identity: B N = I
    B = mbs_dynamics.arm_rate_rows(model.model, model.masses, q[None])[0]
    assert np.abs(B @ N - np.eye(3)).max() <= 1e-12
    # h_r = -N' r at the accelerations of zero arm acceleration: r (numpy, dynamics.generalised_forces) at
    # q, qdot and qddot0 = the alpha = 0 solution of C_q qddot = gamma with the arm rows held, so that
    # N' r(qddot0 + N alpha) = N' r(qddot0) - M_r alpha for any alpha
    alpha = np.array([3.0, -2.0, 1.0])
    qdot = state["qdot"][0]
    r0 = mbs_dynamics.generalised_forces(model.model, model.masses, q[None], qdot[None], np.zeros((1, 66)))[0]
    r1 = mbs_dynamics.generalised_forces(model.model, model.masses, q[None], qdot[None], (N @ alpha)[None])[0]
    assert np.allclose(N.T @ (r0 - r1), state["M_r"][0] @ alpha, rtol=1e-12, atol=1e-12)


# ---- open loop under the reference torques ----
@pytest.mark.parametrize("make", [cycloidal_line, cycle], ids=["cycloidal line 0.3 s", "cycle 0.5 s"])
def test_forward_under_reference_torques_reproduces_the_motion(robot, make):
    trajectory = make(robot)
    reference = run_pipeline("loop-closure", robot, trajectory)
    reference_forward = run_pipeline("loop-closure", robot, trajectory, FORWARD)
    result = run_pipeline("simplified", robot, trajectory, FORWARD)
    assert result.status == "ok", result.message
    assert result.tau is None and "tau_input" in result.extra  # the torques are its input, not a result
    accuracy = get_spec("simplified").stated_accuracy(result.variant)
    # the figures this model is held to: 1e-8 rad, 1e-7 of the peak rate (measured at the default 2.5e-4 s:
    # 4.6e-10 rad, 8.8e-10 of peak on the cycle; 2.6e-13 rad on the line)
    assert (accuracy.abs_theta, accuracy.rel_omega) == (1e-8, 1e-7)
    for against in (reference, reference_forward):
        metrics = chain_metrics(result, against)
        assert metrics.max_abs_theta_error.max() <= accuracy.abs_theta
        assert metrics.rel_max_omega_error.max() <= accuracy.rel_omega
        assert metrics.rel_max_alpha_error.max() <= accuracy.rel_alpha
        assert metrics.max_platform_error.max() <= 1e-8  # m: P follows theta (arm length 0.37 m)
        assert metrics.max_abs_tau_error.isna().all()
    assert result.residual.max() <= sf.ForwardSettings().tol_residual  # q on the constraints
    # the status's indicator (step halving) does not under-state the true error (factor 2, floor 1e-13 rad)
    error = np.abs(result.theta - reference.theta).max()
    assert error <= 2.0 * result.extra["error_theta"].max() + 1e-13


def test_same_step_as_the_reference_integration_gives_the_same_run(robot):
    # the same RK4 at the same step on the same ODE (M_r = M, h_r = h to ~1e-13): the two runs differ by the
    # evaluations' roundoff only (measured 1e-13 rad, 8e-14 of the peak rate), far inside either's error
    trajectory = cycle(robot)
    step = sf.ForwardSettings().step
    reference = fw.forward_along(robot, trajectory, fw.ForwardOptions(step=step, estimate=False))
    result = run_pipeline("simplified", robot, trajectory, FORWARD, sf.ForwardSettings(estimate=False))
    assert np.abs(result.theta - reference.theta).max() <= 1e-11
    assert np.abs(result.omega - reference.omega).max() <= 1e-10 * np.abs(reference.omega).max()


def test_power_balance_of_the_66_coordinates(robot):
    trajectory = cycloidal_line(robot)
    result = run_pipeline("simplified", robot, trajectory, FORWARD)
    model = sf.ArmDrivenModel(robot, trajectory.position[0])
    states = model.states(result.theta, result.omega)
    q, qdot = states["q"], states["qdot"]
    # E = T + U from the 66 coordinates (the numpy mass matrix body by body, the bodies' heights), not from
    # the reduced M_r nor from the reference
    T = np.array([0.5 * v @ mbs_dynamics.mass_matrix(model.model, model.masses, x) @ v for x, v in zip(q, qdot)])
    E = T + mbs_dynamics.potential_energy(model.model, model.masses, q)
    power = np.sum(result.extra["tau_input"] * result.omega, axis=1)
    dE = (E[2:] - E[:-2]) / (result.t[2:] - result.t[:-2])
    assert np.abs(power).max() > 10.0  # W: the check is not vacuous
    # central differences over 2 ms: error ~ dt^2 E''' / 6 (the reference's own check measured 1.8e-4 of
    # the peak power on a line like this one)
    assert np.abs(dE - power[1:-1]).max() <= 1e-3 * np.abs(power).max()
    # and the run's own balance E - E0 - W (W = int tau . omega dt integrated with the state): the
    # integration error (measured 6e-13 J of a swing of ~10 J)
    work = E - E[0] - result.extra["energy_error"]
    swing = np.ptp(E) + np.ptp(work)
    assert swing > 1.0
    assert np.abs(result.extra["energy_error"]).max() <= 1e-10 * swing


def test_free_swing_keeps_its_energy(robot):
    # from rest at home, no torque: gravity swings the arms down; a conservative system (measured drift
    # 2.5e-12 J while the arms reach 2.7 rad/s in 0.1 s)
    trajectory = straight_line(robot, speed=0.0, duration=0.1)
    result = run_pipeline("simplified", robot, trajectory, FORWARD, sf.ForwardSettings(torque=Constant(0.0, "zero")))
    assert result.status == "ok", result.message
    assert np.abs(result.omega[-1]).max() > 1.0
    assert np.abs(result.extra["energy_error"]).max() <= 1e-9
    # and it falls as the reference falls under the same (no) torque
    reference = fw.forward(robot, Constant(0.0), (0.0, 0.1), result.theta[0], np.zeros(3), t_eval=trajectory.t)
    assert np.abs(result.theta - reference.theta).max() <= 1e-8


# ---- statuses and refusals ----
def test_a_coarse_step_is_not_ok_unless_refined(robot):
    trajectory = pick_and_place_cycle(robot, duration=0.5, dt=5e-3)
    reference = run_pipeline("loop-closure", robot, trajectory)
    stated = get_spec("simplified").stated_accuracy(get_spec("simplified").resolve(FORWARD)).abs_theta
    coarse = run_pipeline("simplified", robot, trajectory, FORWARD, sf.ForwardSettings(step=2.5e-3, max_halvings=0))
    assert coarse.status == "inaccurate" and "theta" in coarse.message and "\n" not in coarse.message
    assert np.abs(coarse.theta - reference.theta).max() > stated  # and it really is outside its promise
    # halving the step until the estimate meets the figure: 2.5e-3 -> 3.1e-4 s
    refined = run_pipeline("simplified", robot, trajectory, FORWARD, sf.ForwardSettings(step=2.5e-3, max_halvings=3))
    assert refined.status == "ok" and refined.options["halvings"] == 3, refined.message
    assert np.abs(refined.theta - reference.theta).max() <= stated


@pytest.mark.parametrize("variant", [{"solver": "lu"}, {"rod_mass": "ignored"}, {"flarm": "azimuth", "solver": "lstsq"},
                                     {"orientation": "euler313", "solver": "lu"},
                                     {"position": "integrate", "solver": "lu"}])
def test_forward_mode_needs_the_exact_model(robot, variant):
    with pytest.raises(VariantError) as error:
        get_spec("simplified").resolve({**variant, **FORWARD})
    assert "\n" not in str(error.value) and "mode=forward" in str(error.value)
    get_spec("simplified").resolve(variant)  # the same variant in inverse mode is defined


def test_non_finite_torques_are_never_ok(robot):
    trajectory = straight_line(robot, speed=0.0, duration=0.01)
    with pytest.raises(ParameterError, match="not finite") as error:
        run_pipeline("simplified", robot, trajectory, FORWARD, sf.ForwardSettings(torque=Constant(np.nan, "nan")))
    assert "\n" not in str(error.value)


def test_leaving_the_workspace_stops_with_one_line(robot):
    # every arm driven down at 150 N m: the arms reach their aligned pose with the forearms at t = 0.053 s
    # (where the reference's own forward dynamics stops too)
    trajectory = straight_line(robot, speed=0.0, duration=1.0)
    with pytest.raises(UnreachableError) as error:
        run_pipeline("simplified", robot, trajectory, FORWARD,
                     sf.ForwardSettings(torque=Constant(150.0), estimate=False))
    assert "\n" not in str(error.value) and "t = 0.053" in str(error.value)


def test_forward_mode_reports_no_torques():
    spec = get_spec("simplified")
    assert "tau" not in spec.quantities_for(spec.resolve(FORWARD))
    assert spec.quantities_for(spec.resolve({})) == ("theta", "omega", "alpha", "tau")
    assert spec.resolve({})["mode"] == "inverse"


def test_simulate_runs_the_forward_mode(tmp_path):
    from study.cli import main

    short = ["--law", "cycloidal", "--plan", "117", "--elevation", "20", "--distance", "0.1", "--duration", "0.1"]
    out, inverse = tmp_path / "sim.csv", tmp_path / "inv.csv"
    assert main(["simulate", "--pipeline", "simplified", "--torque", "reference", *short, "--out", str(out)]) == 0
    assert main(["run", "--pipeline", "loop-closure", *short, "--out", str(inverse)]) == 0
    frame = pd.read_csv(out)
    assert frame.tau.isna().all() and all("mode=forward" in v for v in frame.variant)
    assert np.abs(frame.theta - pd.read_csv(inverse).theta).max() <= sf.FORWARD_ACCURACY.abs_theta
    meta = json.loads((tmp_path / "sim.json").read_text())
    assert meta["status"] == "ok" and meta["options"]["torque"] == "reference"
    # a torque file (the run output's tau, linear between its samples: the open loop drifts off the path)
    # drives this model and the reference's forward dynamics alike: one input, one mass model, each within
    # its stated accuracy of the exact motion (measured 4e-12 rad apart)
    runs = {}
    for name in ("simplified", "loop-closure"):
        out = tmp_path / f"{name}.csv"
        assert main(["simulate", "--pipeline", name, "--torque", str(inverse), *short, "--out", str(out)]) == 0
        runs[name] = pd.read_csv(out)
    assert np.abs(runs["simplified"].theta - runs["loop-closure"].theta).max() <= sf.FORWARD_ACCURACY.abs_theta
    # a variant the forward mode does not define: one line, exit 2, no file
    refused = tmp_path / "refused.csv"
    assert main(["simulate", "--pipeline", "simplified", "--variant", "solver=lu", "--torque", "reference", *short,
                 "--out", str(refused)]) == 2
    assert not refused.exists() and not (tmp_path / "refused.json").exists()


# ---- property: on random valid geometries and reachable lines, ok keeps its word (tests/pipelines/test_properties.py) ----
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import example, given  # noqa: E402
from test_properties import PAPER, PATHS, SETTINGS, keeps_its_word  # noqa: E402


@SETTINGS
@given(**PATHS)
@example(**PAPER)
def test_forward_mode_keeps_its_word(scales, law, plan, elevation, speed, samples):
    keeps_its_word("simplified", FORWARD, scales, law, plan, elevation, speed, samples)
