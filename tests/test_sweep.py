"""Sweeps: metrics per case and chain, recorded failures, the verified cache (resume, no rework, corrupt
entries recomputed), the folder lock, aggregates that never vouch for another sweep, parallel runs; and the
regression comparison (drift, missing and new rows, a gutted baseline)."""

import json

import pandas as pd
import pytest

from study.experiments import regress
from study.experiments.cases import PipelineChoice, build_cases, line_paths, parse_range
from study.errors import StudyError, VariantError
from study.io import atomic_path, read_metrics, write_csv
from study.paths import SweepDir
from study.experiments.sweep import code_fingerprint, folder_lock, paper_comparison, sweep

SHORT = dict(duration=0.02, dt=1e-3)


def lc_cases(plans, elevations, choice="loop-closure", **kw):
    return build_cases([PipelineChoice.parse(choice)], line_paths(plans, elevations, **(SHORT | kw)))


def test_metrics_rows_cache_and_resume(robot, tmp_path):
    cases = lc_cases([0.0, 45.0, 90.0], [0.0, 45.0])
    first = sweep(cases, robot, tmp_path, progress=False)
    assert (first.n_cases, first.n_run, first.n_cached) == (6, 6, 0)
    table = pd.read_csv(tmp_path / "metrics.csv")
    assert len(table) == 18 and set(table.chain) == {1, 2, 3}
    assert (table.max_abs_omega_error == 0).all()  # the reference against itself
    before = {name: (tmp_path / name).stat().st_mtime_ns for name in ("metrics.csv", "samples.csv.gz")}
    again = sweep(cases, robot, tmp_path, progress=False)
    assert again.n_run == 0 and again.n_cached == 6
    # nothing ran: the aggregate tables are left as they are (no work), and still hold every case
    assert {name: (tmp_path / name).stat().st_mtime_ns for name in before} == before
    assert len(again.metrics) == 18
    # a different set of cases (a subset, all cached) rebuilds the aggregate for exactly those cases
    subset = sweep(cases[:2], robot, tmp_path, progress=False)
    assert subset.n_run == 0 and len(pd.read_csv(tmp_path / "metrics.csv")) == 6
    sweep(cases, robot, tmp_path, progress=False)
    # an interrupted sweep: one case's completion record is gone, only that case runs again
    next((tmp_path / "cases").glob("*.done.json")).unlink()
    resumed = sweep(cases, robot, tmp_path, progress=False)
    assert resumed.n_run == 1
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "metrics.csv").drop(columns=["us_per_sample"]),
                                  table.drop(columns=["us_per_sample"]))
    samples = pd.read_csv(tmp_path / "samples.csv.gz")
    assert len(samples) == 6 * 21 * 3


def test_corrupt_cached_case_is_recomputed_never_used(robot, tmp_path, capsys):
    """Regression (issue 16): a cached case cut to its header, or a changed value, was used as it was."""
    cases = lc_cases([0.0, 90.0], [45.0])
    sweep(cases, robot, tmp_path, progress=False)
    good = read_metrics(tmp_path / "metrics.csv")
    first, second = sorted((tmp_path / "cases").glob("*.metrics.csv"))[:2]
    first.write_text(first.read_text().splitlines()[0] + "\n")  # cut to its header
    edited = read_metrics(second)
    edited.loc[0, "max_abs_theta_error"] = 0.5  # a changed value
    write_csv(edited, second)
    again = sweep(cases, robot, tmp_path, progress=False)
    assert again.n_run == 2 and again.n_recomputed == 2
    assert "2 cached cases" in capsys.readouterr().err
    pd.testing.assert_frame_equal(read_metrics(tmp_path / "metrics.csv").drop(columns=["us_per_sample", "setup_ms"]),
                                  good.drop(columns=["us_per_sample", "setup_ms"]))


