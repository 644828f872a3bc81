"""The regression's rule (declared tolerance + a multiple of the measured spread; solver-tolerance metrics
per case; chaotic metrics by order of magnitude), that it still fails on a one-line change of a pipeline's
numerics against the committed baseline, and its input validation (a text cell, a missing metric column,
a FIFO or a device as the baseline)."""

import json
import os

import numpy as np
import pytest

from study.cli import main
from study.experiments import design as presets
from study.experiments import regress
from study.experiments.cases import PipelineChoice, build_cases, line_paths
from study.experiments.sweep import sweep
from study.io import read_metrics, write_csv
from study.paths import BASELINE
from study.pipelines import lumped_mass
from study.pipelines.spec import CHAOTIC, SOLVER, Tolerance, chaotic

SHORT = dict(duration=0.02, dt=1e-3)


def lc_cases(plans, choice="loop-closure"):
    return build_cases([PipelineChoice.parse(choice)], line_paths(plans, [45.0], **SHORT))


@pytest.fixture
def base(robot, tmp_path):
    sweep(lc_cases([0.0, 90.0]), robot, tmp_path / "base", progress=False)
    return read_metrics(tmp_path / "base" / "metrics.csv")


def test_spread_widens_the_allowed_drift_by_its_multiple_only(base):
    """Loop closure: theta tolerance 1e-12 rad. A measured spread of 1e-10 rad allows SPREAD_MULTIPLE x
    1e-10 (+ 1e-12); a drift just below passes, just above fails; without the spread both fail."""
    spread = regress.measure_spread(base, [base])
    assert float(np.nanmax(spread.drop(columns=list(regress.KEY_COLUMNS)).to_numpy())) == 0.0  # itself
    spread["max_abs_theta_error"] = 1e-10
    allowed = 1e-12 + regress.SPREAD_MULTIPLE * 1e-10
    inside, outside = base.copy(), base.copy()
    inside.loc[0, "max_abs_theta_error"] += 0.9 * allowed
    outside.loc[0, "max_abs_theta_error"] += 1.1 * allowed
    assert regress.compare(inside, base, spread).ok
    assert list(regress.compare(outside, base, spread).drifted.metric) == ["max_abs_theta_error"]
    assert not regress.compare(inside, base).ok  # the declared 1e-12 rad alone


def test_measured_spread_is_the_largest_move_of_the_perturbed_reruns(base):
    one, two = base.copy(), base.copy()
    one.loc[1, "max_abs_omega_error"] += 3e-13
    two.loc[1, "max_abs_omega_error"] -= 5e-13
    spread = regress.measure_spread(base, [one, two])
    assert spread.loc[1, "max_abs_omega_error"] == pytest.approx(5e-13, rel=1e-3)
    assert spread.loc[0, "max_abs_omega_error"] == 0.0
    gone = base.copy()
    gone.loc[1, "max_abs_omega_error"] = np.nan  # computed in one run, not in the other
    with pytest.raises(ValueError, match="max_abs_omega_error"):
        regress.measure_spread(base, [gone])


def test_tolerance_kinds():
    solver = Tolerance(1.0, 1e-3, kind=SOLVER, of_case=lambda case: 1e-10 / case["dt"] ** 2)
    assert solver.allowed(2.0, {"dt": 1e-3}) == pytest.approx(1e-4 + 2e-3)
    assert solver.allowed(2.0) == pytest.approx(1.0 + 2e-3)  # no case: the declared atol
    assert solver.allowed(2.0, {"dt": float("nan")}) == pytest.approx(1.0 + 2e-3)
    assert all(t.kind == CHAOTIC and t.atol == 1e-9 for t in chaotic(1e-9).values())
    with pytest.raises(ValueError, match="unknown tolerance kind"):
        Tolerance(1.0, kind="fuzzy")


