"""Figure 19: how the cost of a path grows with its samples, per inverse pipeline (log-log), from the
``growth`` section of the bench run (``study.experiments.bench_growth``); beside the bench table, one
paragraph with the bench's forward, closed-loop, memory and in-sweep figures."""

from __future__ import annotations

import json
from pathlib import Path

from study.paths import ResultsDir
from study.pipelines import get_spec
from study.report.figures.common import DECORATION, Series, legend_outside, plt, save


def make(results: Path, out: Path) -> dict:
    bench = json.loads(ResultsDir(results).bench.read_text())
    growth = bench.get("growth", {})
    pipelines = {k: v for k, v in growth.get("samples", {}).get("pipelines", {}).items() if v.get("samples")}
    if not pipelines:
        raise FileNotFoundError(f"{ResultsDir(results).bench}: no growth section (delta-study bench --growth)")
    fig, ax = plt.subplots(figsize=(6.5, 4.0), layout="constrained")
    labels = {}
    for name, entry in pipelines.items():
        series = Series.of(name, get_spec(name).defaults())
        labels[name] = series.label
        ax.plot(entry["samples"], entry["call_cpu_s"], **series.kw())
    # a neutral guide of slope 1 (a cost linear in the samples) through the smallest of the largest points
    n_max = max(n for e in pipelines.values() for n in e["samples"])
    anchor = min(e["call_cpu_s"][-1] / e["samples"][-1] for e in pipelines.values())
    ax.plot([min(e["samples"][0] for e in pipelines.values()), n_max],
            [anchor * min(e["samples"][0] for e in pipelines.values()) / 3, anchor * n_max / 3],
            color=DECORATION, ls=":", lw=1.0, label="_slope 1")
    ax.text(n_max, anchor * n_max / 3, "slope 1", fontsize=7, color=DECORATION, ha="right", va="top")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("samples per path (the first 0.05 s of the paper's line, dt 1 ms to 1 µs)")
    ax.set_ylabel("CPU s per path (median of the rounds)")
    ax.set_title("Cost against samples")
    legend_outside(fig, ncol=3)
    return {"paths": save(fig, out, "fig19_growth"), "pipelines": pipelines, "labels": labels,
            "cases": growth.get("cases"), "paragraph": _paragraph(bench)}


def _paragraph(bench: dict) -> list[str]:
    """One paragraph of the bench's other sections (forward, control, memory, a pipeline inside a sweep), when
    they are there."""
    parts = []
    for section, entries, what in (("forward", "choices", "forward dynamics costs {} CPU s per simulated second at "
                                    "each engine's default step"),
                                   ("control", "cases", "the closed loop at 1 kHz {} CPU s per simulated second")):
        costs = {k: v["cpu_s_per_simulated_s"] for k, v in bench.get(section, {}).get(entries, {}).items()
                 if "cpu_s_per_simulated_s" in v}
        if costs:
            cheap, dear = min(costs, key=costs.get), max(costs, key=costs.get)
            parts.append(what.format(f"{costs[cheap]:.2g} (`{cheap}`) to {costs[dear]:.2g} (`{dear}`)"))
    memory = bench.get("memory", {})
    if "verdict" in memory:
        parts.append(f"in memory, {memory['verdict']}")
    for name, entry in bench.get("growth", {}).get("in_sweep", {}).get("pipelines", {}).items():
        parts.append(f"inside a sweep (its case beside the loop closure's on {entry['cases']} lines of "
                     f"{entry['samples']} samples, less the loop closure's alone) `{name}` costs "
                     f"{entry['in_sweep_us_per_sample']:.0f} CPU us per sample, its whole run and its share of the "
                     f"sweep's machinery: {entry['ratio']:.2f} x its own timed loop ({entry['own_us_per_sample']:.0f} "
                     f"us per sample; {min(entry['ratios']):.2f} to {max(entry['ratios']):.2f} x over "
                     f"{entry['rounds']} rounds)")
    if not parts:
        return []
    return ["The same bench run, beyond the price per sample: " + "; ".join(parts) + ".", ""]


def caption(data: dict) -> str:
    slopes = {k: v["slope"] for k, v in data["pipelines"].items() if v.get("slope") is not None}
    text = ("**Figure 19.** CPU seconds of one path against its samples, per inverse pipeline, in one bench run "
            "(log-log; a straight line of slope 1 is a cost linear in the samples)")
    if slopes:
        steep = [data["labels"][k] for k, v in data["pipelines"].items() if v.get("superlinear")]
        text += (f": fitted exponents {min(slopes.values()):.2f} to {max(slopes.values()):.2f}, "
                 + (f"superlinear: {', '.join(f'`{s}`' for s in steep)}" if steep else "none superlinear"))
    cases = data.get("cases") or {}
    if cases.get("slope") is not None:
        text += f"; a sweep's cost against its cases (10 to 100) has exponent {cases['slope']:.2f}"
    return text + "."


def table(data: dict) -> list[dict]:
    rows = [{"pipeline-variant": data["labels"][k], "samples": " / ".join(str(n) for n in v["samples"]),
             "CPU seconds per path": " / ".join(f"{s:.3g}" for s in v["call_cpu_s"]),
             "exponent": f"{v['slope']:.2f}" if v.get("slope") is not None else "n/a",
             "superlinear": v.get("superlinear")} for k, v in data["pipelines"].items()]
    cases = data.get("cases") or {}
    if cases.get("cases"):
        rows.append({"pipeline-variant": "sweep of " + " + ".join(cases["pipelines"]),
                     "samples": " / ".join(f"{n} cases" for n in cases["cases"]),
                     "CPU seconds per path": " / ".join(f"{s:.3g}" for s in cases["cpu_s"]) + " per sweep",
                     "exponent": f"{cases['slope']:.2f}" if cases.get("slope") is not None else "n/a",
                     "superlinear": cases.get("superlinear")})
    return rows
