"""Forward dynamics in the engines (``mode=forward``): MuJoCo's arm-actuated robot and Exudyn's typical model
driven by the reference torques, against the reference forward dynamics (``loop-closure:mode=forward``),
against a power balance independent of it, and their statuses."""

import math

import numpy as np
import pytest

from study.delta.forward import kinetic_energy, mass_matrix, platform_positions, potential_energy
from study.delta.trajectory import line, pick_and_place_cycle
from study.errors import VariantError
from study.experiments.metrics import chain_metrics
from study.pipelines import get_spec, run_pipeline

MUJOCO = {"mode": "forward", "drive": "arms"}


def cycloidal_line(robot):
    """The 0.3 s cycloidal line: 0.2 m at plan 117, elevation 20."""
    return line(robot, law="cycloidal", plan=math.radians(117), elevation=math.radians(20), distance=0.2,
                duration=0.3)


def short_line(robot):
    """A short, gentle cycloidal line (Exudyn's generalized-alpha costs ~8 ms a step at its 6.25e-5 s
    default: tests keep it short)."""
    return line(robot, law="cycloidal", plan=math.radians(117), elevation=math.radians(20), distance=0.02,
                duration=0.04)


def cycle(robot):
    return pick_and_place_cycle(robot, duration=0.5)


def _work(t, tau, omega):
    """W(t) = integral of tau . omega dt by Simpson's rule on the samples (J): error ~ dt^4 / 180 of the
    power's fourth derivative, ~1e-8 of the work on 1 ms samples of these paths (the trapezoidal rule's
    dt^2 / 12 was 2e-3 of it on a 0.04 s line)."""
    from scipy.integrate import cumulative_simpson

    return cumulative_simpson(np.sum(tau * omega, axis=1), x=t, initial=0.0)


# ---------------------------------------------------------------------------------------------------------
# MuJoCo
# ---------------------------------------------------------------------------------------------------------
pytest.importorskip("mujoco")


@pytest.mark.parametrize("make", [cycloidal_line, cycle], ids=["cycloidal line 0.3 s", "cycle 0.5 s"])
def test_mujoco_forward_reproduces_the_reference_motion(robot, make):
    trajectory = make(robot)
    reference = run_pipeline("loop-closure", robot, trajectory, {"mode": "forward"})
    result = run_pipeline("mujoco", robot, trajectory, MUJOCO)
    assert result.status == "ok", result.message
    assert result.tau is None and result.extra["tau_input"].shape == (trajectory.n, 3)
    metrics = chain_metrics(result, reference)
    # the stated figures for MuJoCo (soft constraints): 1e-4 rad and 1e-3 of the peak rate; measured at the
    # default 2.5e-4 s: 9.8e-6 rad and 1.1e-4 on the cycle, 8.9e-7 rad and 2.8e-6 on the line
    assert metrics.max_abs_theta_error.max() <= 1e-4
    assert metrics.rel_max_omega_error.max() <= 1e-3
    assert metrics.rel_max_alpha_error.max() <= 1e-3  # measured 1.8e-5 (cycle), 4.2e-5 (line)
    # the soft connects open by ~1e-8 m (measured 3.2e-8 on the cycle): the stated limit is 1e-6 m
    assert np.max(result.residual) <= 1e-6
    # the status's indicator does not under-state the true error (factor 2, floor 1e-8 rad)
    true_error = np.abs(result.theta - reference.theta).max()
    assert true_error <= 2.0 * result.extra["error_theta"].max() + 1e-8


