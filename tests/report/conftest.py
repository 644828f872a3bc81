"""A small study's results and its report, made once for the session: test_report.py checks the report against
the results, test_html.py renders the same report as HTML (each made its own study and report before)."""

import pytest

from study.experiments.cases import PipelineChoice, build_cases, line_paths
from study.experiments.paper_path import write_paper_data
from study.experiments.sweep import sweep
from study.report.claims import PAPER_LITERAL
from study.report.writer import write_report

#: The pick-and-place cycle of the paper step through a few cheap choices (the full set takes ~15 s).
SMALL_CYCLE = ("loop-closure", "simplified", "lumped-mass")


@pytest.fixture(scope="session")
def small_results(robot, tmp_path_factory):
    """A small study's results/ (a three-pipeline sweep on two lines and the paper path). Read-only: a test that
    edits it works on a copy."""
    results = tmp_path_factory.mktemp("study") / "results"
    choices = [PipelineChoice.parse(c) for c in ("loop-closure", "simplified", "mujoco")]
    sweep(build_cases(choices, line_paths([30.0, 45.0], [45.0], duration=0.03)), robot, results / "sweep",
          progress=False)
    write_paper_data(robot, results / "paper",
                     choices=("loop-closure", "simplified", "simplified:orientation=euler313,solver=lstsq",
                              PAPER_LITERAL),
                     cycle_choices=SMALL_CYCLE)
    return results


@pytest.fixture(scope="session")
def study_report(small_results, tmp_path_factory):
    """The report written from ``small_results`` (``write_report``: its figures are most of its ~15 s), once.
    Read-only: a test that writes into a report folder works on a copy.

    Its animation (the reference robot through the cycle: no claim or table reads it, and only its own caption
    quotes its frame count, which no test here checks) is drawn in a frame every 250 samples instead of 20 (4
    frames of the 0.5 s cycle, not 27: ~3 s); test_figures.py draws and checks the full one."""
    from study.report.figures import anim_cycle

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(anim_cycle, "STRIDE", 250)
        return write_report(small_results, tmp_path_factory.mktemp("small-report") / "report").parent
