"""A fifth pipeline is one declaration. A toy pipeline, written and registered here with its spec
and nothing else changed, runs through the sweep (its rows carry their variant columns), the regression (its
own tolerance is the one used) and the report; its cache key follows its declared source file."""

import importlib.util
import textwrap

import numpy as np
import pytest

from study import pipelines
from study.experiments import regress
from study.experiments.cases import PipelineChoice, build_cases, line_paths
from study.io import read_metrics
from study.experiments.paper_path import write_paper_data
from study.report.writer import write_report
from study.experiments.sweep import code_fingerprint, sweep

#: The pick-and-place cycle of the paper step through a few cheap choices (the full set takes ~15 s).
SMALL_CYCLE = ("loop-closure", "simplified", "lumped-mass")

TOY = textwrap.dedent('''
    """A toy pipeline: the closed form with an optional constant offset on theta (rad)."""
    from study.pipelines import loop_closure
    from study.pipelines.spec import PipelineSpec, Tolerance, absolute

    VARIANTS = {"offset": ("none", "small")}
    OFFSET = {"none": 0.0, "small": 1e-6}  # rad

    def run(robot, trajectory, variant, options=None):
        result = loop_closure.run(robot, trajectory, {})
        result.pipeline, result.variant = "toy", dict(variant)
        result.theta = result.theta + OFFSET[variant["offset"]]
        return result

    def tolerances(variant):
        out = absolute(theta=1e-12, omega=1e-11)
        out["max_abs_theta_error"] = Tolerance(TOY_THETA_ATOL)
        return out

    SPEC = PipelineSpec(name="toy", run=run, variants=VARIANTS, tolerances=tolerances, label="toy",
                        colour="tab:cyan", summary="a test's toy", sources=(__file__,))
''')


def load_toy(path, theta_atol):
    path.write_text(TOY.replace("TOY_THETA_ATOL", repr(theta_atol)))
    spec = importlib.util.spec_from_file_location(f"toy_{abs(hash(str(path)))}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def toy(tmp_path):
    module = load_toy(tmp_path / "toy.py", theta_atol=1e-7)
    pipelines.register(module.SPEC)
    yield module
    pipelines.unregister("toy")


def test_toy_pipeline_through_sweep_regress_and_report(robot, tmp_path, toy, monkeypatch):
    # The report drawn with the two figures that draw whatever pipelines a sweep and the paper path ran (Figures 2
    # and 5: the toy is in both); every other figure draws a fixed set of study choices, the toy in none, and
    # they are most of the report's time (tests/report draws and checks them all).
    from study.report import figures
    monkeypatch.setattr(figures, "FIGURES", ("fig2_arm_rates", "fig5_deviation"))
    choices = [PipelineChoice.parse(c) for c in ("loop-closure", "simplified", "toy", "toy:offset=small")]
    results = tmp_path / "results"
    cases = build_cases(choices, line_paths([30.0, 45.0], [45.0], duration=0.02))
    sweep(cases, robot, results / "sweep", progress=False)
    metrics = read_metrics(results / "sweep" / "metrics.csv")
    toy_rows = metrics[metrics.pipeline == "toy"]
    assert set(toy_rows.v_offset) == {"none", "small"} and set(toy_rows.label) == {"toy", "toy offset=small"}
    assert set(metrics[metrics.pipeline != "toy"].v_offset) == {""}
    small = toy_rows[toy_rows.v_offset == "small"]
    assert np.allclose(small.max_abs_theta_error, 1e-6, rtol=1e-9)  # the offset, measured
    # the regression uses the toy's own theta tolerance (1e-7 rad), not a default
    moved = metrics.copy()
    moved.loc[moved.pipeline == "toy", "max_abs_theta_error"] += 5e-8
    assert regress.compare(moved, metrics).ok
    moved.loc[moved.pipeline == "toy", "max_abs_theta_error"] += 1e-7
    drifted = regress.compare(moved, metrics).drifted
    assert set(drifted.pipeline) == {"toy"} and set(drifted.metric) == {"max_abs_theta_error"}
    # and the report is written from those results, the toy in its tables
    write_paper_data(robot, results / "paper", choices=("loop-closure", "simplified", "toy"),
                     cycle_choices=SMALL_CYCLE)
    text = write_report(results, tmp_path / "report").read_text()
    assert "| toy offset=small | 1 |" in text
    for name, labels in (("fig2_arm_rates", ("toy",)), ("fig5_deviation", ("toy", "toy offset=small"))):
        assert (tmp_path / "report" / "figures" / f"{name}.png").exists()  # drawn, the toy in its table
        caption_and_table = text.split(f"(figures/{name}.png)", 1)[1].split("\n## ", 1)[0].split("![", 1)[0]
        assert all(f"\n| {label} | " in caption_and_table for label in labels), name


def test_toy_cache_key_follows_its_source(tmp_path, toy):
    before = code_fingerprint("toy")
    assert before == code_fingerprint("toy")
    (tmp_path / "toy.py").write_text((tmp_path / "toy.py").read_text() + "\n# edited\n")
    assert code_fingerprint("toy") != before
    assert code_fingerprint("loop-closure") == code_fingerprint("loop-closure")


def test_a_spec_without_every_tolerance_is_refused():
    from study.pipelines.spec import PipelineSpec, absolute

    def partial(variant):
        out = absolute(theta=1e-12, omega=1e-11)
        del out["rms_omega_error"]
        return out

    with pytest.raises(ValueError, match="no regression tolerance for"):
        PipelineSpec(name="bad", run=lambda *a: None, variants={}, tolerances=partial)
