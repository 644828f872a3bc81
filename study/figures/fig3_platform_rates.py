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
    labels = list(dict.fromkeys(extras.label))
    fig, axes = plt.subplots(1, len(labels), figsize=(4.2 * len(labels), 3.5), squeeze=False)
    peaks = {}
    for ax, label in zip(axes[0], labels):
        rows = extras[extras.label == label]
        for c, name in zip(rate_cols, ("1st angle", "2nd angle", "3rd angle")):
            ax.plot(rows.t, rows[c], lw=1.2, label=f"d/dt {name}")
        peaks[label] = float(np.nanmax(np.abs(rows[rate_cols].to_numpy()))) if len(rows) else float("nan")
        ax.set_title(label, fontsize=8)
        ax.set_xlabel("t (s)")
    axes[0][0].set_ylabel("platform orientation-angle rate (rad/s)")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Platform orientation-angle rates of the simplified model on the paper's path")
    return {"paths": save(fig, out, "fig3_platform_rates"), "peak_rate": peaks}