def test_chaotic_metrics_compare_by_order_of_magnitude(robot, tmp_path):
    """The azimuth/lstsq diagnostic is declared chaotic within 2 decades: a factor 50 passes (1.7
    decades), a factor 200 fails (2.3 decades); a status change fails whatever the values."""
    sweep(lc_cases([0.0], "simplified:flarm=azimuth,solver=lstsq"), robot, tmp_path, progress=False)
    base = read_metrics(tmp_path / "metrics.csv")
    assert regress.compare(base.copy(), base).ok
    metric = "max_abs_theta_error"
    base.loc[:, metric] = base[metric].clip(lower=1e-6)  # above the floor (1e-9) so that ratios count
    moved = base.copy()
    moved[metric] = base[metric] * 50.0
    assert regress.compare(moved, base).ok
    moved[metric] = base[metric] * 200.0
    drifted = regress.compare(moved, base).drifted
    assert len(drifted) == 3 and set(drifted.kind) == {CHAOTIC}
    status = base.copy()
    status.loc[0, "status"] = "ok" if base.loc[0, "status"] != "ok" else "inconsistent"
    assert len(regress.compare(status, base).failed) == 1


def test_exudyn_raw_rates_are_compared_against_their_newton_tolerance():
    """velocity=raw: the allowed acceleration drift is eps / (beta h^2) from Exudyn's Options
    (eps = 1e-10, rho_inf = 0.9: beta = 0.277), independent of the value's size; projected: fixed 1e-6."""
    from study.pipelines.exudyn import pipeline as exudyn_delta

    spec = exudyn_delta.SPEC
    raw = spec.tolerances(spec.resolve({"velocity": "raw"}))
    o = exudyn_delta.Options()
    rho = o.spectral_radius
    beta = 1.0 / (rho + 1.0) ** 2  # Chung-Hulbert: 1 - alpha_m + alpha_f = 2 / (rho + 1), beta = that^2 / 4
    case = {"dt": 1e-3, "peak_alpha": 2.0, "peak_tau": 4.0, "peak_omega": 1.0}
    expected = max(o.newton_absolute_tolerance, o.newton_relative_tolerance) / (beta * 1e-6)
    assert raw["max_abs_alpha_error"].kind == SOLVER
    assert raw["max_abs_alpha_error"].allowed(0.0, case) == pytest.approx(expected, rel=1e-12)
    assert raw["max_abs_tau_error"].allowed(0.0, case) == pytest.approx(expected * 2.0, rel=1e-12)
    projected = spec.tolerances(spec.resolve({}))
    assert projected["max_abs_alpha_error"].allowed(0.0, case) == 1e-6


def test_two_runs_at_a_solver_tolerance_may_differ_by_twice_it(robot, tmp_path):
    """Exudyn's raw rates: each run's Newton stops within its bound of the root, so two runs may differ by
    SOLVER_RUNS (2) x the one-run bound: 1.9 x passes, 2.1 x fails (no spread)."""
    sweep(lc_cases([0.0], "exudyn:velocity=raw"), robot, tmp_path, progress=False)
    base = read_metrics(tmp_path / "metrics.csv")
    metric = "max_abs_omega_error"
    row = base.iloc[0]
    bound = regress.tolerances_of(row, [c for c in base.columns if c.startswith("v_")])[metric].allowed(
        float(row[metric]), dict(row))
    for factor, ok in ((1.9, True), (2.1, False)):
        moved = base.copy()
        moved.loc[0, metric] += factor * bound
        assert regress.compare(moved, base).ok is ok, factor


def _committed_lumped_mass():
    """The committed baseline's and spread's lumped-mass rows, and the preset's lumped-mass cases."""
    old = regress.read_table(BASELINE.metrics, "baseline")
    spread = regress.read_table(BASELINE.root / regress.SPREAD_FILE, "baseline spread")
    cases = [c for c in presets.PRESETS["baseline"].cases("D3S-800") if c.pipeline == "lumped-mass"]
    return old[old.pipeline == "lumped-mass"], spread, cases


