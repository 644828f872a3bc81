"""The report's figures drawn in worker processes (``make_all(jobs=2)``) are the figures drawn in one
process: the same returned numbers, captions and tables, byte-identical image files, in the order of
``FIGURES``, and a figure whose input is missing is reported missing either way."""

from __future__ import annotations

import pandas as pd

from study.experiments import convergence as convergence_step
from study.experiments.design import SPARSITY_VARIANTS
from study.experiments.paper_path import jacobian_sparsity_frame
from study.io import write_csv
from study.paths import ResultsDir
from study.pipelines import describe_pipeline
from study.report import figures

#: Two figures with cheap inputs, and one whose input (results/forward) is not written.
NAMES = ("fig4_sparsity", "fig7_convergence", "fig17_forward_cycle")


def _small_results(robot, root):
    folder = ResultsDir(root)
    frames = []
    for name, variant in SPARSITY_VARIANTS.items():
        frame = jacobian_sparsity_frame(describe_pipeline("simplified", robot, variant))
        frame.insert(0, "variant", name)
        frames.append(frame)
    folder.paper.root.mkdir(parents=True, exist_ok=True)
    write_csv(pd.concat(frames, ignore_index=True), folder.paper.sparsity)
    table = convergence_step.convergence(robot, choices=("simplified:position=integrate,solver=lu",),
                                         dts=(5e-3, 2.5e-3))
    folder.convergence.root.mkdir(parents=True, exist_ok=True)
    write_csv(table, folder.convergence.table)
    return root


def test_figures_in_two_workers_are_the_figures_of_one_process(robot, tmp_path, monkeypatch):
    monkeypatch.setattr(figures, "FIGURES", NAMES)
    results = _small_results(robot, tmp_path / "results")
    one = figures.make_all(results, tmp_path / "one", jobs=1)
    two = figures.make_all(results, tmp_path / "two", jobs=2)
    assert list(two) == list(NAMES) == list(one)
    assert "missing" in one["fig17_forward_cycle"] and "missing" in two["fig17_forward_cycle"]
    for name in NAMES[:2]:
        paths_one, paths_two = one[name].pop("paths"), two[name].pop("paths")
        assert one[name] == two[name], name  # numbers, caption and table: exactly equal, not within a tolerance
        assert [p.replace(str(tmp_path / "one"), "") for p in paths_one] == \
            [p.replace(str(tmp_path / "two"), "") for p in paths_two]
        for a, b in zip(paths_one, paths_two):
            with open(a, "rb") as fa, open(b, "rb") as fb:
                assert fa.read() == fb.read(), f"{name}: {a} and {b} differ"


def test_report_jobs_must_be_positive(tmp_path, capsys):
    from study.cli import main
    code = main(["report", "--results", str(tmp_path / "results"), "--out", str(tmp_path / "report"), "--jobs", "0"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("error: ") and "--jobs" in err and "\n" not in err, err
    assert not (tmp_path / "report").exists()
