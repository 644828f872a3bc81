"""Sweeps: metrics per case and chain, recorded failures, the verified cache (resume, no rework, corrupt
entries recomputed), the folder lock, aggregates that never vouch for another sweep, parallel runs; and the
regression comparison (drift, missing and new rows, a gutted baseline)."""

import json

import numpy as np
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
    first = sweep(cases, robot, tmp_path, progress=False, samples=True)
    assert (first.n_cases, first.n_run, first.n_cached) == (6, 6, 0)
    table = pd.read_csv(tmp_path / "metrics.csv")
    assert len(table) == 18 and set(table.chain) == {1, 2, 3}
    assert (table.max_abs_omega_error == 0).all()  # the reference against itself
    before = {name: (tmp_path / name).stat().st_mtime_ns for name in ("metrics.csv", "samples.csv.gz")}
    again = sweep(cases, robot, tmp_path, progress=False, samples=True)
    assert again.n_run == 0 and again.n_cached == 6
    # nothing ran: the aggregate tables are left as they are (no work), and still hold every case
    assert {name: (tmp_path / name).stat().st_mtime_ns for name in before} == before
    assert len(again.metrics) == 18
    # a different set of cases (a subset, all cached) rebuilds the aggregate for exactly those cases
    subset = sweep(cases[:2], robot, tmp_path, progress=False, samples=True)
    assert subset.n_run == 0 and len(pd.read_csv(tmp_path / "metrics.csv")) == 6
    sweep(cases, robot, tmp_path, progress=False, samples=True)
    # an interrupted sweep: one case's completion record is gone, only that case runs again
    next((tmp_path / "cases").glob("*.done.json")).unlink()
    resumed = sweep(cases, robot, tmp_path, progress=False, samples=True)
    assert resumed.n_run == 1
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "metrics.csv").drop(columns=["us_per_sample"]),
                                  table.drop(columns=["us_per_sample"]))
    samples = pd.read_csv(tmp_path / "samples.csv.gz")
    assert len(samples) == 6 * 21 * 3


def test_corrupt_cached_case_is_recomputed_never_used(robot, tmp_path, capsys):
    """Regression: a cached case cut to its header, or a changed value, was used as it was."""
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
    """Regression: sweep A, then sweep B on the same folder killed after it replaced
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


def test_the_rows_a_sweep_computes_give_the_table_its_cache_files_give(robot, tmp_path):
    # the sweep aggregates the rows it has just computed without reading their cache files back: the table
    # must be the same bytes as one built from those files (a failed case, variant and text columns included)
    cases = (lc_cases([0.0], [-80.0, 30.0], duration=0.7) + lc_cases([30.0], [45.0], choice="simplified:solver=lu")
             + lc_cases([30.0], [45.0], choice="lumped-mass"))
    first = sweep(cases, robot, tmp_path, progress=False)
    assert first.n_run == 4 and first.n_failed == 1
    computed = (tmp_path / "metrics.csv").read_bytes()
    (tmp_path / "manifest.json").unlink()  # the tables are rebuilt, every case from its cache file
    again = sweep(cases, robot, tmp_path, progress=False)
    assert again.n_run == 0 and (tmp_path / "metrics.csv").read_bytes() == computed
    pd.testing.assert_frame_equal(first.metrics, again.metrics)  # and the same frame, types included


@pytest.mark.parametrize("choice", ["loop-closure", "simplified:solver=lu", "lumped-mass", "mujoco"])
def test_a_cases_stored_samples_are_its_tidy_table_number_for_number(robot, choice):
    # sample_values builds the stored columns from the runs' arrays; they must be the tidy table's (the
    # pipelines above differ in what they return: alpha, tau, cond, rank, and the lumped-mass model's none)
    from study.experiments.compare import compare
    from study.experiments.sweep.execute import SAMPLE_VALUES, sample_values

    case = lc_cases([30.0], [45.0], choice=choice)[0]
    comparison = compare(robot, case, case.pipeline, dict(case.variant))
    expected = comparison.samples().reindex(columns=list(SAMPLE_VALUES)).to_numpy(dtype=float)
    got = sample_values(comparison)
    assert list(got.columns) == list(SAMPLE_VALUES) and (got.dtypes == float).all()
    np.testing.assert_array_equal(got.to_numpy(), expected)  # exact: the same numbers, NaN where none


def test_parallel_jobs_give_the_same_metrics(robot, tmp_path):
    cases = lc_cases([0.0, 120.0], [30.0])
    sweep(cases, robot, tmp_path / "serial", progress=False)
    sweep(cases, robot, tmp_path / "parallel", jobs=2, progress=False)
    a = pd.read_csv(tmp_path / "serial" / "metrics.csv").drop(columns=["us_per_sample", "setup_ms"])
    b = pd.read_csv(tmp_path / "parallel" / "metrics.csv").drop(columns=["us_per_sample", "setup_ms"])
    pd.testing.assert_frame_equal(a, b)


def test_variant_columns_beside_the_label(robot, tmp_path):
    cases = (lc_cases([30.0], [45.0]) + lc_cases([30.0], [45.0], choice="simplified:solver=lstsq"))
    sweep(cases, robot, tmp_path, progress=False, samples=True)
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
    for text in ("10:0:5", "0:inf:5", "nan", ",", "0:3_60:5", "4_5"):  # digit groups: "4_5" was read as 45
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
    """Regression: a header-only baseline gave '0 rows compared ... 0 drifted' and exit 0; an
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
    distributed = pytest.importorskip("distributed")  # installed by `make setup-test` (extra 'dask')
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
    sweep(cases, robot, tmp_path, progress=False, samples=True)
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


