"""The committed-report check: every number of the committed report against the regenerated one, within
the tolerance of its kind; timings and provenance excluded."""

import json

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


CHAOTIC_REPORT = """# Title
## Figures
**Figure 12.** deviation in percent of peak: simplified: 9.8e-04 / 3.1e-03 %; simplified flarm=azimuth solver=lstsq: 2.5e+02 / 1.6e+02 %; exudyn velocity=raw: 65 / 4.3 %.
| simplified flarm=azimuth solver=lstsq | 1 | 96 | 1.59e-01 |
| simplified | 1 | 96 | 1.59e-11 |
"""
LABELS = ("simplified flarm=azimuth solver=lstsq",)


def test_numbers_of_a_chaotic_computation_compare_by_order_of_magnitude():
    """After a chaotic label (to the next ';', or its table row) a factor 5 is current (0.7 decade), a
    factor 20 is stale (1.3 decades); the same change elsewhere in the line is stale; counts stay exact."""
    moved = CHAOTIC_REPORT.replace("2.5e+02", "1.2e+03").replace("1.59e-01", "4.1e-01")
    assert compare_reports(CHAOTIC_REPORT, moved, LABELS) == []
    assert compare_reports(CHAOTIC_REPORT, moved)  # without the declaration: by value
    far = CHAOTIC_REPORT.replace("2.5e+02", "5.0e+03")
    assert [s.why for s in compare_reports(CHAOTIC_REPORT, far, LABELS)] == [
        "a chaotic number differs in order of magnitude"]
    # the default variant's numbers on the same line are still compared by value
    assert compare_reports(CHAOTIC_REPORT, CHAOTIC_REPORT.replace("3.1e-03", "6.2e-03"), LABELS)
    assert compare_reports(CHAOTIC_REPORT, CHAOTIC_REPORT.replace("| 1 | 96 | 1.59e-01", "| 1 | 97 | 1.59e-01"),
                           LABELS)


def test_a_number_printed_with_few_digits_agrees_to_its_last_digit():
    """4.3 -> 4.4 is one unit of the last printed digit (a rounding boundary crossed): current; 4.3 -> 4.5
    is stale. Integers (65) stay exact."""
    assert compare_reports(CHAOTIC_REPORT, CHAOTIC_REPORT.replace("4.3 %", "4.4 %")) == []
    assert compare_reports(CHAOTIC_REPORT, CHAOTIC_REPORT.replace("4.3 %", "4.5 %"))
    assert compare_reports(CHAOTIC_REPORT, CHAOTIC_REPORT.replace("65 /", "66 /"))


def test_the_writers_sidecar_declares_the_chaotic_labels(tmp_path, capsys):
    """write_reproducibility lists the azimuth/lstsq diagnostic (its spec declares it chaotic) and not the
    exact pipeline; stale reads it beside the regenerated report."""
    import pandas as pd

    from study.report.writer import write_reproducibility

    metrics = pd.DataFrame({"pipeline": ["simplified", "simplified"], "v_flarm": ["spin", "azimuth"],
                            "v_solver": ["block", "lstsq"]})
    sidecar = json.loads(write_reproducibility(metrics, tmp_path / "new.md").read_text())
    assert "simplified flarm=azimuth solver=lstsq" in sidecar["chaotic_labels"]
    from study.pipelines import get_spec

    spec = get_spec("simplified")
    declared = [spec.tolerances(spec.resolve(v)) for v in ({"flarm": "azimuth", "solver": "lstsq"},
                                                            {"orientation": "euler313", "solver": "linsolve"})]
    assert "simplified" not in sidecar["chaotic_labels"]
    # and the paper path's own chaotic choice (the 3-1-3 angles under linsolve), run there but not swept
    assert "simplified orientation=euler313 position=integrate solver=linsolve" in sidecar["chaotic_labels"]
    assert sidecar["decades"] == max(t.decades for d in declared for t in d.values())
    (tmp_path / "old.md").write_text(CHAOTIC_REPORT)
    (tmp_path / "new.md").write_text(CHAOTIC_REPORT.replace("2.5e+02", "1.2e+03"))
    args = ["stale", "--committed", str(tmp_path / "old.md"), "--now", str(tmp_path / "new.md")]
    assert main(args) == 0
    (tmp_path / "new.md").write_text(CHAOTIC_REPORT.replace("9.8e-04", "9.9e-03"))  # a tampered number
    assert main(args) == 1


def test_rows_of_a_timing_table_are_not_compared_and_other_tables_are():
    # a bench table's rows hold only numbers: its header says they are timings, so none of its rows is a
    # result; a table of results right after it is compared as before
    tables = ("| pipeline | µs per sample | × simplified |\n|---|---|---|\n| simplified | 28.8 | 1.00 |\n\n"
              "| model | max error (mm) |\n|---|---|\n| reference | 0.816 |\n")
    assert compare_reports(tables, tables.replace("28.8 | 1.00", "35.1 | 1.31")) == []
    assert [s.regenerated for s in compare_reports(tables, tables.replace("0.816", "0.836"))] == ["0.836"]
