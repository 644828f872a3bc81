"""The report chain on a small study: figures and report.md are produced from results/ alone, and the
numbers in the report are the ones in the result files."""

import json
import shutil

import pandas as pd
import pytest

from study.cli import main
from study.io import read_metrics, write_csv

from study.experiments.paper_path import write_paper_data
from study.report.figures.common import fmt as _fmt
from study.report.writer import write_report
from study.experiments.cases import PipelineChoice, build_cases, line_paths
from study.experiments.sweep import sweep

#: The pick-and-place cycle of the paper step through a few cheap choices (the full set takes ~15 s).
SMALL_CYCLE = ("loop-closure", "simplified", "lumped-mass")


@pytest.fixture(scope="module")
def small_results(robot, tmp_path_factory):
    """A small study's results/ (a three-pipeline sweep and the paper path), made once for this module."""
    results = tmp_path_factory.mktemp("study") / "results"
    choices = [PipelineChoice.parse(c) for c in ("loop-closure", "simplified", "mujoco")]
    sweep(build_cases(choices, line_paths([30.0, 45.0], [45.0], duration=0.03)), robot, results / "sweep",
          progress=False)
    write_paper_data(robot, results / "paper",
                     choices=("loop-closure", "simplified", "simplified:orientation=euler313,solver=lstsq"),
                     cycle_choices=SMALL_CYCLE)
    return results


def test_report_from_small_results(small_results, tmp_path):
    results = small_results
    path = write_report(results, tmp_path / "report")
    text = path.read_text()
    for section in ("## The models", "## Methods", "## The paper's claims", "## Provenance"):
        assert section in text
    for figure in ("fig1_robot", "fig2_arm_rates", "fig3_platform_rates", "fig4_sparsity", "fig5_deviation"):
        assert (tmp_path / "report" / "figures" / f"{figure}.png").exists()
        assert (tmp_path / "report" / "figures" / f"{figure}.svg").exists()
    # no bench run and no convergence table in these results: the report says so instead of drawing
    assert "`fig6_cost`: not drawn" in text and "`fig7_convergence`: not drawn" in text
    # the claim about the stated model quotes the sweep's own number
    metrics = pd.read_csv(results / "sweep" / "metrics.csv")
    worst = metrics[metrics.label == "simplified"].max_abs_omega_error.max()
    assert f"max abs domega {_fmt(worst)} rad/s over 2 paths" in text
    # every caption is the figure module's own, from the numbers it drew
    from study.report.figures import fig5_deviation
    assert fig5_deviation.caption({"summary": {}}).startswith("**Figure 5.**")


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
    manifest["n_cases"] = 999999
    manifest_path.write_text(json.dumps(manifest))
    code, err = _report(results, tmp_path / "report", capsys)
    assert code == 2 and err.count("\n") == 1 and "999999 cases" in err and "holds 6" in err, err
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
