"""The report chain on a small study: figures and report.md are produced from results/ alone, and the
numbers in the report are the ones in the result files."""

import json
import re
import shutil

import numpy as np

import pandas as pd

from study.cli import main
from study.io import read_metrics, write_csv

from study.report.figures.common import fmt as _fmt
from study.experiments.cases import PipelineChoice, build_cases, line_paths
from study.experiments.sweep import sweep
from study.report.claims import PAPER_LITERAL, QUOTES, normalise
from study.report.figures import FIGURES

def test_report_from_small_results(small_results, study_report):
    # small_results and study_report: the session's small study and its report (tests/conftest.py)
    results = small_results
    text = (study_report / "report.md").read_text()
    # the sections in the order a reader needs them
    order = ["## The answer in brief", "## The paper's claims", "## Beyond the paper", "## Methods", "## Models",
             "## Figures", "## Provenance"]
    assert [text.index(s) for s in order] == sorted(text.index(s) for s in order)
    for figure in FIGURES:  # the small study holds every figure's input
        if figure != "anim_cycle":
            assert (study_report / "figures" / f"{figure}.png").exists(), figure
            assert not (study_report / "figures" / f"{figure}.svg").exists()  # PNG only (FORMATS)
    assert "not drawn" not in text
    # the claim about the stated model quotes the sweep's own number, over the paper's kind of path
    metrics = pd.read_csv(results / "sweep" / "metrics.csv")
    lines = metrics[(metrics.label == "simplified") & (metrics.path_kind == "line") & (metrics.law == "constant")]
    worst, n_lines = lines.max_abs_omega_error.max(), lines.path.nunique()
    assert n_lines == 4 and f"max abs domega {_fmt(worst)} rad/s over {n_lines} lines" in text
    # every caption is the figure module's own, from the numbers it drew
    from study.report.figures import fig5_deviation
    assert fig5_deviation.caption({"summary": {}}).startswith("**Figure 5.**")


def test_a_figure_without_its_input_is_said_not_drawn(small_results, tmp_path, monkeypatch):
    """No bench run and no convergence table in the results: the report says so instead of drawing (the two
    figures only, on a copy of the small study without those two inputs)."""
    from study.paths import ResultsDir
    from study.report import figures
    from study.report.writer import write_report

    results = _copy(small_results, tmp_path)
    ResultsDir(results).bench.unlink()
    ResultsDir(results).convergence.table.unlink()
    monkeypatch.setattr(figures, "FIGURES", ("fig6_cost", "fig7_convergence"))
    text = write_report(results, tmp_path / "report").read_text()
    assert "`fig6_cost`: not drawn" in text and "`fig7_convergence`: not drawn" in text
    assert not list((tmp_path / "report" / "figures").glob("*.png"))


def _copy(results, tmp_path):
    copy = tmp_path / "results"
    shutil.copytree(results, copy)
    return copy


def _report(results, out, capsys):
    code = main(["report", "--results", str(results), "--out", str(out)])
    return code, capsys.readouterr().err


def test_report_refuses_a_tampered_metric_in_one_line_and_writes_nothing(small_results, tmp_path, capsys):
    """Regression: max_abs_omega_error=0.5 edited into metrics.csv gave exit 0 and a report quoting 5.00e-01."""
    results = _copy(small_results, tmp_path)
    metrics = read_metrics(results / "sweep" / "metrics.csv")
    metrics.loc[metrics.label == "simplified", "max_abs_omega_error"] = 0.5
    write_csv(metrics, results / "sweep" / "metrics.csv")
    code, err = _report(results, tmp_path / "report", capsys)
    assert code == 2 and err.count("\n") == 1 and "metrics.csv" in err and "SHA-256" in err, err
    assert not (tmp_path / "report").exists()


def test_report_refuses_a_tampered_case_count(small_results, tmp_path, capsys):
    """Regression: n_cases=999999 edited into the manifest gave a report saying '999999 cases'."""
    results = _copy(small_results, tmp_path)
    manifest_path = results / "sweep" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    held, manifest["n_cases"] = manifest["n_cases"], 999999
    manifest_path.write_text(json.dumps(manifest))
    code, err = _report(results, tmp_path / "report", capsys)
    assert code == 2 and err.count("\n") == 1 and "999999 cases" in err and f"holds {held} " in err, err
    assert not (tmp_path / "report").exists()


