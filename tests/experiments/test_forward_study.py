"""The forward-dynamics study (study.experiments.forward_study), its figures 17-18 and the report's words
(study.report.forward_section): the tables agree with direct runs, the observed orders are the methods'
(closed form of the error), the reference's energy function obeys a power balance, the free swing keeps
the reference's energy, the figures and the section quote the tables."""

import math
import shutil
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from study.cli import main
from study.delta.dynamics import reference_torques
from study.delta.forward import reference_motion
from study.delta.trajectory import PathSpec
from study.experiments import forward_study as fs
from study.experiments.cases import PipelineChoice
from study.experiments.design import CYCLE_PATH
from study.paths import ResultsDir
from study.pipelines import run_pipeline
from study.report import forward_section
from study.report.figures import fig17_forward_cycle, fig18_forward_convergence
from study.report.figures.common import fmt

#: A short rest-to-rest line (0.05 s, 1 ms samples) in place of the 0.5 s cycle, and the cheap engines
#: (Exudyn costs ~1.2 ms of CPU per step: it is run by ``delta-study forward``, not here).
SHORT = PathSpec(kind="line", law="cycloidal", distance=0.01, duration=0.05, plan=45.0, elevation=45.0)
CHEAP = ("loop-closure:mode=forward", "pinocchio:mode=forward", "mujoco:mode=forward,drive=arms")
STEPS = {"loop-closure": (5e-4, 2.5e-4), "mujoco": (5e-4, 2.5e-4)}


@pytest.fixture(scope="module")
def study(robot, tmp_path_factory):
    root = tmp_path_factory.mktemp("results")
    fs.write_forward_study(robot, ResultsDir(root).forward.root, path=SHORT, steps=STEPS, swing_seconds=0.05,
                           choices=CHEAP)
    return root


def read(path):
    return pd.read_csv(path, keep_default_na=False, na_values=[""])


def test_forward_choices_leave_out_what_does_not_exist():
    # an unknown pipeline and an inverse-mode choice are not forward choices; the rest keep their order
    chosen = fs.forward_choices(("no-such-engine:mode=forward", "pinocchio", *CHEAP))
    assert [str(c) for c in chosen] == [str(PipelineChoice.parse(c)) for c in CHEAP]


def test_cycle_table_agrees_with_direct_runs(robot, study):
    folder = ResultsDir(study).forward
    cycle, samples = read(folder.cycle), read(folder.cycle_samples)
    trajectory = SHORT.trajectory(robot)
    theta_ref, omega_ref, _ = reference_motion(robot, trajectory.position, trajectory.velocity,
                                               trajectory.acceleration)
    assert list(cycle.choice) == [str(PipelineChoice.parse(c)) for c in CHEAP]
    for row in cycle.itertuples():
        choice = PipelineChoice.parse(row.choice)
        direct = run_pipeline(choice.name, robot, trajectory, dict(choice.overrides))
        assert row.status == direct.status
        # the engines are deterministic (fixed steps, fixed iteration counts): the same run, the same numbers
        # up to the CSV's 17 significant digits; 1e-9 relative leaves room for a BLAS's summation order
        error = np.abs(direct.theta - theta_ref)
        assert row.max_theta_error == pytest.approx(float(error.max()), rel=1e-9, abs=1e-15)
        rows = samples[samples.choice == row.choice]
        for i in range(3):
            chain = rows[rows.chain == i + 1].sort_values("t")
            np.testing.assert_allclose(chain.theta_error, error[:, i], rtol=1e-9, atol=1e-15)
        peak = np.max(np.abs(omega_ref), axis=0)
        assert row.max_rel_omega_error == pytest.approx(
            float(np.max(np.abs(direct.omega - omega_ref) / peak)), rel=1e-9, abs=1e-15)


def test_observed_order_of_an_exact_power_law():
    # e = c h^p exactly: the least-squares slope is p to roundoff
    h = np.array([1e-3, 5e-4, 2.5e-4, 1.25e-4])
    assert fs.observed_order(h, 3.0 * h**2.5) == pytest.approx(2.5, abs=1e-12)
    assert math.isnan(fs.observed_order(h, [np.nan, 0.0, np.nan, 1.0]))