def test_committed_baseline_passes_and_a_one_line_numerics_change_fails(robot, tmp_path, monkeypatch):
    """Against the committed baseline and its measured spread: the lumped-mass cases rerun here agree; with
    the elbow share of the forearm's mass moved by 1e-6 relative (one constant of the pipeline), their
    torque errors move by ~1e-7 N m, far beyond the declared 1e-9 N m plus the measured spread."""
    old, spread, cases = _committed_lumped_mass()
    assert len(cases) > 0 and len(old) == 3 * len(cases)
    sweep(cases, robot, tmp_path / "clean", progress=False)
    assert regress.compare(read_metrics(tmp_path / "clean" / "metrics.csv"), old, spread).ok
    monkeypatch.setitem(lumped_mass.SPLITS, "half", 0.5 * (1.0 + 1e-6))
    sweep(cases, robot, tmp_path / "changed", progress=False)
    result = regress.compare(read_metrics(tmp_path / "changed" / "metrics.csv"), old, spread)
    assert not result.ok
    assert set(result.drifted.metric) >= {"max_abs_tau_error"}
    assert set(result.drifted.variant) == {"split=half"}


def test_committed_baseline_records_its_spread():
    manifest = json.loads(BASELINE.manifest.read_text())
    assert manifest["spread"]["perturbations"] == [dict(p) for p in regress.PERTURBATIONS]
    spread = regress.read_table(BASELINE.root / regress.SPREAD_FILE, "baseline spread")
    assert len(spread) == manifest["tables"]["metrics.csv"]["rows"]


# ---- input validation of `delta-study regress` (each reproduced the fault before the fix) -------------

def _one_case_baseline(robot, tmp_path, monkeypatch):
    tiny = presets.Preset("baseline", (presets.Block(tuple(line_paths([30.0], [45.0], **SHORT)),
                                                     ("loop-closure",)),))
    monkeypatch.setitem(presets.PRESETS, "baseline", tiny)
    folder = tmp_path / "baseline"
    sweep(tiny.cases(robot.name), robot, folder, progress=False)
    return folder, ["regress", "--baseline", str(folder), "--out", str(tmp_path / "rerun")]


def test_a_text_value_in_a_metric_cell_is_one_line_exit_2(robot, tmp_path, monkeypatch, capsys):
    """Was exit 3 (an internal error: float('abc') in the comparison)."""
    folder, args = _one_case_baseline(robot, tmp_path, monkeypatch)
    table = read_metrics(folder / "metrics.csv")
    table["max_abs_omega_error"] = table["max_abs_omega_error"].astype(object)
    table.loc[1, "max_abs_omega_error"] = "abc"
    write_csv(table, folder / "metrics.csv")
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "max_abs_omega_error" in err and "'abc'" in err and "metrics.csv" in err


def test_a_baseline_without_a_compared_metric_column_fails(robot, tmp_path, monkeypatch, capsys):
    """Was a pass: the comparison skipped a metric the baseline did not have."""
    folder, args = _one_case_baseline(robot, tmp_path, monkeypatch)
    table = read_metrics(folder / "metrics.csv")
    write_csv(table.drop(columns=["max_abs_alpha_error"]), folder / "metrics.csv")
    assert main(args) == 1
    assert "lacks the compared metric columns ['max_abs_alpha_error']" in capsys.readouterr().out


@pytest.mark.parametrize("kind", ["fifo", "dev-zero"])
def test_a_baseline_that_is_not_a_regular_file_is_refused(robot, tmp_path, monkeypatch, capsys, kind):
    """A FIFO hung the command (open waited for a writer); a link to /dev/zero read 2 GB."""
    folder, args = _one_case_baseline(robot, tmp_path, monkeypatch)
    (folder / "metrics.csv").unlink()
    if kind == "fifo":
        os.mkfifo(folder / "metrics.csv")
    else:
        os.symlink("/dev/zero", folder / "metrics.csv")
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a regular file" in err