def test_rerun_never_keeps_another_sweeps_tables(robot, tmp_path):
    """Regression (issue 16): sweep A, then sweep B on the same folder killed after it replaced
    metrics.csv and before manifest.json; rerunning A kept B's rows."""
    a = lc_cases([0.0], [45.0])
    b = lc_cases([0.0, 60.0, 120.0], [45.0])
    sweep(a, robot, tmp_path, progress=False)
    folder = SweepDir(tmp_path)
    manifest_a = folder.manifest.read_text()
    sweep(b, robot, tmp_path, progress=False)
    folder.manifest.write_text(manifest_a)  # as if B was killed before its manifest was written
    rerun = sweep(a, robot, tmp_path, progress=False)
    assert len(rerun.metrics) == 3 and len(read_metrics(folder.metrics)) == 3
    # a table cut short is not kept either
    folder.metrics.write_text(folder.metrics.read_text().splitlines()[0] + "\n")
    assert len(sweep(a, robot, tmp_path, progress=False).metrics) == 3
    assert len(read_metrics(folder.metrics)) == 3


def test_second_sweep_on_a_folder_is_refused_and_stale_temporaries_go(robot, tmp_path):
    folder = SweepDir(tmp_path)
    with folder_lock(folder):
        with pytest.raises(StudyError, match="another sweep is writing"):
            sweep(lc_cases([0.0], [45.0]), robot, tmp_path, progress=False)
    (tmp_path / "cases").mkdir(exist_ok=True)
    stale = tmp_path / "cases" / ".abc.metrics.csv.x1.tmp"
    stale.write_text("partial")
    sweep(lc_cases([0.0], [45.0]), robot, tmp_path, progress=False)
    assert not stale.exists()


def test_failing_case_is_recorded_and_sweep_goes_on(robot, tmp_path):
    cases = lc_cases([0.0], [-80.0, 0.0], duration=0.7)  # -80 deg leaves at 0.603 s
    result = sweep(cases, robot, tmp_path, progress=False)
    table = read_metrics(tmp_path / "metrics.csv")
    failed = table[table.status == "failed"]
    assert result.n_failed == 1 and len(failed) == 3
    assert "leaves the workspace" in failed.message.iloc[0]
    assert (table[table.elevation == 0.0].status == "ok").all()


def test_parallel_jobs_give_the_same_metrics(robot, tmp_path):
    cases = lc_cases([0.0, 120.0], [30.0])
    sweep(cases, robot, tmp_path / "serial", progress=False)
    sweep(cases, robot, tmp_path / "parallel", jobs=2, progress=False)
    a = pd.read_csv(tmp_path / "serial" / "metrics.csv").drop(columns=["us_per_sample", "setup_ms"])
    b = pd.read_csv(tmp_path / "parallel" / "metrics.csv").drop(columns=["us_per_sample", "setup_ms"])
    pd.testing.assert_frame_equal(a, b)


def test_variant_columns_beside_the_label(robot, tmp_path):
    cases = (lc_cases([30.0], [45.0]) + lc_cases([30.0], [45.0], choice="simplified:solver=lstsq"))
    sweep(cases, robot, tmp_path, progress=False)
    table = read_metrics(tmp_path / "metrics.csv")
    simplified = table[table.pipeline == "simplified"]
    assert set(simplified.v_solver) == {"lstsq"} and set(simplified.v_flarm) == {"spin"}
    assert set(table[table.pipeline == "loop-closure"].v_solver) == {""}
    assert set(simplified.label) == {"simplified solver=lstsq"}
    samples = pd.read_csv(tmp_path / "samples.csv.gz", keep_default_na=False)
    assert set(samples[samples.pipeline == "simplified"].v_solver) == {"lstsq"}


def test_unknown_variant_is_refused_before_any_work():
    with pytest.raises(VariantError, match="no variant key 'foo'"):
        lc_cases([0.0], [0.0], choice="loop-closure:foo=bar")


