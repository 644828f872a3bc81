"""Figure 6: cost per trajectory sample of each pipeline, measured in one ``bench`` run, with the ratio
to the simplified model."""

from __future__ import annotations

import json
from pathlib import Path

from study.report.figures.common import plt, save
from study.paths import ResultsDir


def make(results: Path, out: Path) -> dict:
    bench = json.loads(ResultsDir(results).bench.read_text())
    bench = {name: entry for name, entry in bench.items() if isinstance(entry, dict) and "us_per_sample" in entry}
    names = list(bench)
    values = [bench[n]["us_per_sample"] for n in names]
    fig, ax = plt.subplots(figsize=(6.5, 3.2))
    bars = ax.barh(names, values, color="tab:blue")
    ax.set_xscale("log")
    ax.set_xlabel("median µs per trajectory sample (one bench run)")
    for bar, name in zip(bars, names):
        ratio = bench[name].get("ratio_to_simplified")
        text = f"{bench[name]['us_per_sample']:.1f} µs" + (f"  ({ratio:.2f}× simplified)" if ratio else "")
        ax.text(bar.get_width() * 1.05, bar.get_y() + bar.get_height() / 2, text, va="center", fontsize=7)
    ax.invert_yaxis()
    ax.set_title("Cost per sample")
    return {"paths": save(fig, out, "fig6_cost"), "bench": bench}


def caption(data: dict) -> str:
    text = "; ".join(f"{k}: {v['us_per_sample']:.1f} us" for k, v in data["bench"].items())
    return f"**Figure 6.** Median cost per sample in one bench run: {text}."
