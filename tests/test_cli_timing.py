"""Per-step timing: with DELTA_STUDY_TIMING set, a command that succeeds records its wall and CPU seconds
(its worker processes' CPU included); a command that fails records nothing; the report lists the steps."""

import json

from study import cli
from study.report.writer import _timing_lines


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
