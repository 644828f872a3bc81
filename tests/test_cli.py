"""The command line: outputs, and one-line errors with a non-zero exit and no file left behind."""

import errno
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from study import cli
from study.cli import main
from study.report.writer import _timing_lines


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "study", *args], capture_output=True, text=True, timeout=120)


def test_run_writes_tidy_csv_and_provenance(tmp_path):
    out = tmp_path / "lc.csv"
    assert main(["run", "--pipeline", "loop-closure", "--out", str(out)]) == 0
    frame = pd.read_csv(out)
    for column in ("pipeline", "variant", "t", "chain", "theta", "omega", "residual", "cond", "rank"):
        assert column in frame.columns
    assert len(frame) == 251 * 3 and set(frame.chain) == {1, 2, 3}
    meta = json.loads((tmp_path / "lc.json").read_text())
    assert meta["path"]["plan"] == 45.0 and meta["provenance"]["packages"]["numpy"]
    assert meta["robot"]["Lf"] == 0.96


@pytest.mark.parametrize("args, message", [
    (["run", "--pipeline", "nope"], "unknown pipeline 'nope'"),
    (["run", "--pipeline", "loop-closure", "--variant", "flarm=spin"], "no variant key 'flarm'"),
    (["run", "--pipeline", "loop-closure", "--variant", "flarm"], "KEY=VALUE"),
    (["run", "--pipeline", "loop-closure", "--elevation", "-80", "--duration", "2"], "leaves the workspace"),
    (["run", "--pipeline", "loop-closure", "--dt", "0"], "dt must be a positive"),
    (["run", "--pipeline", "loop-closure", "--speed", "abc"], "invalid float value"),
    (["sweep", "--preset", "baseline", "--speed", "0.5"], "drop --speed or the preset"),
    (["run", "--pipeline", "simplified", "--variant", "orientation=euler313", "--variant", "solver=lu"], "singular"),
])
def test_errors_are_one_line_nonzero_and_leave_no_file(tmp_path, capsys, args, message):
    out = tmp_path / "x.csv"
    assert main([*args, "--out", str(out)]) != 0
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and message in err
    assert list(tmp_path.iterdir()) == []


def test_bad_robot_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot]\nname='x'\n")
    assert main(["describe", "--pipeline", "loop-closure", "--robot", str(bad)]) != 0
    assert "missing section" in capsys.readouterr().err


def test_subprocess_error_has_no_traceback(tmp_path):
    proc = run_cli("run", "--pipeline", "nope", "--out", str(tmp_path / "x.csv"))
    assert proc.returncode != 0
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr


def test_describe_and_bench_json(capsys):
    assert main(["describe", "--pipeline", "loop-closure", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["coordinates"] == 3 and info["dof"] == 3
    assert main(["bench", "--pipeline", "loop-closure", "--repeats", "2", "--duration", "0.01", "--json"]) == 0
    bench = json.loads(capsys.readouterr().out)
    assert bench["loop-closure"]["us_per_sample"] > 0


# ---- outputs are never unsafe or half-written; every failure is one line ----

def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    return err


def test_run_onto_a_folder_named_like_the_csv_leaves_no_json(tmp_path, capsys):
    (tmp_path / "x.csv").mkdir()
    assert main(["run", "--pipeline", "loop-closure", "--duration", "0.01", "--out", str(tmp_path / "x.csv")]) == 2
    assert "x.csv: it exists and is a folder" in _one_error_line(capsys)
    assert [p.name for p in tmp_path.iterdir()] == ["x.csv"]  # the old code left x.json beside it


def test_run_onto_a_symlink_or_a_device_is_refused(tmp_path, capsys):
    (tmp_path / "real.csv").write_text("mine\n")
    (tmp_path / "link.csv").symlink_to(tmp_path / "real.csv")
    assert main(["run", "--pipeline", "loop-closure", "--duration", "0.01", "--out", str(tmp_path / "link.csv")]) == 2
    assert "symbolic link" in _one_error_line(capsys)
    assert (tmp_path / "real.csv").read_text() == "mine\n" and not (tmp_path / "link.json").exists()
    os.mkfifo(tmp_path / "f.json")  # the companion file is checked too, before the run
    assert main(["run", "--pipeline", "loop-closure", "--duration", "0.01", "--out", str(tmp_path / "f.csv")]) == 2
    assert "f.json: it exists and is a FIFO" in _one_error_line(capsys)
    assert not (tmp_path / "f.csv").exists()


def test_run_on_a_full_disk_is_one_line_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    def partial_then_full(self, path, **kwargs):
        Path(path).write_text("pipeline,variant\n")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(pd.DataFrame, "to_csv", partial_then_full)
    out = tmp_path / "x.csv"
    assert main(["run", "--pipeline", "loop-closure", "--duration", "0.01", "--out", str(out)]) == 2
    assert _one_error_line(capsys) == f"error: cannot write {out}: No space left on device\n"
    assert list(tmp_path.iterdir()) == []


def test_unexpected_exception_is_one_line_internal_error_exit_3(monkeypatch, capsys):
    def bug(args):
        raise ValueError("first line\nsecond line")

    monkeypatch.setitem(cli.COMMANDS, "describe", bug)
    monkeypatch.delenv("DELTA_STUDY_DEBUG", raising=False)
    assert main(["describe", "--pipeline", "loop-closure"]) == cli.EXIT_INTERNAL
    err = _one_error_line(capsys)
    assert "internal error" in err and "ValueError: first line second line" in err


def test_os_error_on_a_named_file_is_exit_2(monkeypatch, capsys):
    def unreadable(args):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), "/some/results")

    monkeypatch.setitem(cli.COMMANDS, "describe", unreadable)
    assert main(["describe", "--pipeline", "loop-closure"]) == 2
    assert _one_error_line(capsys) == "error: cannot access /some/results: Permission denied\n"


