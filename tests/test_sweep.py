"""Sweeps: metrics per case and chain, recorded failures, the cache (resume, no rework), parallel runs,
atomic writes; and the regression comparison."""

import pandas as pd
import pytest

from study import regress
from study.errors import StudyError, VariantError
from study.io import atomic_path, read_metrics
from study.sweep import PipelineChoice, build_cases, parse_range, sweep

SHORT = dict(duration=0.02, dt=1e-3)


def lc_cases(plans, elevations, **kw):
    return build_cases([PipelineChoice.parse("loop-closure")], plans, elevations, **(SHORT | kw))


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
    # an interrupted sweep: one case's cache entry is gone, only that case runs again
    next((tmp_path / "cases").glob("*.metrics.csv")).unlink()
    resumed = sweep(cases, robot, tmp_path, progress=False)
    assert resumed.n_run == 1
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "metrics.csv").drop(columns=["us_per_sample"]),
                                  table.drop(columns=["us_per_sample"]))
    samples = pd.read_csv(tmp_path / "samples.csv.gz")
    assert len(samples) == 6 * 21 * 3


def test_failing_case_is_recorded_and_sweep_goes_on(robot, tmp_path):
    cases = lc_cases([0.0], [-80.0, 0.0], duration=0.7)  # -80 deg leaves at 0.603 s
    result = sweep(cases, robot, tmp_path, progress=False)
    table = pd.read_csv(tmp_path / "metrics.csv", keep_default_na=False)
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


def test_unknown_variant_is_refused_before_any_work(robot, tmp_path):
    with pytest.raises(VariantError, match="no variant key 'foo'"):
        build_cases([PipelineChoice.parse("loop-closure:foo=bar")], [0.0], [0.0])


def test_range_parsing():
    assert parse_range("0:355:5")[-1] == 355.0 and len(parse_range("0:355:5")) == 72
    assert parse_range("0,20,45") == [0.0, 20.0, 45.0]
    with pytest.raises(StudyError, match="START:STOP:STEP"):
        parse_range("10:0:5")
    with pytest.raises(StudyError, match="no cases"):
        build_cases([PipelineChoice.parse("loop-closure")], parse_range(","), [0.0])


def test_atomic_write_leaves_nothing_on_error(tmp_path):
    target = tmp_path / "table.csv"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("partial")
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_regression_flags_drift_missing_and_failed(robot, tmp_path):
    sweep(lc_cases([0.0, 90.0], [45.0]), robot, tmp_path, progress=False)
    base = read_metrics(tmp_path / "metrics.csv")
    assert regress.compare(base.copy(), base).ok
    drifted = base.copy()
    drifted.loc[0, "max_abs_omega_error"] = 1e-6  # far above the loop closure's 1e-11 rad/s tolerance
    assert list(regress.compare(drifted, base).drifted.metric) == ["max_abs_omega_error"]
    tiny = base.copy()
    tiny.loc[0, "max_abs_omega_error"] = 1e-13  # roundoff-sized change: within tolerance
    assert regress.compare(tiny, base).ok
    assert len(regress.compare(base.iloc[1:], base).missing) == 1
    failed = base.copy()
    failed.loc[0, "status"] = "failed"
    assert len(regress.compare(failed, base).failed) == 1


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


def test_unreachable_scheduler_is_one_line_error(robot, tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    from study import sweep as sweep_module
    monkeypatch.setattr(sweep_module, "DASK_CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(StudyError, match="cannot reach the Dask scheduler"):
        sweep(lc_cases([0.0], [0.0]), robot, tmp_path, scheduler="tcp://127.0.0.1:1", progress=False)


def test_cache_key_follows_the_inputs(robot):
    """A changed robot, variant or path is a different case; the same inputs are the same case."""
    import dataclasses

    from study.sweep import code_fingerprint
    fingerprint = code_fingerprint()
    case = lc_cases([30.0], [45.0])[0]
    other_robot = dataclasses.replace(robot, L=0.371)
    simplified = build_cases([PipelineChoice.parse("simplified")], [30.0], [45.0])[0]
    lstsq = build_cases([PipelineChoice.parse("simplified:solver=lstsq")], [30.0], [45.0])[0]
    assert case.key(robot, fingerprint) == lc_cases([30.0], [45.0])[0].key(robot, fingerprint)
    assert case.key(robot, fingerprint) != case.key(other_robot, fingerprint)
    assert case.key(robot, fingerprint) != dataclasses.replace(case, dt=5e-4).key(robot, fingerprint)
    assert simplified.key(robot, fingerprint) != lstsq.key(robot, fingerprint)
    assert case.key(robot, fingerprint) != case.key(robot, "another code version")


def test_paper_comparison_pairs_simplified_with_the_typical_model():
    from study.sweep import paper_comparison
    t = [0.0, 0.001]
    rows = []
    for pipeline, variant, omega in (("simplified", "flarm=azimuth", 1.0),
                                     ("exudyn", "rods=true velocity=projected", 0.75),
                                     ("exudyn", "rods=true velocity=raw", 0.7), ("exudyn", "rods=false", 0.0)):
        for k in t:
            for chain in (1, 2, 3):
                rows.append({"pipeline": pipeline, "variant": variant, "plan": 45.0, "elevation": 45.0, "t": k,
                             "chain": chain, "theta": 0.0, "omega": omega * chain})
    table = paper_comparison(pd.DataFrame(rows))
    # only against the typical model proper (rods, projected velocities): |1.0 - 0.75| * chain
    assert list(table.max_abs_omega_difference) == [0.25, 0.5, 0.75]
    assert paper_comparison(pd.DataFrame(columns=["pipeline"])).empty


def test_regress_command_exits_nonzero_on_drift_and_prints_it(robot, tmp_path, monkeypatch, capsys):
    """`delta-study regress` end to end on a one-case preset: a clean rerun passes, a baseline with a
    changed metric makes it print the drift and exit 1."""
    from study import sweep as sweep_module
    from study.cli import main
    from study.io import write_csv
    tiny = sweep_module.Preset("baseline", (((30.0,), (45.0,)),), choices=("loop-closure",))
    monkeypatch.setitem(sweep_module.PRESETS, "baseline", tiny)
    baseline = tmp_path / "baseline"
    sweep(tiny.cases(), robot, baseline, progress=False)
    args = ["regress", "--baseline", str(baseline), "--out", str(tmp_path / "rerun")]
    assert main(args) == 0
    assert "0 metric values drifted" in capsys.readouterr().out
    table = read_metrics(baseline / "metrics.csv")
    table.loc[table.chain == 2, "max_abs_theta_error"] = 1e-6
    write_csv(table, baseline / "metrics.csv")
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "1 metric values drifted" in out and "max_abs_theta_error" in out
