"""Figure 3 (the paper's Figure 5): the platform's orientation-angle rates in the simplified model on one
scale, the default (non-singular) parameterization against the paper's 3-1-3 Euler angles (singular at the
platform's pose) under each solver the study runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.report.figures.common import fmt, legend_outside, plt, save, series_in
from study.experiments.cases import variant_column
from study.paths import ResultsDir
from study.pipelines import get_spec
from study.report.tables import read_table

#: The three angle rates: neutral shades and line styles (they are no pipeline-variants).
ANGLES = (("1st angle", dict(color="0.1", ls="-")), ("2nd angle", dict(color="0.55", ls=":")),
          ("3rd angle", dict(color="0.35", ls="--")))


def make(results: Path, out: Path) -> dict:
    extras = read_table(ResultsDir(results).paper.extras, keep_default_na=False, na_values=[""])
    extras = extras[extras.pipeline == "simplified"]
    rate_cols = [c for c in extras.columns if c.startswith("platform_angle_rates_")]
    if not rate_cols:
        raise FileNotFoundError("no platform_angle_rates in results/paper/extras.csv")
    # the parameterizations of the platform: variants that differ from the default in the orientation,
    # its solver and the position update only
    defaults = get_spec("simplified").defaults()
    same = np.ones(len(extras), dtype=bool)
    for key in set(defaults) - {"orientation", "solver", "position"}:
        same &= (extras[variant_column(key)] == defaults[key]).to_numpy()
    series = series_in(extras[same])
    fig, axes = plt.subplots(1, len(series), figsize=(3.6 * len(series) + 0.6, 3.6), squeeze=False, sharex=True,
                             sharey=True, layout="constrained")
    peaks = {}
    for ax, s in zip(axes[0], series):
        rows = extras[extras.label == s.label]
        for c, (name, line) in zip(rate_cols, ANGLES):
            ax.plot(rows.t, rows[c], lw=1.1, label=f"d/dt {name}", **line)
        rates = rows[rate_cols].to_numpy()
        finite = np.isfinite(rates).all(axis=1)
        peaks[s.label] = {"peak_rate": float(np.max(np.abs(rates[finite]))) if finite.any() else float("nan"),
                          "max_first_plus_third": float(np.max(np.abs(rates[finite, 0] + rates[finite, 2])))
                          if finite.any() else float("nan"),
                          "first_nonfinite_t": float(rows.t.to_numpy()[~finite][0]) if (~finite).any() else None}
        # the panel's title in the series' colour: which variant this is, as in every other figure
        ax.set_title(s.label.replace("simplified ", "simplified\n", 1), fontsize=8, color=s.style.colour)
        ax.set_xlabel("t (s)")
    axes[0][0].set_ylabel("platform orientation-angle rate (rad/s)")
    legend_outside(fig, ncol=3)
    fig.suptitle("Platform orientation-angle rates of the simplified model on the paper's path")
    return {"paths": save(fig, out, "fig3_platform_rates"), "peak_rate": peaks}


def caption(data: dict) -> str:
    # each number after the label of the variant it belongs to (delta-study stale compares the numbers of a
    # chaotic computation, named by its label, by order of magnitude only)
    peaks = {label: v["peak_rate"] for label, v in data["peak_rate"].items() if np.isfinite(v["peak_rate"])}
    nonfinite = {label: v["first_nonfinite_t"] for label, v in data["peak_rate"].items()
                 if v["first_nonfinite_t"] is not None}
    text = ("**Figure 3** (paper Figure 5). Platform orientation-angle rates of the simplified model on one scale: "
            "the platform does not rotate, so any rate is rounding, amplified where the 3-1-3 angles are "
            "singular")
    if peaks:
        top = max(peaks, key=peaks.get)
        text += f"; `{top}` reaches the largest, {fmt(peaks[top])} rad/s"
    if nonfinite:
        first = min(nonfinite, key=nonfinite.get)
        text += f"; `{first}` turns non-finite from t = {nonfinite[first]:.3f} s"
    return text + "."


def table(data: dict) -> list[dict]:
    return [{"pipeline-variant": label, "peak rate (rad/s)": v["peak_rate"],
             "max abs(1st + 3rd) (rad/s)": v["max_first_plus_third"],
             "non-finite from t (s)": "never" if v["first_nonfinite_t"] is None else f"{v['first_nonfinite_t']:.3f}"}
            for label, v in data["peak_rate"].items()]
