"""The bench's sections beyond the price per sample (``study.experiments.bench_growth``): forward dynamics and
the closed loop per simulated second, memory per sample, growth with samples and cases. Timings are never
asserted: the tests check that every figure is there, positive and finite, in consistent units (a slope
recomputed from the stored times is the stored slope), and the memory against a known allocation. Each part
runs here on shortened settings (its parameters, or monkeypatched constants): the bench's own take ~50 CPU s."""

import json
import math

import numpy as np
import pytest

from study import pipelines
from study.cli import main
from study.errors import StudyError
from study.experiments import bench_growth as bg
from study.experiments.bench import study_bench


def _positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_loglog_slope_is_the_exponent_of_a_power_law():
    # time = c n^k exactly: the least-squares slope of the logs is k to rounding (1e-12 on O(1) logs)
    n = np.array([51.0, 501.0, 5001.0])
    for k in (0.5, 1.0, 1.7):
        assert bg.loglog_slope(n, 3e-6 * n**k) == pytest.approx(k, abs=1e-12)
    assert bg.loglog_slope([10], [1.0]) is None  # one size: no exponent
    assert bg.loglog_slope([10, 100], [1.0, -1.0]) is None  # a non-positive time is left out


def test_forward_and_control_per_simulated_second(robot, monkeypatch):
    monkeypatch.setattr(bg, "FORWARD_ROUNDS", 2)
    monkeypatch.setattr(bg, "FORWARD_SECONDS", (0.005, 0.015))
    monkeypatch.setattr(bg, "CONTROL_ROUNDS", 2)
    monkeypatch.setattr(bg, "CONTROL_SECONDS", (0.005, 0.015))
    forward = bg.forward_cost(robot, ["loop-closure"])
    assert list(forward["choices"]) == ["loop-closure:mode=forward"]
    entry = forward["choices"]["loop-closure:mode=forward"]
    assert _positive(entry["cpu_s_per_simulated_s"]) and entry["rounds"] == 2
    low, high = entry["quartiles_s"]
    assert low <= entry["cpu_s_per_simulated_s"] <= high and entry["iqr_s"] == pytest.approx(high - low)
    # the differenced stretch is the two run lengths apart (s): 0.015 - 0.005 to the sample rounding
    assert entry["simulated_s"] == pytest.approx(0.01, abs=1e-12)
    assert forward["unit"] == "CPU s per simulated s"

    control = bg.control_cost(robot, cases=(("reference", "none"), ("reference", "gravity")))
    assert set(control["cases"]) == {"plant=reference model=none", "plant=reference model=gravity"}
    for entry in control["cases"].values():
        assert _positive(entry["cpu_s_per_simulated_s"]) and entry["statuses"] == ["ok"]
        assert entry["cpu_s_per_simulated_s"] == pytest.approx(float(np.median(entry["runs_s"])), rel=1e-12)
        assert entry["simulated_s"] == pytest.approx(0.01, abs=1e-12)
    # the rounds of the report check's bench (--rounds 1): every part times each thing once, same sections
    once = bg.bench_parts(robot, ["loop-closure"], ["loop-closure"], ["forward", "control"], 10, rounds=1)
    assert once["forward"]["choices"]["loop-closure:mode=forward"]["rounds"] == 1
    assert len(once["control"]["cases"]) == len(bg.CONTROL_CASES)
    assert {e["rounds"] for e in once["control"]["cases"].values()} == {1}


BALLAST_DOUBLES = 100  # per sample: 800 bytes held through the whole run


def _loop_closure_with(name: str, before, colour: str):
    """Register pipeline ``name``: the loop closure, with ``before(trajectory)`` run first and its array (if
    any) kept in the result's extra; a context that unregisters it."""
    from contextlib import contextmanager

    from study.pipelines import loop_closure
    from study.pipelines.spec import PipelineSpec, absolute

    def run(robot, trajectory, variant, options=None):
        kept = before(trajectory)
        result = loop_closure.run(robot, trajectory, {})
        result.pipeline, result.variant = name, dict(variant)
        if kept is not None:
            result.extra[name] = kept
        return result

    @contextmanager
    def registered():
        pipelines.register(PipelineSpec(name=name, run=run, variants={"load": ("on",)},
                                        tolerances=lambda variant: absolute(theta=1e-12, omega=1e-11),
                                        label=name, colour=colour, summary=f"a test's {name}", sources=(__file__,)))
        try:
            yield
        finally:
            pipelines.unregister(name)
    return registered()


