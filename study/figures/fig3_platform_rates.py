"""Figure 3 (the paper's Figure 5): the platform's orientation-angle rates in the simplified model,
3-1-3 Euler angles (singular at the platform's pose) against the non-singular parameterization."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.figures._common import plt, save


def make(results: Path, out: Path) -> dict:
    extras = pd.read_csv(results / "paper" / "extras.csv")
    extras = extras[extras.pipeline == "simplified"]
    rate_cols = [c for c in extras.columns if c.startswith("platform_angle_rates_")]
    if not rate_cols:
        raise FileNotFoundError("no platform_angle_rates in results/paper/extras.csv")
    # The parameterizations of the platform: the default (non-singular) and the paper's 3-1-3 angles.
    labels = [l for l in dict.fromkeys(extras.label) if l == "simplified" or "orientation=" in l]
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
