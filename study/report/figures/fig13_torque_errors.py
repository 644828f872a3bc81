"""Figure 13: the torque error of each simplification against the direction of the motion, on cycloidal
rest-to-rest lines and pick-and-place cycles, with payloads 0 and 2 kg (issue 12)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.report.figures.common import colour, fmt, plt, save
from study.io import read_metrics
from study.paths import ResultsDir
from study.pipelines import REFERENCE


def make(results: Path, out: Path) -> dict:
    metrics = read_metrics(ResultsDir(results).sweep.metrics)
    metrics = metrics[(metrics.pipeline != REFERENCE) & metrics.rel_max_tau_error.notna()
                      & (metrics.status != "failed")]
    if metrics.empty:
        raise FileNotFoundError("no torques in the sweep")
    kinds = [("line", "cycloidal lines (elevation 45°)"), ("cycle", "pick-and-place cycles")]
    payloads = sorted(metrics.payload.unique())
    labels = list(dict.fromkeys(metrics.label))
    fig, axes = plt.subplots(len(payloads), 2, figsize=(11, 3.3 * len(payloads)), sharex=True, squeeze=False)
    worst = {}
    for row, payload in enumerate(payloads):
        for col, (kind, title) in enumerate(kinds):
            ax = axes[row, col]
            rows = metrics[(metrics.payload == payload) & (metrics.path_kind == kind)]
            for label in labels:
                r = rows[rows.label == label].groupby("plan").rel_max_tau_error.max()
                if r.empty:
                    continue
                ax.semilogy(r.index, np.maximum(100.0 * r.to_numpy(), 1e-14), ".-", ms=3, lw=1,
                            color=colour(label, labels), label=label)
                worst[f"{label} | {kind} | {payload:g} kg"] = float(100.0 * r.max())
            ax.set_title(f"{title}, payload {payload:g} kg", fontsize=9)
            ax.set_ylabel("worst chain |Δτ| (% of peak)")
    for ax in axes[-1]:
        ax.set_xlabel("plan angle of the motion (°)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Torque error of each model against the reference")
    return {"paths": save(fig, out, "fig13_torque_errors"), "worst_percent": worst}


def caption(data: dict) -> str:
    text = "; ".join(f"{k}: {fmt(v)} %" for k, v in data["worst_percent"].items())
    return ("**Figure 13.** Largest torque error over the chains, in percent of the chain's peak |τ|, against the "
            f"plan angle of the motion, per payload. Worst case per model, kind of path and payload: {text}.")
