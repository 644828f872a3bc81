"""Figure 3 (the paper's Figure 5): the platform's orientation-angle rates in the simplified model,
3-1-3 Euler angles (singular at the platform's pose) against the non-singular parameterization."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.report.figures.common import fmt, plt, save
from study.experiments.cases import variant_column
from study.paths import ResultsDir
from study.pipelines import get_spec


def make(results: Path, out: Path) -> dict:
    extras = pd.read_csv(ResultsDir(results).paper.extras, keep_default_na=False, na_values=[""])
    extras = extras[extras.pipeline == "simplified"]
    rate_cols = [c for c in extras.columns if c.startswith("platform_angle_rates_")]
    if not rate_cols:
        raise FileNotFoundError("no platform_angle_rates in results/paper/extras.csv")
    # The parameterizations of the platform: the default (non-singular) and the paper's 3-1-3 angles.
    # the parameterizations of the platform: variants that differ from the default in the orientation
    # and its solver only
    defaults = get_spec("simplified").defaults()
    same = np.ones(len(extras), dtype=bool)
    for key in set(defaults) - {"orientation", "solver"}:
        same &= (extras[variant_column(key)] == defaults[key]).to_numpy()
    labels = list(dict.fromkeys(extras[same].label))
    fig, axes = plt.subplots(1, len(labels), figsize=(4.2 * len(labels), 3.5), squeeze=False)
    peaks = {}
    for ax, label in zip(axes[0], labels):
        rows = extras[extras.label == label]
        for c, name in zip(rate_cols, ("1st angle", "2nd angle", "3rd angle")):
            ax.plot(rows.t, rows[c], lw=1.2, label=f"d/dt {name}")
        rates = rows[rate_cols].to_numpy()
        finite = np.isfinite(rates).all(axis=1)
        peaks[label] = {"peak_rate": float(np.max(np.abs(rates[finite]))) if finite.any() else float("nan"),
                        "max_first_plus_third": float(np.max(np.abs(rates[finite, 0] + rates[finite, 2])))
                        if finite.any() else float("nan"),
                        "first_nonfinite_t": float(rows.t.to_numpy()[~finite][0]) if (~finite).any() else None}
        ax.set_title(label, fontsize=8)
        ax.set_xlabel("t (s)")
    axes[0][0].set_ylabel("platform orientation-angle rate (rad/s)")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Platform orientation-angle rates of the simplified model on the paper's path")
    return {"paths": save(fig, out, "fig3_platform_rates"), "peak_rate": peaks}


def caption(data: dict) -> str:
    parts = []
    for label, v in data["peak_rate"].items():
        part = f"{label}: peak {fmt(v['peak_rate'])} rad/s, max |first + third| {fmt(v['max_first_plus_third'])} rad/s"
        if v["first_nonfinite_t"] is not None:
            part += f", non-finite from t = {v['first_nonfinite_t']:.3f} s (exact zero pivot)"
        parts.append(part)
    return ("**Figure 3** (paper Figure 5). Platform orientation-angle rates in the simplified model, the default "
            "parameterization against the paper's 3-1-3 angles (singular at the platform's pose) solved by "
            "minimum-norm least squares and by an unguarded LU as MATLAB's linsolve. " + "; ".join(parts) +
            ". Our 3-1-3 rates are rounding amplified along the singular direction: they satisfy the paper's "
            "relation (first = -third) but their amplitude and shape are noise, so only that relation can be "
            "compared; the arm rates are unaffected (Figure 2).")
