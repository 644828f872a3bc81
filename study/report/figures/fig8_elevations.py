"""Figure 8: the deviation against plan angle on the coarser grid of elevations, every pipeline and
variant: does the picture of Figure 5 hold when the path climbs more or less steeply?"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.report.figures.common import chain_angles_deg, colour, fmt, plt, save
from study.io import read_metrics
from study.paths import ResultsDir
from study.pipelines import REFERENCE

FLOOR = 1e-16  # relative error drawn at the floor of the log axis when exactly zero


def make(results: Path, out: Path) -> dict:
    sweep = ResultsDir(results).sweep
    chain_angles = chain_angles_deg(sweep.manifest)
    metrics = read_metrics(sweep.metrics)
    metrics = metrics[(metrics.pipeline != REFERENCE) & (metrics.status != "failed")
                      & (metrics.path_kind == "line") & (metrics.law == "constant")]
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
            worst.setdefault(label, {})[float(elevation)] = float(r.max())
        for angle in chain_angles:
            ax.axvline(angle, color="grey", lw=0.8, ls=":")
        ax.set_title(f"elevation {elevation:g}°", fontsize=9)
        ax.set_xlabel("plan angle of the path (°)")
    axes[0][0].set_ylabel("max over chains of |Δω| / peak |ω|")
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=4, fontsize=7, bbox_to_anchor=(0.5, -0.12))
    fig.suptitle("Relative arm-rate deviation against plan angle, per elevation (dotted: chain planes)")
    return {"paths": save(fig, out, "fig8_elevations"), "worst_relative": worst}


def caption(data: dict) -> str:
    text = "; ".join(f"{label} ({', '.join(f'{e:g} deg: {fmt(v)}' for e, v in by.items())})"
                     for label, by in data["worst_relative"].items())
    return ("**Figure 8.** Worst relative arm-rate deviation over chains against plan angle at each elevation "
            f"of the sweep; the largest value per elevation: {text}.")