def _warn_ten_times():
    # Ten distinct overflows (each at its own line, so the default filter would print every one, two
    # lines each) as numpy reports them: RuntimeWarning from a float64 square.
    big = np.float64(1e200)
    with np.errstate(over="warn"):
        for _ in range(10):
            warnings.warn_explicit("overflow encountered in square", RuntimeWarning, "fake.py", _ + 1)
        return big * big


def test_numerical_warnings_are_summed_up_in_one_line(monkeypatch, capsys):
    def noisy(args):
        _warn_ten_times()
        return 0

    monkeypatch.setitem(cli.COMMANDS, "describe", noisy)
    monkeypatch.delenv("DELTA_STUDY_DEBUG", raising=False)
    assert main(["describe", "--pipeline", "loop-closure"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("warning: 11 warnings while running (first: "
                                                   "RuntimeWarning: overflow encountered in square at fake.py:1)")

    def noisy_then_fails(args):
        _warn_ten_times()
        raise cli.StudyError("path leaves the workspace")

    monkeypatch.setitem(cli.COMMANDS, "describe", noisy_then_fails)
    assert main(["describe", "--pipeline", "loop-closure"]) == 2
    err = _one_error_line(capsys)
    assert err.startswith("error: path leaves the workspace [11 warnings") and err.endswith("to see each]\n")


def test_pipeline_status_still_sees_its_own_warnings(monkeypatch, capsys):
    # A pipeline that records warnings into its status (catch_warnings inside) keeps them: the CLI's
    # recording is the outer one and only gets what nobody inside caught.
    seen = []

    def records(args):
        with warnings.catch_warnings(record=True) as inner:
            warnings.simplefilter("always")
            _warn_ten_times()
        seen.append(len(inner))
        return 0

    monkeypatch.setitem(cli.COMMANDS, "describe", records)
    assert main(["describe", "--pipeline", "loop-closure"]) == 0
    assert seen == [11] and capsys.readouterr().err == ""


# ---- argument checks: empty law, variant keys twice, NAME:K=V in run, a grid counted before it is built ----

#: A one-case sweep (should a refusal not happen, the sweep is short).
ONE_SHORT_LINE = ["--plan", "0", "--elevation", "0", "--duration", "0.02"]


@pytest.mark.parametrize("args, message", [
    (["run", "--pipeline", "loop-closure", "--law", ""], "--law must name a motion law"),  # was the default law
    (["run", "--pipeline", "simplified", "--variant", "solver=lu", "--variant", "solver=lstsq"],
     "'solver' is given twice"),
    (["run", "--pipeline", "simplified:solver=lu,solver=lstsq"], "'solver' is given twice"),
    (["run", "--pipeline", "simplified:solver=lu", "--variant", "solver=lstsq"], "'solver' is given twice"),
    (["simulate", "--pipeline", "loop-closure", "--torque", "reference", "--variant", "mode=forward", "--variant",
      "mode=forward"], "'mode' is given twice"),
    (["sweep", "--pipeline", "simplified", "--variant", "solver=lu", "--variant", "solver=lu", *ONE_SHORT_LINE],
     "'solver' is given twice"),
    (["sweep", "--pipeline", "simplified:solver=lu", "--variant", "solver=lstsq", *ONE_SHORT_LINE], "contradicts"),
    (["sweep", "--pipeline", "loop-closure", "--law", "", "--plan", "0", "--elevation", "0"],
     "--law must name a motion law"),
])
def test_ambiguous_arguments_are_one_line_exit_2_and_leave_nothing(tmp_path, capsys, args, message):
    """Regression: --law '' meant the default law, and a variant key given twice was taken silently (the
    last one won)."""
    out = tmp_path / ("sweep" if args[0] == "sweep" else "x.csv")
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and message in err, err
    assert list(tmp_path.iterdir()) == []


def test_run_takes_the_variant_in_the_pipeline_name_as_sweep_does(tmp_path):
    """Regression: `run --pipeline NAME:K=V` was refused ('unknown pipeline') while `sweep` accepted it."""
    named, flagged = tmp_path / "named.csv", tmp_path / "flagged.csv"
    common = ["--law", "cycloidal", "--distance", "0.01", "--duration", "0.02"]
    assert main(["run", "--pipeline", "simplified:solver=lstsq", *common, "--out", str(named)]) == 0
    assert main(["run", "--pipeline", "simplified", "--variant", "solver=lstsq", *common, "--out", str(flagged)]) == 0
    assert json.loads(named.with_suffix(".json").read_text())["variant"]["solver"] == "lstsq"
    a, b = pd.read_csv(named), pd.read_csv(flagged)
    pd.testing.assert_frame_equal(a, b)  # the same pipeline, variant and path: the same numbers


def test_sweep_grid_is_counted_before_any_path_is_built(tmp_path, capsys, monkeypatch):
    """Regression: --plan 0:9999:1 --elevation 0:9999:1 built its 1e8 paths (2 GB and growing) before
    --max-cases was checked."""
    def built(*args, **kwargs):
        raise AssertionError("a path was built before the grid was counted")
    monkeypatch.setattr(cli, "_path_spec", built)
    out = tmp_path / "sweep"
    assert main(["sweep", "--pipeline", "loop-closure", "--plan", "0:9999:1", "--elevation", "0:9999:1",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "100000000 cases" in err and "more than the limit" in err and "\n" not in err, err
    assert not out.exists()


# Per-step timing: with DELTA_STUDY_TIMING set, a command that succeeds records its wall and CPU seconds (its
# worker processes' CPU included); a command that fails records nothing; the report lists the steps.


def test_a_successful_command_records_its_time_and_a_failed_one_nothing(tmp_path, monkeypatch, capsys):
    folder = tmp_path / "timing"
    monkeypatch.setenv(cli.TIMING_ENV, str(folder))
    assert cli.main(["pipelines"]) == 0
    record = json.loads((folder / "pipelines.json").read_text())
    assert record["command"] == "pipelines" and record["argv"] == ["pipelines"]
    assert record["wall_s"] >= 0.0 and record["cpu_s"] >= 0.0  # what they are is a benchmark's business
    assert cli.main(["sweep", "--jobs", "0", "--pipeline", "loop-closure", "--plan", "0",
                     "--out", str(tmp_path / "s")]) == cli.EXIT_ERROR
    assert not (folder / "sweep.json").exists()
    capsys.readouterr()


def test_the_report_lists_the_recorded_steps_in_their_order(tmp_path):
    timing = tmp_path / "timing"
    timing.mkdir()
    for step, wall in (("design", 40.0), ("sweep", 12.5)):
        (timing / f"{step}.json").write_text(json.dumps({"wall_s": wall, "cpu_s": 2 * wall, "finished": "t"}))
    (timing / "paper.json").write_text("{not json")  # a broken record is left out, not a failure
    lines = "\n".join(_timing_lines(tmp_path))
    assert lines.index("| sweep") < lines.index("| design") and "paper" not in lines
    assert "12.5" in lines and "80.0" in lines
    assert _timing_lines(tmp_path / "none") == []
