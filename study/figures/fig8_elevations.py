"""Figure 8: the deviation against plan angle on the coarser grid of elevations, every pipeline and
variant: does the picture of Figure 5 hold when the path climbs more or less steeply?"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.figures._common import chain_angles_deg, colour, plt, save
from study.io import read_metrics

FLOOR = 1e-16  # relative error drawn at the floor of the log axis when exactly zero


def make(results: Path, out: Path) -> dict:
    chain_angles = chain_angles_deg(results / "sweep" / "manifest.json")
    metrics = read_metrics(results / "sweep" / "metrics.csv")
    metrics = metrics[(metrics.pipeline != "loop-closure") & (metrics.status != "failed")]
    elevations = sorted(metrics.elevation.unique())
    if len(elevations) < 2:
        raise FileNotFoundError("the sweep has a single elevation: nothing to compare")
    labels = list(dict.fromkeys(metrics.label))
    fig, axes = plt.subplots(1, len(elevations), figsize=(3.6 * len(elevations), 3.6), sharey=True,
                             squeeze=False)
    worst = {}
    for ax, elevation in zip(axes[0], elevations):
        rows = metrics[metrics.elevation == elevation]
        for label in labels:
            # the worst chain at each plan angle, relative to that chain's peak rate
            r = rows[rows.label == label].groupby("plan").rel_max_omega_error.max()
            if r.empty:
                continue
            ax.semilogy(r.index, np.maximum(r.to_numpy(), FLOOR), ".-", ms=2, lw=1,
                        color=colour(label, labels), label=label)
            worst[f"{label} | elevation {elevation:g}"] = float(r.max())
        for angle in chain_angles:
            ax.axvline(angle, color="grey", lw=0.8, ls=":")
        ax.set_title(f"elevation {elevation:g}°", fontsize=9)
        ax.set_xlabel("plan angle of the path (°)")
    axes[0][0].set_ylabel("max over chains of |Δω| / peak |ω|")
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=4, fontsize=7, bbox_to_anchor=(0.5, -0.12))
    fig.suptitle("Relative arm-rate deviation against plan angle, per elevation (dotted: chain planes)")
    return {"paths": save(fig, out, "fig8_elevations"), "worst_relative": worst}