@pytest.fixture
def ballast():
    """A pipeline that is the loop closure plus an (n, 100) float array allocated before its run and kept in
    its result: its memory per sample is the loop closure's plus 800 bytes, known in advance."""
    with _loop_closure_with("ballast", lambda trajectory: np.ones((trajectory.n, BALLAST_DOUBLES)), "tab:cyan"):
        yield


def test_memory_per_sample_against_a_known_allocation(robot, ballast):
    out = bg.memory(robot, ["loop-closure", "ballast"], max_samples=200_000, budget=4e9)
    lc, heavy = out["pipelines"]["loop-closure"], out["pipelines"]["ballast"]
    # tracemalloc counts the bytes asked for: the ballast adds exactly 8 * 100 bytes per sample (its array
    # header is a fixed part and cancels in the slope); 1 B of slack for the division's rounding
    assert heavy["bytes_per_sample"] - lc["bytes_per_sample"] == pytest.approx(8 * BALLAST_DOUBLES, abs=1.0)
    assert heavy["result_bytes_per_sample"] - lc["result_bytes_per_sample"] == 8 * BALLAST_DOUBLES
    for entry in (lc, heavy):
        (n0, n1), (p0, p1) = entry["samples"], entry["peak_bytes"]
        assert entry["bytes_per_sample"] == pytest.approx((p1 - p0) / (n1 - n0), rel=1e-12)
        assert entry["bytes_at_limit"] == pytest.approx(entry["fixed_bytes"] + 200_000 * entry["bytes_per_sample"])
        assert p1 >= entry["result_bytes_per_sample"] * n1  # the peak holds the result it returns
    assert out["worst"] == "ballast" and out["within_budget"] is True and "within" in out["verdict"]
    # a budget below the worst path at the limit is said to be exceeded, with the samples that would fit
    small = bg.memory(robot, ["ballast"], max_samples=200_000, budget=1e8)
    assert small["within_budget"] is False and "beyond" in small["verdict"]
    fits = small["pipelines"]["ballast"]["samples_within_budget"]
    entry = small["pipelines"]["ballast"]
    assert entry["fixed_bytes"] + fits * entry["bytes_per_sample"] <= 1e8 < \
        entry["fixed_bytes"] + (fits + 1) * entry["bytes_per_sample"]


def test_growth_slopes_are_those_of_the_stored_times(robot, monkeypatch):
    samples = bg.sample_growth(robot, ["loop-closure"], seconds=0.02, dts=(1e-3, 5e-4, 2.5e-4), rounds=2)
    entry = samples["pipelines"]["loop-closure"]
    assert entry["samples"] == [21, 41, 81] and entry["dt_s"] == pytest.approx([1e-3, 5e-4, 2.5e-4])
    assert all(_positive(x) for x in entry["call_cpu_s"]) and _positive(entry["fixed_cpu_s"])
    assert entry["growing_cpu_s"] == pytest.approx([c - entry["fixed_cpu_s"] for c in entry["call_cpu_s"]])
    # the fitted sizes follow the rule: growing part at least the fixed part, else every positive one
    rule = [g >= entry["fixed_cpu_s"] for g in entry["growing_cpu_s"]]
    assert entry["fitted"] == (rule if sum(rule) >= 2 else [g > 0 for g in entry["growing_cpu_s"]])
    keep = [(n, g) for n, g, f in zip(entry["samples"], entry["growing_cpu_s"], entry["fitted"]) if f]
    if len(keep) >= 2:  # an independent fit of the stored numbers is the stored exponent
        n, g = np.array(keep, dtype=float).T
        assert entry["slope"] == pytest.approx(np.polyfit(np.log(n), np.log(g), 1)[0], rel=1e-9)
        assert entry["superlinear"] == (entry["slope"] > bg.SUPERLINEAR)
    assert entry["us_per_sample"] == pytest.approx([1e6 * g / n for g, n in zip(entry["growing_cpu_s"],
                                                                                 entry["samples"])])

    monkeypatch.setattr(bg, "CASE_ROUNDS", 1)
    cases = bg.case_growth(robot, counts=(2, 4, 6), pipelines=("loop-closure",))
    assert cases["cases"] == [2, 4, 6] and cases["failed"] == [0, 0, 0]
    assert all(_positive(x) for x in cases["cpu_s"] + cases["wall_s"])
    keep = [(n, c - cases["fixed_cpu_s"]) for n, c in zip(cases["cases"], cases["cpu_s"]) if c > cases["fixed_cpu_s"]]
    if len(keep) >= 2:
        n, g = np.array(keep, dtype=float).T
        assert cases["slope"] == pytest.approx(np.polyfit(np.log(n), np.log(g), 1)[0], rel=1e-9)