def test_mujoco_forward_keeps_the_power_balance(robot):
    """tau . omega = dE/dt with MuJoCo's own energy (its potential and kinetic energy, not the reference's)."""
    trajectory = cycloidal_line(robot)
    result = run_pipeline("mujoco", robot, trajectory, MUJOCO)
    energy = result.extra["energy"]
    work = _work(trajectory.t, result.extra["tau_input"], result.omega)
    balance = energy - energy[0] - work
    # measured 2.8e-6 J against a work of 2.4 J (1.2e-6 of it: the run's own error and Simpson's rule); the
    # bound 1e-5 of the work. A wrong sign or a missing torque shows at the size of the work itself.
    assert np.max(np.abs(work)) > 1.0
    assert np.max(np.abs(balance)) <= 1e-5 * np.max(np.abs(work))


def test_mujoco_forward_beyond_its_promise_is_not_ok(robot):
    from study.pipelines.mujoco.options import ForwardSettings, Options

    # the cycle sampled at 5 ms, 2.5 ms steps: second order from 9.8e-6 rad at 2.5e-4 s, ~1e-3 rad expected,
    # beyond the 1e-4 rad promise; the status says so from its own estimate
    trajectory = pick_and_place_cycle(robot, duration=0.5, dt=5e-3)
    reference = run_pipeline("loop-closure", robot, trajectory, {"mode": "forward"})
    result = run_pipeline("mujoco", robot, trajectory, MUJOCO, Options(forward=ForwardSettings(step=2.5e-3)))
    assert result.status in ("inaccurate", "non-finite") and "\n" not in result.message
    if result.status == "inaccurate":
        assert np.abs(result.theta - reference.theta).max() > 1e-4  # the truth agrees with the indicator
    # the connect gap has its own check: a limit below the measured 8e-9 m is not met
    result = run_pipeline("mujoco", robot, cycloidal_line(robot), MUJOCO,
                          Options(forward=ForwardSettings(gap_limit=1e-12)))
    assert result.status == "inaccurate" and "gap" in result.message


def test_mujoco_forward_needs_the_arm_actuated_native_model(robot):
    spec = get_spec("mujoco")
    with pytest.raises(VariantError):
        spec.resolve({"mode": "forward"})  # drive=platform: the kinematic rig has no masses
    with pytest.raises(VariantError):
        spec.resolve({"mode": "forward", "drive": "arms", "method": "projected"})
    assert "tau" not in spec.quantities_for(spec.resolve(MUJOCO))
    assert spec.stated_accuracy(spec.resolve(MUJOCO)).abs_theta == 1e-4


# ---------------------------------------------------------------------------------------------------------
# Exudyn
# ---------------------------------------------------------------------------------------------------------
def test_exudyn_forward_reproduces_the_reference_motion_and_its_power_on_a_line(robot):
    pytest.importorskip("exudyn")
    trajectory = short_line(robot)
    reference = run_pipeline("loop-closure", robot, trajectory, {"mode": "forward"})
    result = run_pipeline("exudyn", robot, trajectory, {"mode": "forward"})
    assert result.status == "ok", result.message
    assert result.tau is None and result.extra["tau_input"].shape == (trajectory.n, 3)
    metrics = chain_metrics(result, reference)
    # the stated figures for Exudyn: 1e-6 rad and 1e-5 of the peak rate (README: measured)
    assert metrics.max_abs_theta_error.max() <= 1e-6
    assert metrics.rel_max_omega_error.max() <= 1e-5
    assert np.max(result.residual) <= 1e-9  # index 3: the loops closed to the Newton tolerance
    true_error = np.abs(result.theta - reference.theta).max()
    assert true_error <= 2.0 * result.extra["error_theta"].max() + 1e-10
    # power balance tau . omega = dE/dt along Exudyn's motion, E = T + U of the mass model at Exudyn's states
    # (the reference's mass matrix, not its integration nor its bias terms)
    M = mass_matrix(robot, result.theta)
    energy = kinetic_energy(M, result.omega) + potential_energy(robot, result.theta,
                                                               platform_positions(robot, result.theta))
    work = _work(trajectory.t, result.extra["tau_input"], result.omega)
    balance = energy - energy[0] - work
    # measured 3.7e-5 J against a work of 0.85 J (4.3e-5 of it: generalized-alpha at rho_inf = 0.9 dissipates
    # a little; Simpson's rule is ~1e-6 of it, as in MuJoCo's balance); the bound 1e-4 of the work. A wrong
    # torque sign or axis shows at the size of the work itself.
    assert np.max(np.abs(work)) > 0.1
    assert np.max(np.abs(balance)) <= 1e-4 * np.max(np.abs(work))