def test_reference_rk4_is_fourth_order_on_the_cycle(robot):
    # classical RK4's global error is c h^4 once the steps end on the torque's kinks (the cycle's segment
    # ends): the slope over 0.5 .. 0.125 ms (errors 7.5e-9 .. 3e-11 rad, far above roundoff ~1e-13) is 4;
    # 0.5 allows the higher-order terms at the coarsest step
    table = fs.step_convergence(robot, fs.forward_choices(("loop-closure:mode=forward",)), CYCLE_PATH,
                                {"loop-closure": (5e-4, 2.5e-4, 1.25e-4)})
    engine = table[table.kind == "engine"]
    assert len(engine) == 3 and engine.max_theta_error.is_monotonic_decreasing
    assert engine.order.iloc[0] == pytest.approx(4.0, abs=0.5)


def test_a_torque_linear_between_step_ends_costs_second_order(robot):
    # the exact dynamics under the torque linear between points h apart: the work of the input is
    # integrated by the trapezoidal rule, error O(h^2) (theory); 0.2 allows the h^4 terms at h = 1 ms
    trajectory = CYCLE_PATH.trajectory(robot)
    theta_ref, omega_ref, _ = reference_motion(robot, trajectory.position, trajectory.velocity,
                                               trajectory.acceleration)
    rows = fs.linear_torque_rows(robot, trajectory, theta_ref, omega_ref, (5e-4, 2.5e-4))
    assert rows[0]["order"] == pytest.approx(2.0, abs=0.2)
    assert rows[0]["max_theta_error"] > rows[1]["max_theta_error"] > 0


def test_reference_energy_function_obeys_the_power_balance(robot):
    # independent of any integration: along the cycle's closed-form motion, dE/dt of energy_of (central
    # differences of the samples) is the actuators' power tau . omega of the reference torques. The
    # residual is the differences' dt^2/6 times the third derivative of E: measured 4.4e-5 of the peak
    # power at dt = 0.1 ms and 4x that at 0.2 ms (second order: nothing else is left); a torque without the
    # rods' mass against this energy leaves 4.7e-2. Bounds: 1e-4 of the peak, and the ratio 4 within 10 %.
    def residual(dt):
        trajectory = replace(CYCLE_PATH, dt=dt).trajectory(robot)
        theta, omega, alpha = reference_motion(robot, trajectory.position, trajectory.velocity,
                                               trajectory.acceleration)
        tau = reference_torques(robot, trajectory.position, trajectory.velocity, trajectory.acceleration,
                                theta, omega, alpha).tau
        T, U = fs.energy_of(robot, theta, omega)
        E, t = T + U, trajectory.t
        dE = (E[2:] - E[:-2]) / (t[2:] - t[:-2])
        power = np.einsum("ni,ni->n", tau, omega)[1:-1]
        return np.max(np.abs(dE - power)) / np.max(np.abs(power))

    fine, coarse = residual(1e-4), residual(2e-4)
    assert fine < 1e-4
    assert coarse / fine == pytest.approx(4.0, rel=0.1)


def test_free_swing_keeps_the_reference_energy(robot, study):
    # the reference's RK4 at 1.25e-4 s: its state error over 0.05 s is ~1e-13 rad, and the energy a
    # smooth function of the state (|dE/dstate| ~ 10 J): a drift above 1e-10 J would be 3 decades more
    energy = read(ResultsDir(study).forward.energy)
    summary = fs.energy_summary(energy).set_index("choice")
    reference = summary.loc["loop-closure:mode=forward"]
    assert reference.status == "ok"
    assert reference.max_kinetic_J > 1e-2  # it did swing: 0.05 s of free fall moves the arms
    assert reference.max_drift_J < 1e-10


def test_free_swing_over_the_design_duration_keeps_the_reference_energy(robot):
    # the whole swing of the study (0.3 s, max kinetic energy ~12 J): measured 4e-13 J; 1e-9 J is 1e-10 of
    # the kinetic energy, above RK4's error at its default step (3e-11 rad on the cycle) times |dE/dstate|
    energy = fs.free_swing(robot, fs.forward_choices(("loop-closure:mode=forward",)))
    summary = fs.energy_summary(energy).iloc[0]
    assert summary.status == "ok" and summary.max_kinetic_J > 1.0
    assert summary.max_drift_J < 1e-9


