"""Figure 6: cost per trajectory sample of each pipeline, measured in one ``bench`` run, with the ratio
to the simplified model."""

from __future__ import annotations

import json
from pathlib import Path

from study.experiments.cases import PipelineChoice
from study.errors import StudyError
from study.report.figures.common import DECORATION, Series, plt, save
from study.paths import ResultsDir


def _series(key: str) -> Series | None:
    """A bench entry's pipeline-variant (its key is a choice, ``simplified:solver=lu``); None for the
    yardstick (the bare solve), which is no pipeline."""
    try:
        choice = PipelineChoice.parse(key)
        return Series.of(choice.name, choice.resolved())
    except (StudyError, ValueError):
        return None


def make(results: Path, out: Path) -> dict:
    bench = json.loads(ResultsDir(results).bench.read_text())
    bench = {name: entry for name, entry in bench.items() if isinstance(entry, dict) and "us_per_sample" in entry}
    keys = list(bench)
    series = {k: _series(k) for k in keys}
    names = [series[k].label if series[k] else k for k in keys]
    values = [bench[k]["us_per_sample"] for k in keys]
    fig, ax = plt.subplots(figsize=(7.5, 0.35 * len(keys) + 1.2), layout="constrained")
    bars = ax.barh(names, values, color=[series[k].style.colour if series[k] else DECORATION for k in keys])
    ax.set_xscale("log")
    ax.set_xlabel("median µs per trajectory sample (one bench run)")
    for bar, key in zip(bars, keys):
        ratio = bench[key].get("ratio_to_simplified")
        text = f"{bench[key]['us_per_sample']:.1f} µs" + (f"  ({ratio:.2f}× simplified)" if ratio else "")
        ax.text(bar.get_width() * 1.05, bar.get_y() + bar.get_height() / 2, text, va="center", fontsize=7)
    ax.set_xlim(min(values) / 2, max(values) * 12)  # room for the labels right of the longest bar
    ax.invert_yaxis()
    ax.set_title("Cost per sample")
    return {"paths": save(fig, out, "fig6_cost"), "bench": bench,
            "labels": dict(zip(keys, names))}


def caption(data: dict) -> str:
    bench = data["bench"]
    pipelines = {k: v for k, v in bench.items() if _series(k) is not None}
    text = "**Figure 6.** Median cost per trajectory sample of each pipeline in one bench run, on a log scale"
    if pipelines:
        cheap, dear = min(pipelines, key=lambda k: pipelines[k]["us_per_sample"]), \
            max(pipelines, key=lambda k: pipelines[k]["us_per_sample"])
        ratio = pipelines[dear]["us_per_sample"] / pipelines[cheap]["us_per_sample"]
        text += f": the dearest, `{data['labels'][dear]}`, costs {ratio:.0f} times the cheapest, `{data['labels'][cheap]}`"
    return text + "."


def table(data: dict) -> list[dict]:
    return [{"pipeline-variant": data["labels"].get(k, k), "µs per sample": f"{v['us_per_sample']:.1f}",
             "× simplified": f"{v['ratio_to_simplified']:.2f}" if v.get("ratio_to_simplified") else "n/a"}
            for k, v in data["bench"].items()]
