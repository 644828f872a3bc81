"""Figure 13: the torque error of each model against the direction of the motion, on cycloidal rest-to-rest
lines and pick-and-place cycles, with payloads 0 and 2 kg, on one log scale."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.report.figures.common import fmt, legend_outside, plt, save, series_in
from study.io import read_metrics
from study.paths import ResultsDir
from study.pipelines import REFERENCE
from study.report.tables import read_table

FLOOR = 1e-14  # %: exact zeros drawn at the floor of the log axis
KINDS = (("line", "cycloidal lines (elevation 45°)"), ("cycle", "pick-and-place cycles"))


def make(results: Path, out: Path) -> dict:
    metrics = read_table(ResultsDir(results).sweep.metrics, read_metrics)
    metrics = metrics[(metrics.pipeline != REFERENCE) & metrics.rel_max_tau_error.notna()
                      & (metrics.status != "failed")]
    if metrics.empty:
        raise FileNotFoundError("no torques in the sweep")
    payloads = sorted(metrics.payload.unique())
    series = series_in(metrics)
    fig, axes = plt.subplots(len(payloads), 2, figsize=(11, 3.0 * len(payloads) + 1.6), sharex=True, sharey=True,
                             squeeze=False, layout="constrained")
    worst: dict[str, dict[str, float]] = {}
    for row, payload in enumerate(payloads):
        for col, (kind, title) in enumerate(KINDS):
            ax = axes[row, col]
            rows = metrics[(metrics.payload == payload) & (metrics.path_kind == kind)]
            for s in series:
                r = rows[rows.label == s.label].groupby("plan").rel_max_tau_error.max()
                if r.empty:
                    continue
                ax.semilogy(r.index, np.maximum(100.0 * r.to_numpy(), FLOOR), **s.kw(ms=3, lw=1))
                worst.setdefault(s.label, {})[f"{kind}, {payload:g} kg"] = float(100.0 * r.max())
            ax.set_title(f"{title}, payload {payload:g} kg", fontsize=9)
        axes[row, 0].set_ylabel("worst chain |Δτ| (% of peak)")
    for ax in axes[-1]:
        ax.set_xlabel("plan angle of the motion (°)")
    legend_outside(fig, ncol=3)
    fig.suptitle("Torque error of each model against the reference")
    return {"paths": save(fig, out, "fig13_torque_errors"), "worst_percent": worst}


def caption(data: dict) -> str:
    spreads = []
    for by in data["worst_percent"].values():
        values = [v for v in by.values() if np.isfinite(v) and v > 0]
        if len(values) > 1:
            spreads.append(max(values) / min(values))
    text = ("**Figure 13.** The worst chain's torque error, in percent of its peak, against the direction of the "
            "motion, for both kinds of path and both payloads on one log scale")
    if spreads:
        text += f": a model's error changes with the path and the payload by a factor of at most {fmt(max(spreads))}"
    # the ranking of the models, panel by panel, over the models drawn in every panel
    panels = sorted({k for by in data["worst_percent"].values() for k in by})
    common = [m for m, by in data["worst_percent"].items() if all(k in by for k in panels)]
    orders = {tuple(sorted(common, key=lambda m: data["worst_percent"][m][k])) for k in panels}
    if len(common) > 1 and len(panels) > 1:
        text += ("; the models rank the same in every panel" if len(orders) == 1
                 else "; the models' ranking changes between panels")
    return text + "."


def table(data: dict) -> list[dict]:
    return [{"pipeline-variant": label, **{f"worst {k} (%)": v for k, v in by.items()}}
            for label, by in data["worst_percent"].items()]
