"""Figure 8: the deviation against plan angle on the coarser grid of elevations, every pipeline and
variant: does the picture of Figure 5 hold when the path climbs more or less steeply?"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.report.figures.common import (DECORATION, chain_angles_deg, fmt, legend_outside, plt, save,
                                         series_in)
from study.io import read_metrics
from study.paths import ResultsDir
from study.pipelines import REFERENCE
from study.report.tables import read_table

FLOOR = 1e-16  # relative error drawn at the floor of the log axis when exactly zero


def make(results: Path, out: Path) -> dict:
    sweep = ResultsDir(results).sweep
    chain_angles = chain_angles_deg(sweep.manifest)
    metrics = read_table(sweep.metrics, read_metrics)
    metrics = metrics[(metrics.pipeline != REFERENCE) & (metrics.status != "failed")
                      & (metrics.path_kind == "line") & (metrics.law == "constant")]
    elevations = sorted(metrics.elevation.unique())
    if len(elevations) < 2:
        raise FileNotFoundError("the sweep has a single elevation: nothing to compare")
    series = series_in(metrics)
    fig, axes = plt.subplots(1, len(elevations), figsize=(3.3 * len(elevations) + 0.8, 4.0), sharex=True,
                             sharey=True, squeeze=False, layout="constrained")
    worst = {}
    for ax, elevation in zip(axes[0], elevations):
        rows = metrics[metrics.elevation == elevation]
        for s in series:
            # the worst chain at each plan angle, relative to that chain's peak rate
            r = rows[rows.label == s.label].groupby("plan").rel_max_omega_error.max()
            if r.empty:
                continue
            ax.semilogy(r.index, np.maximum(r.to_numpy(), FLOOR), **s.kw(ms=3, lw=1))
            worst.setdefault(s.label, {})[float(elevation)] = float(r.max())
        for angle in chain_angles:
            ax.axvline(angle, color=DECORATION, lw=0.8, ls=":")
        ax.set_title(f"elevation {elevation:g}°", fontsize=9)
        ax.set_xlabel("plan angle of the path (°)")
    axes[0][0].set_ylabel("max over chains of |Δω| / peak |ω|")
    legend_outside(fig, ncol=3)
    fig.suptitle("Relative arm-rate deviation against plan angle, per elevation (dotted: chain planes)")
    return {"paths": save(fig, out, "fig8_elevations"), "worst_relative": worst}


def caption(data: dict) -> str:
    spread = []
    for by in data["worst_relative"].values():
        values = [v for v in by.values() if np.isfinite(v) and v > 0]
        if len(values) > 1:
            spread.append(max(values) / min(values))
    text = ("**Figure 8.** The worst chain's relative arm-rate deviation against plan angle at every elevation of "
            "the sweep, on one log scale: does Figure 5's picture hold as the path climbs more or less steeply")
    if spread:
        text += f"? A variant's largest value changes with the elevation by a factor of at most {fmt(max(spread))}"
    else:
        text += "?"
    return text + ("." if spread else "")


def table(data: dict) -> list[dict]:
    return [{"pipeline-variant": label, **{f"worst at {e:g}°": v for e, v in by.items()}}
            for label, by in data["worst_relative"].items()]
