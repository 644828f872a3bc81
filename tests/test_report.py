"""The report chain on a small study: figures and report.md are produced from results/ alone, and the
numbers in the report are the ones in the result files."""

import pandas as pd

from study.experiments.paper_path import write_paper_data
from study.report.figures.common import fmt as _fmt
from study.report.writer import write_report
from study.experiments.cases import PipelineChoice, build_cases, line_paths
from study.experiments.sweep import sweep

#: The pick-and-place cycle of the paper step through a few cheap choices (the full set takes ~15 s).
SMALL_CYCLE = ("loop-closure", "simplified", "lumped-mass")


def test_report_from_small_results(robot, tmp_path):
    results = tmp_path / "results"
    choices = [PipelineChoice.parse(c) for c in ("loop-closure", "simplified", "mujoco")]
    sweep(build_cases(choices, line_paths([30.0, 45.0], [45.0], duration=0.03)), robot, results / "sweep",
          progress=False)
    write_paper_data(robot, results / "paper",
                     choices=("loop-closure", "simplified", "simplified:orientation=euler313,solver=lstsq"),
                     cycle_choices=SMALL_CYCLE)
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