@pytest.fixture(scope="module")
def drawn(study, tmp_path_factory):
    """Figures 17 and 18 drawn once from the study: name -> (module, what make returned)."""
    out = tmp_path_factory.mktemp("figures")
    return {name: (module, module.make(study, out)) for name, module in
            (("fig17_forward_cycle", fig17_forward_cycle), ("fig18_forward_convergence", fig18_forward_convergence))}


def test_figures_and_captions(study, drawn):
    for module, data in drawn.values():
        png = [p for p in data["paths"] if p.endswith(".png")]
        assert png and all(open(p, "rb").read(8) == b"\x89PNG\r\n\x1a\n" for p in png)
        assert len(module.caption(data).split()) <= 60
    # the tables under the figures are the study's numbers
    cycle = read(ResultsDir(study).forward.cycle)
    rows = fig17_forward_cycle.table(drawn["fig17_forward_cycle"][1])
    assert [r["max abs Δθ (rad)"] for r in rows] == list(cycle.max_theta_error)
    assert [r["status"] for r in rows] == list(cycle.status)
    convergence = read(ResultsDir(study).forward.convergence)
    rows = fig18_forward_convergence.table(drawn["fig18_forward_convergence"][1])
    orders = convergence.groupby("choice", sort=False).order.first()
    assert [r["observed order"] for r in rows] == [f"{v:.2f}" for v in orders]


def test_section_quotes_the_tables(study, drawn):
    folder = ResultsDir(study).forward
    cycle, convergence, energy = read(folder.cycle), read(folder.convergence), read(folder.energy)
    figures = {name: {**data, "caption": module.caption(data), "table": module.table(data)}
               for name, (module, data) in drawn.items()}
    lines = forward_section.section(study, figures)
    assert lines[0] == "### Forward dynamics"
    drift = fs.energy_summary(energy).set_index("choice").max_drift_J
    orders = convergence[convergence.kind == "engine"].groupby("choice").order.first()
    for row in cycle.itertuples():
        label = forward_section._label(row.pipeline)
        table_row = next(line for line in lines if line.startswith(f"| {label} | {1e3 * row.step:g} |")
                         and "seconds" not in line)
        cells = [c.strip() for c in table_row.strip("|").split("|")]
        assert cells[2] == fmt(row.max_theta_error) and cells[4] == fmt(row.max_rel_omega_error)
        assert cells[6] == row.status and cells[8] == fmt(drift[row.choice])
        if row.choice in orders.index:
            assert cells[7] == f"{orders[row.choice]:.2f}"
    assert any("figures/fig17_forward_cycle.png" in line for line in lines)
    assert any("figures/fig18_forward_convergence.png" in line for line in lines)
    answer = forward_section.answer(study)
    assert len(answer) == 1
    assert all(fmt(v) in answer[0] for v in cycle.max_theta_error)


def test_no_tables_no_words(tmp_path):
    assert forward_section.answer(tmp_path) == []
    assert "Not run" in " ".join(forward_section.section(tmp_path, {}))


def test_bad_robot_is_one_line_and_no_file(tmp_path, capsys):
    out = tmp_path / "forward"
    assert main(["forward", "--robot", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.toml" in err[0]
    assert not out.exists()


def test_an_engine_that_misses_its_figure_is_named_with_its_numbers(study, tmp_path):
    # the same tables with the reference's figure set below its own measured error: the answer says it
    # does not reproduce the cycle within it, and the section quotes its error and its step study
    copy = tmp_path / "results"
    shutil.copytree(study, copy)
    folder = ResultsDir(copy).forward
    cycle = read(folder.cycle)
    row = cycle.index[cycle.pipeline == "loop-closure"][0]
    cycle.loc[row, "target_theta"] = 0.1 * cycle.loc[row, "max_theta_error"]
    cycle.to_csv(folder.cycle, index=False)
    answer = forward_section.answer(copy)[0]
    assert f"loop closure does not ({fmt(cycle.loc[row, 'max_theta_error'])} rad" in answer
    lines = forward_section.section(copy, {})
    convergence = read(folder.convergence)
    finest = convergence[(convergence.pipeline == "loop-closure") & (convergence.kind == "engine")].step.idxmin()
    why = next(line for line in lines if line.startswith("- loop closure:"))
    assert fmt(cycle.loc[row, "max_theta_error"]) in why
    assert fmt(convergence.loc[finest, "max_theta_error"]) in why
    assert "No engine misses" not in " ".join(lines)