def test_report_on_a_sweep_without_the_stated_model_says_what_is_missing(robot, small_results, tmp_path, capsys):
    """Regression: a custom sweep of the loop closure alone stopped the report with KeyError 'v_orientation'
    (exit 3), 8 figures drawn."""
    results = _copy(small_results, tmp_path)
    shutil.rmtree(results / "sweep")
    sweep(build_cases([PipelineChoice.parse("loop-closure")], line_paths([30.0], [45.0], duration=0.03)), robot,
          results / "sweep", progress=False)
    code, err = _report(results, tmp_path / "report", capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert "lacks what the report reads" in err and "'simplified'" in err and "v_orientation" in err, err
    assert not (tmp_path / "report").exists()


def _section(text: str, heading: str) -> str:
    start = text.index(heading + "\n")
    end = text.find("\n## ", start + len(heading))
    return text[start:end if end > 0 else len(text)]


def _table_rows(section: str) -> list[list[str]]:
    """The body rows of every pipe table in ``section``, split into cells (an escaped '|' stays inside)."""
    rows, inside = [], False
    for line in section.splitlines():
        if re.fullmatch(r"\|(---\|)+", line):
            inside = True
        elif inside and line.startswith("| "):
            rows.append([c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]])
        else:
            inside = False
    return rows


def test_report_structure_quotes_and_the_papers_own_combination(small_results, study_report):
    text = (study_report / "report.md").read_text()
    # the answer in two lists: the study's question first (actuator selection, control, the models as plants:
    # one bullet each, each opening on its topic in bold, with numbers), then at most six bullets on the paper's
    # claims, the first one carrying a number
    brief = _section(text, "## The answer in brief")
    blocks = [[line for line in block.splitlines() if line.startswith("- ")] for block in brief.split("\n\n")]
    question, paper = [block for block in blocks if block]
    assert [line.split(":**", 1)[0] for line in question] == ["- **Actuator selection", "- **Control", "- **As plants"]
    assert all(re.search(r"\d\.\d", line) for line in question)
    assert 1 <= len(paper) <= 6 and re.search(r"\d\.\d\de[-+]\d\d", paper[0])
    # every row of the paper's claims quotes the paper: the quote cell is one of QUOTES, present in the paper
    claims = _section(text, "## The paper's claims")
    header = next(line for line in claims.splitlines() if line.startswith("| claim |"))
    assert header == "| claim | the paper says | our measurement | verdict |"
    rows = [r for r in _table_rows(claims) if len(r) == 4]
    assert rows
    quotes = {normalise(q) for q in QUOTES.values()}
    for row in rows:
        assert row[1][0] == "\u201c" and row[1][-1] == "\u201d", row
        assert normalise(row[1][1:-1]) in quotes, row
    # beyond the paper: ours, no row whose claim has the paper as its subject, no quotation column
    beyond = _section(text, "## Beyond the paper")
    assert "the paper says" not in beyond
    assert all(not re.match(r"(?i)\W*the paper\b", r[0]) for r in _table_rows(beyond))
    # the paper's literal combination: where it turns non-finite, from its own samples
    samples = pd.read_csv(small_results / "paper" / "samples.csv", keep_default_na=False, na_values=[""])
    literal = PipelineChoice.parse(PAPER_LITERAL)
    own = samples[(samples.label == literal.label)]
    finite = own.groupby("t").apply(lambda g: bool(np.isfinite(g[["theta", "omega"]].to_numpy(float)).all()))
    # (where the first exact zero pivot falls depends on rounding: here at t = 0.005 s, elsewhere it may not fall
    # on this path at all, so both outcomes are checked against the samples, neither assumed)
    first = f"{finite[~finite].index.min():.3f}" if (~finite).any() else "never"
    assert f"`{literal.label}` (the paper's)" in claims
    assert f"| {100.0 * int(finite.sum()) / len(finite):.1f} % of its {len(finite)} samples | {first} |" in claims
    # masses: which are assumed, and where the others come from
    assert "- D3S-800: every value is assumed by the study" in text and "RL5-1450: CIIRC data set" in text
