"""The committed-report check: every number of the committed report against the regenerated one, within
the tolerance of its kind; timings and provenance excluded."""

from study.cli import main
from study.report.stale import compare_reports

REPORT = """# Title
## The answer in brief
- exact: max |domega| 2.93e-12 rad/s over 144 paths; deviates by 2.71e-01 of peak.
- cost: 123.4 us/sample
## Provenance
date 2026-12-15
"""


def test_current_report_passes_and_noise_below_roundoff_is_ignored():
    now = REPORT.replace("2.93e-12", "4.1e-12").replace("123.4", "99.0").replace("2026-12-15", "2027-01-01")
    assert compare_reports(REPORT, now) == []
    # the third significant digit may move by rounding: 2.71e-01 -> 2.72e-01 is within 1 %
    assert compare_reports(REPORT, REPORT.replace("2.71e-01", "2.72e-01")) == []


def test_stale_numbers_and_text_are_listed():
    assert [s.why for s in compare_reports(REPORT, REPORT.replace("2.71e-01", "3.10e-01"))] == ["a number differs"]
    assert [s.why for s in compare_reports(REPORT, REPORT.replace("144 paths", "145 paths"))] == ["a number differs"]
    # an exact error that grew above roundoff is stale
    assert compare_reports(REPORT, REPORT.replace("2.93e-12", "2.93e-06"))
    assert compare_reports(REPORT, REPORT.replace("exact:", "wrong:"))[0].why == "the text differs"


def test_stale_command_exits_one_with_the_list(tmp_path, capsys):
    (tmp_path / "old.md").write_text(REPORT)
    (tmp_path / "new.md").write_text(REPORT.replace("2.71e-01", "3.10e-01"))
    args = ["stale", "--committed", str(tmp_path / "old.md"), "--now", str(tmp_path / "new.md")]
    assert main(args) == 1
    assert "1 stale numbers" in capsys.readouterr().out
    (tmp_path / "new.md").write_text(REPORT)
    assert main(args) == 0