def test_bench_parts_are_chosen_and_checked(robot, paper_path):
    with pytest.raises(StudyError, match="bench part 'speed' unknown"):
        study_bench(robot, paper_path.head(3), ["loop-closure"], repeats=1, cold_compile=False, parts=["speed"])
    # with pipelines named, no part unless asked; the sections keep out of the per-sample entries' way
    out = study_bench(robot, paper_path.head(3), ["loop-closure"], repeats=1, cold_compile=False)
    assert not {"forward", "control", "memory", "growth"} & set(out)


def test_cli_bench_memory_json(capsys, tmp_path):
    target = tmp_path / "b.json"
    assert main(["bench", "--pipeline", "loop-closure", "--repeats", "1", "--duration", "0.01", "--memory",
                 "--max-samples", "1000", "--out", str(target)]) == 0
    out = json.loads(target.read_text())
    assert set(out) >= {"loop-closure", "memory"} and "growth" not in out and "forward" not in out
    memory = out["memory"]
    assert memory["max_samples"] == 1000 and list(memory["pipelines"]) == ["loop-closure"]
    assert _positive(memory["pipelines"]["loop-closure"]["bytes_per_sample"])
    assert _positive(memory["bench_cpu_s"])
    assert "bytes/sample" in capsys.readouterr().out


def test_the_reports_paragraph_quotes_the_bench_sections():
    """The paragraph beside the bench table names the cheapest and dearest forward engine and controller of the
    bench's own sections, and the memory verdict; the writer puts it under the figure's table."""
    from study.report.figures.fig19_growth import _paragraph
    from study.report.writer import _figure_sections

    bench = {"forward": {"choices": {"a:mode=forward": {"cpu_s_per_simulated_s": 0.27},
                                     "b:mode=forward": {"cpu_s_per_simulated_s": 14.0},
                                     "c:mode=forward": {"status": "failed", "message": "x"}}},
             "control": {"cases": {"plant=p model=m": {"cpu_s_per_simulated_s": 2.0}}},
             "memory": {"verdict": "the sample limit 10 times ... within the budget of 4 GB"}}
    text = "".join(_paragraph(bench))
    assert "0.27 (`a:mode=forward`) to 14 (`b:mode=forward`)" in text and "`c:mode=forward`" not in text
    assert "2 (`plant=p model=m`) to 2 (`plant=p model=m`)" in text and "within the budget of 4 GB" in text
    assert _paragraph({}) == []
    lines = _figure_sections({"fig19_growth": {"paths": ["out/fig19_growth.png"], "caption": "**Figure 19.** c",
                                               "table": [{"a": 1}], "paragraph": [text, ""]}})
    assert lines.index(text) > lines.index("**Figure 19.** c")


BURN_S = 0.03  # CPU seconds a case of the "slow-set-up" pipeline spends outside its timed loop


@pytest.fixture
def slow_setup():
    """The loop closure plus BURN_S of CPU spent before its run, outside the timer its us_per_sample reads."""
    import time

    def burn(trajectory):
        start = time.process_time()
        while time.process_time() - start < BURN_S:
            pass

    with _loop_closure_with("slow-set-up", burn, "tab:olive"):
        yield


def test_in_sweep_cost_counts_what_a_case_costs_outside_its_timer(robot, slow_setup):
    # a case that burns BURN_S outside its own timer costs at least that much per case in the sweep: per
    # sample at least BURN_S / samples beyond the loop closure's own figure, and its ratio to its timer is that
    # large. At most three times the burn: the rest of the marginal cost is a case's share of the sweep's
    # machinery and the loop closure's own run, ~10 ms a case on a quiet machine but 33 ms when the other core
    # was busy (CPU seconds of the same work grow under contention: a bound of the burn plus 20 ms failed
    # there): the bound says only that the burn is a third or more of what is measured, on any machine
    out = bg.in_sweep_cost(robot, pipelines=("slow-set-up",), paths=3, rounds=2)
    entry = out["pipelines"]["slow-set-up"]
    n = entry["samples"]
    assert n == 251 and entry["cases"] == 3 and len(entry["runs_us"]) == 2 == len(entry["ratios"])
    own = entry["own_us_per_sample"]
    assert _positive(own) and own < 50.0  # the loop closure's timed loop: a few us per sample
    burn = 1e6 * BURN_S / n
    assert burn <= entry["in_sweep_us_per_sample"] <= 3.0 * burn
    assert entry["ratio"] == pytest.approx(entry["in_sweep_us_per_sample"] / own, rel=1e-12)
    assert min(entry["ratios"]) > burn / own