def test_range_parsing_and_bounded_grids():
    assert parse_range("0:355:5")[-1] == 355.0 and len(parse_range("0:355:5")) == 72
    assert parse_range("0,20,45") == [0.0, 20.0, 45.0]
    for text in ("10:0:5", "0:inf:5", "nan", ","):
        with pytest.raises(StudyError, match="START:STOP:STEP"):
            parse_range(text)
    for text in ("0:1e308:1", "0:360:1e-300"):  # regression: these grew to 10 GiB
        with pytest.raises(StudyError, match="more than"):
            parse_range(text)
    with pytest.raises(StudyError, match="more than the limit"):
        build_cases([PipelineChoice.parse("loop-closure")], line_paths(parse_range("0:359:1"), [0.0]),
                    max_cases=100)


def test_atomic_write_leaves_nothing_on_error(tmp_path):
    target = tmp_path / "table.csv"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("partial")
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_regression_flags_drift_missing_new_and_failed(robot, tmp_path):
    sweep(lc_cases([0.0, 90.0], [45.0]), robot, tmp_path, progress=False)
    base = read_metrics(tmp_path / "metrics.csv")
    assert regress.compare(base.copy(), base).ok
    drifted = base.copy()
    drifted.loc[0, "max_abs_omega_error"] = 1e-6  # far above the loop closure's 1e-11 rad/s tolerance
    assert list(regress.compare(drifted, base).drifted.metric) == ["max_abs_omega_error"]
    tiny = base.copy()
    tiny.loc[0, "max_abs_omega_error"] = 1e-13  # roundoff-sized change: within tolerance
    assert regress.compare(tiny, base).ok
    assert len(regress.compare(base.iloc[3:], base).missing) == 3
    # rows new since the baseline fail too (regression: they were never compared)
    new = regress.compare(base, base.iloc[3:])
    assert len(new.new) == 3 and not new.ok
    failed = base.copy()
    failed.loc[0, "status"] = "failed"
    assert len(regress.compare(failed, base).failed) == 1


def test_gutted_or_infinite_baseline_fails(robot, tmp_path):
    """Regression (issue 16): a header-only baseline gave '0 rows compared ... 0 drifted' and exit 0; an
    inf in the baseline made the tolerance infinite."""
    sweep(lc_cases([0.0, 90.0], [45.0]), robot, tmp_path, progress=False)
    base = read_metrics(tmp_path / "metrics.csv")
    assert not regress.compare(base, base.iloc[:0]).ok
    infinite = base.copy()
    infinite.loc[0, "max_abs_omega_error"] = float("inf")
    result = regress.compare(base, infinite)
    assert not result.ok and any("not finite" in p for p in result.baseline_problems)
    doubled = pd.concat([base, base.iloc[:1]], ignore_index=True)
    assert any("expected each" in p for p in regress.compare(base, doubled).baseline_problems)