def test_exudyn_forward_beyond_its_promise_is_not_ok(robot):
    pytest.importorskip("exudyn")
    from study.pipelines.exudyn.model import ForwardSettings
    from study.pipelines.exudyn.pipeline import Options

    # a fast 0.1 s line at 5e-4 s steps (1e-3 s for the estimate): 3.6e-5 rad off (measured), beyond 1e-6
    trajectory = line(robot, law="cycloidal", plan=math.radians(117), elevation=math.radians(20), distance=0.2,
                      duration=0.1)
    reference = run_pipeline("loop-closure", robot, trajectory, {"mode": "forward"})
    result = run_pipeline("exudyn", robot, trajectory, {"mode": "forward"},
                          Options(forward=ForwardSettings(step=5e-4)))
    assert result.status == "inaccurate" and "\n" not in result.message
    assert np.abs(result.theta - reference.theta).max() > 1e-6  # the truth agrees with the indicator
    with pytest.raises(VariantError):
        get_spec("exudyn").resolve({"mode": "forward", "drive": "arms"})


def test_exudyn_forward_on_the_cycle_steps_onto_the_breaks(robot):
    """The cycle sampled at 2 ms, 1e-3 s steps, no estimate (the default 6.25e-5 s takes ~70 s: README).
    Steps straddling the law's breaks (the torque's kinks) gave 3.4e-3 rad at 1e-3 s; ending on them, the
    error is second order."""
    pytest.importorskip("exudyn")
    from study.pipelines.exudyn.model import ForwardSettings
    from study.pipelines.exudyn.pipeline import Options

    trajectory = pick_and_place_cycle(robot, duration=0.5, dt=2e-3)
    reference = run_pipeline("loop-closure", robot, trajectory, {"mode": "forward"})
    result = run_pipeline("exudyn", robot, trajectory, {"mode": "forward"},
                          Options(forward=ForwardSettings(step=1e-3, estimate=False)))
    assert result.options["segments"] == 13  # 5 breaks, each between two samples: 2 x 5 + 3 runs
    # second order from 4.2e-5 rad at 5e-4 s (measured): ~1.7e-4 rad; bound 3e-4, a tenth of the straddled
    # breaks' 3.4e-3
    assert np.abs(result.theta - reference.theta).max() <= 3e-4
    assert np.max(result.residual) <= 1e-9


def test_mujoco_forward_under_a_torque_table_follows_the_reference_under_it(robot):
    """A torque given as samples (linear between them, every sample a break; what ``simulate --torque FILE``
    reads): MuJoCo and the reference forward dynamics under the same table agree."""
    from study.delta.forward import ForwardOptions, TableTorque
    from study.pipelines.mujoco.options import ForwardSettings, Options

    trajectory = line(robot, law="cycloidal", distance=0.1, duration=0.1)
    inverse = run_pipeline("loop-closure", robot, trajectory)
    table = TableTorque(trajectory.t, inverse.tau, label="table")
    reference = run_pipeline("loop-closure", robot, trajectory, {"mode": "forward"}, ForwardOptions(torque=table))
    result = run_pipeline("mujoco", robot, trajectory, MUJOCO, Options(forward=ForwardSettings(torque=table)))
    assert result.status == "ok", result.message
    assert "table" in result.message and result.options["forward"]["torque"] == "table"
    # MuJoCo's promise, 1e-4 rad, against the reference under the same input (measured 6.2e-8 rad)
    assert np.abs(result.theta - reference.theta).max() <= 1e-4

