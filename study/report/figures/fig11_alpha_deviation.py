"""Figure 11: deviation of each chain's arm acceleration from the loop closure against the plan angle of the
cycloidal rest-to-rest lines, one panel per pipeline and variant that computes accelerations (issue 11)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.experiments.cases import N_CHAINS
from study.report.figures.common import chain_angles_deg, fmt, plt, save
from study.io import read_metrics
from study.paths import ResultsDir
from study.pipelines import REFERENCE

FLOOR = 1e-16  # relative error drawn at the floor of the log axis when exactly zero


def make(results: Path, out: Path) -> dict:
    sweep = ResultsDir(results).sweep
    chain_angles = chain_angles_deg(sweep.manifest)
    metrics = read_metrics(sweep.metrics)
    metrics = metrics[(metrics.pipeline != REFERENCE) & (metrics.path_kind == "line") & (metrics.law == "cycloidal")
                      & (metrics.payload == 0.0) & metrics.rel_max_alpha_error.notna()]
    if metrics.empty:
        raise FileNotFoundError("no accelerations on cycloidal lines in the sweep")
    labels = list(dict.fromkeys(metrics.label))
    cols = min(3, len(labels))
    n_rows = int(np.ceil(len(labels) / cols))
    fig, axes = plt.subplots(n_rows, cols, figsize=(4.3 * cols, 3.0 * n_rows), sharex=True, squeeze=False)
    summary = {}
    for ax, label in zip(axes.flat, labels):
        rows = metrics[metrics.label == label]
        for chain, c in zip(range(1, N_CHAINS + 1), ("tab:blue", "tab:orange", "tab:green")):
            r = rows[rows.chain == chain].sort_values("plan")
            ax.semilogy(r.plan, np.maximum(r.rel_max_alpha_error, FLOOR), ".-", color=c, lw=1, ms=3,
                        label=f"chain {chain}")
        for angle in chain_angles:
            ax.axvline(angle, color="grey", lw=0.8, ls=":")
        ax.set_title(label, fontsize=8)
        summary[label] = {"max_abs_alpha_error": float(rows.max_abs_alpha_error.max()),
                          "max_rel_alpha_error": float(rows.rel_max_alpha_error.max()),
                          "peak_alpha": float(rows.peak_alpha.max()), "paths": len(rows) // N_CHAINS}
    for ax in axes.flat[len(labels):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("plan angle of the line (°)")
    for ax in axes[:, 0]:
        ax.set_ylabel("max |Δα| / peak |α|")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle("Arm-acceleration deviation on cycloidal rest-to-rest lines (dotted: chain planes)")
    return {"paths": save(fig, out, "fig11_alpha_deviation"), "summary": summary}


def caption(data: dict) -> str:
    text = "; ".join(f"{k}: max {fmt(v['max_abs_alpha_error'])} rad/s² ({fmt(v['max_rel_alpha_error'])} of peak) "
                     f"over {v['paths']} lines" for k, v in data["summary"].items())
    return ("**Figure 11.** Per-chain arm-acceleration deviation from the loop closure against plan angle, "
            f"cycloidal lines of 0.2 m in 0.25 s at elevation 45 deg. {text}.")