def test_dask_scheduler_runs_the_same_cases(robot, tmp_path):
    distributed = pytest.importorskip("distributed")  # installed by `make setup` (extra 'dask')
    cases = lc_cases([0.0, 60.0], [20.0])
    sweep(cases, robot, tmp_path / "local", progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        sweep(cases, robot, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    a = pd.read_csv(tmp_path / "local" / "metrics.csv").drop(columns=["us_per_sample", "setup_ms"])
    b = pd.read_csv(tmp_path / "dask" / "metrics.csv").drop(columns=["us_per_sample", "setup_ms"])
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:1", "not a scheduler::"])
def test_unreachable_or_malformed_scheduler_is_one_line_error(robot, tmp_path, monkeypatch, address):
    pytest.importorskip("distributed")
    from study.experiments.sweep import execute as sweep_execute
    monkeypatch.setattr(sweep_execute, "DASK_CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(StudyError, match="cannot reach the Dask scheduler"):
        sweep(lc_cases([0.0], [0.0]), robot, tmp_path, scheduler=address, progress=False)


def test_cache_key_follows_the_inputs(robot):
    """A changed robot, variant or path is a different case; the same inputs are the same case."""
    import dataclasses

    fingerprint = code_fingerprint("loop-closure")
    case = lc_cases([30.0], [45.0])[0]
    other_robot = dataclasses.replace(robot, L=0.371)
    simplified = lc_cases([30.0], [45.0], choice="simplified")[0]
    lstsq = lc_cases([30.0], [45.0], choice="simplified:solver=lstsq")[0]
    assert case.key(robot, fingerprint) == lc_cases([30.0], [45.0])[0].key(robot, fingerprint)
    assert case.key(robot, fingerprint) != case.key(other_robot, fingerprint)
    shorter = dataclasses.replace(case, path=dataclasses.replace(case.path, dt=5e-4))
    assert case.key(robot, fingerprint) != shorter.key(robot, fingerprint)
    assert simplified.key(robot, fingerprint) != lstsq.key(robot, fingerprint)
    assert case.key(robot, fingerprint) != case.key(robot, "another code version")
    # each pipeline's fingerprint covers its own declared sources and engines
    assert code_fingerprint("exudyn") != code_fingerprint("mujoco") != code_fingerprint("loop-closure")


def test_paper_comparison_pairs_simplified_with_the_typical_model(robot, tmp_path):
    """Only against the typical model proper (rods, projected velocities): a short path where both run."""
    cases = (lc_cases([45.0], [45.0], choice="simplified") + lc_cases([45.0], [45.0], choice="exudyn")
             + lc_cases([45.0], [45.0], choice="exudyn:velocity=raw"))
    sweep(cases, robot, tmp_path, progress=False)
    table = pd.read_csv(tmp_path / "paper_comparison.csv")
    assert list(table.chain) == [1, 2, 3] and set(table.label) == {"simplified"}
    samples = pd.read_csv(tmp_path / "samples.csv.gz", keep_default_na=False)
    s = samples[samples.label == "simplified"].set_index(["t", "chain"]).omega
    e = samples[samples.label == "exudyn"].set_index(["t", "chain"]).omega
    expected = (s - e).abs().groupby("chain").max()
    # 12 significant digits in samples.csv.gz: the table is computed before rounding
    assert table.max_abs_omega_difference.to_numpy() == pytest.approx(expected.to_numpy(), abs=1e-9)


def test_regress_command_exits_nonzero_on_drift_and_prints_it(robot, tmp_path, monkeypatch, capsys):
    """`delta-study regress` end to end on a one-case preset: a clean rerun passes, a baseline with a
    changed metric makes it print the drift and exit 1."""
    from study.cli import main
    from study.experiments import design as presets
    tiny = presets.Preset("baseline", (presets.Block(tuple(line_paths([30.0], [45.0])), ("loop-closure",)),))
    monkeypatch.setitem(presets.PRESETS, "baseline", tiny)
    baseline = tmp_path / "baseline"
    sweep(tiny.cases(robot.name), robot, baseline, progress=False)
    args = ["regress", "--baseline", str(baseline), "--out", str(tmp_path / "rerun")]
    assert main(args) == 0
    assert "0 metric values drifted" in capsys.readouterr().out
    table = read_metrics(baseline / "metrics.csv")
    table.loc[table.chain == 2, "max_abs_theta_error"] = 1e-6
    write_csv(table, baseline / "metrics.csv")
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "1 metric values drifted" in out and "max_abs_theta_error" in out
    write_csv(table.iloc[:0], baseline / "metrics.csv")  # a gutted baseline fails
    assert main(args) == 1
    assert json.loads((tmp_path / "rerun" / "manifest.json").read_text())["n_cases"] == 1


def test_case_keys_that_look_like_numbers_stay_text(tmp_path):
    """Regression: the hex key '723874895715e1105373' was read back as a float (inf) and the aggregation
    could not find its case."""
    write_csv(pd.DataFrame({"case": ["723874895715e1105373", "00000000000000000012"], "label": ["a", "b"],
                            "message": ["", ""], "status": ["ok", "ok"]}), tmp_path / "m.csv")
    assert list(read_metrics(tmp_path / "m.csv").case) == ["723874895715e1105373", "00000000000000000012"]