# ---- bad inputs, tampered caches, failed sweeps ----

import contextlib
import dataclasses
import errno
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from study.paths import ROOT

#: Seconds before a test that would hang (a FIFO opened for reading, /dev/zero read to its end) fails
#: instead; a guard against a hang, not a timing (the sweeps below take a few seconds on a loaded machine).
HANG_GUARD_S = 120


class StillBlocked(BaseException):
    """Raised by ``hang_guard``: not an OSError (TimeoutError is one, and the code under test may catch those)
    nor an Exception, so that no handler of the code under test takes it for an ordinary failure."""


@contextlib.contextmanager
def hang_guard(seconds=HANG_GUARD_S):
    def alarm(signum, frame):
        signal.alarm(5)  # and again, should something catch it and block once more
        raise StillBlocked(f"still blocked after {seconds} s")
    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _tree_copy(dest: Path) -> Path:
    """A copy of the project's code (study/ and the metadata): another clone of the same commit."""
    shutil.copytree(ROOT / "study", dest / "study", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", dest / "pyproject.toml")
    return dest


def _fingerprint_in(tree: Path, pipeline: str) -> str:
    code = ("import sys, study; from study.experiments.sweep import code_fingerprint; "
            "assert study.__file__.startswith(sys.argv[1]), study.__file__; print(code_fingerprint(sys.argv[2]))")
    env = {**os.environ, "PYTHONPATH": str(tree), "PYTHONDONTWRITEBYTECODE": "1"}
    out = subprocess.run([sys.executable, "-c", code, str(tree), pipeline], cwd=tree, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_code_fingerprint_is_the_same_in_two_clones_and_follows_one_byte(tmp_path):
    """Regression: the fingerprint hashed absolute file paths, so the same commit in two clones gave
    different case keys and a cache never served another clone."""
    a, b = _tree_copy(tmp_path / "a"), _tree_copy(tmp_path / "b")
    in_a = _fingerprint_in(a, "lumped-mass")
    assert in_a == _fingerprint_in(b, "lumped-mass") == code_fingerprint("lumped-mass")
    source = b / "study" / "pipelines" / "lumped_mass.py"  # one of the pipeline's declared sources
    source.write_bytes(source.read_bytes() + b" ")
    assert _fingerprint_in(b, "lumped-mass") != in_a  # clone a is unchanged: its fingerprint as computed above


def _replace_by_fifo(path: Path) -> None:
    path.unlink()
    os.mkfifo(path)


def _replace_by_link(path: Path, target) -> None:
    path.unlink()
    path.symlink_to(target)


def test_cached_case_that_is_a_fifo_a_dev_zero_link_or_a_link_is_recomputed(robot, tmp_path):
    """Regression: a cached case replaced by a FIFO or a link to /dev/zero hung the sweep; a symlinked
    cached case (its own content, moved aside) failed the sweep instead of being recomputed."""
    cases = lc_cases([0.0, 60.0, 120.0], [45.0])
    sweep(cases, robot, tmp_path, progress=False)
    good = read_metrics(tmp_path / "metrics.csv").drop(columns=["us_per_sample", "setup_ms"])
    first, second, third = sorted((tmp_path / "cases").glob("*.done.json"))
    key = lambda done: done.name[: -len(".done.json")]  # noqa: E731
    _replace_by_fifo(tmp_path / "cases" / f"{key(first)}.metrics.csv")
    _replace_by_link(tmp_path / "cases" / f"{key(second)}.samples.npy", "/dev/zero")
    moved = tmp_path / "elsewhere.done.json"
    shutil.copy(third, moved)
    _replace_by_link(third, moved)
    with hang_guard():
        again = sweep(cases, robot, tmp_path, progress=False)
    assert (again.n_run, again.n_recomputed) == (3, 3)
    pd.testing.assert_frame_equal(read_metrics(tmp_path / "metrics.csv").drop(columns=["us_per_sample", "setup_ms"]),
                                  good)
    assert all(p.is_file() and not p.is_symlink() for p in (tmp_path / "cases").iterdir())
    assert moved.is_file()  # the link's target is left alone


def test_aggregate_table_or_manifest_that_is_a_fifo_is_rebuilt(robot, tmp_path):
    """Regression: a FIFO in place of metrics.csv hung the rerun instead of being rebuilt."""
    cases = lc_cases([0.0, 90.0], [45.0])
    sweep(cases, robot, tmp_path, progress=False)
    good = (tmp_path / "metrics.csv").read_text()
    for name in ("metrics.csv", "manifest.json"):
        _replace_by_fifo(tmp_path / name)
        with hang_guard():
            again = sweep(cases, robot, tmp_path, progress=False)
        assert again.n_run == 0 and (tmp_path / name).is_file()
        assert (tmp_path / "metrics.csv").read_text() == good
        assert json.loads((tmp_path / "manifest.json").read_text())["n_cases"] == 2


def _no_inertia(robot):
    return dataclasses.replace(robot, inertia=None, name="no-inertia")


@pytest.mark.parametrize("what", ["negative payload", "payload without inertia", "missing csv", "fifo csv",
                                  "dev zero csv", "malformed scheduler"])
def test_sweep_refused_before_running_leaves_no_folder_and_no_lock(robot, tmp_path, monkeypatch, what):
    """Regression: --payload -1, a payload on a robot without [inertia], a bad --scheduler or a missing CSV
    left the sweep's folder and its .lock behind; a FIFO CSV hung it and /dev/zero grew to gigabytes."""
    out = tmp_path / "new" / "sweep"
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    csv_path = {"missing csv": str(tmp_path / "none.csv"), "fifo csv": str(fifo), "dev zero csv": "/dev/zero"}
    kw, robot_used, words = {}, robot, {"negative payload": "payload", "payload without inertia": "inertia",
                                        "malformed scheduler": "Dask scheduler"}.get(what, "CSV path file")
    if what in csv_path:
        from study.delta.trajectory import PathSpec
        cases = build_cases([PipelineChoice.parse("loop-closure")], [PathSpec(kind="csv", csv=csv_path[what])])
    else:
        payload = -1.0 if what == "negative payload" else 1.0
        cases = build_cases([PipelineChoice.parse("loop-closure")], line_paths([0.0], [45.0], **SHORT),
                            payloads=(payload,))
    if what == "payload without inertia":
        robot_used = _no_inertia(robot)
    if what == "malformed scheduler":
        pytest.importorskip("distributed")
        from study.experiments.sweep import execute as sweep_execute
        monkeypatch.setattr(sweep_execute, "DASK_CONNECT_TIMEOUT_S", 1.0)
        kw["scheduler"] = "not a scheduler::"
    with hang_guard(), pytest.raises(StudyError) as info:
        sweep(cases, robot_used, out, progress=False, **kw)
    assert words in str(info.value) and "\n" not in str(info.value)
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("existing", [False, True])
def test_full_disk_on_the_first_case_leaves_no_empty_cases_folder(robot, tmp_path, monkeypatch, existing):
    """Regression: ENOSPC while storing the first case left an empty cases/ folder (and the .lock)."""
    import study.io

    out = tmp_path / "sweep"
    if existing:
        out.mkdir()
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(study.io, "dump_csv", full)
    with pytest.raises(StudyError, match="No space left"):
        sweep(lc_cases([0.0], [45.0]), robot, out, progress=False)
    assert out.exists() == existing
    if existing:
        assert list(out.iterdir()) == []
