"""Figure 11: deviation of each chain's arm acceleration from the loop closure against the plan angle of the
cycloidal rest-to-rest lines, one panel per chain on one log scale, every pipeline and variant that computes
accelerations a series (a variant that takes them from the closed form, ``from_reference``, is left out)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.experiments.cases import N_CHAINS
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
    metrics = metrics[(metrics.pipeline != REFERENCE) & (metrics.path_kind == "line") & (metrics.law == "cycloidal")
                      & (metrics.payload == 0.0) & metrics.rel_max_alpha_error.notna()]
    if metrics.empty:
        raise FileNotFoundError("no accelerations on cycloidal lines in the sweep")
    every = series_in(metrics)
    series = [s for s in every if not s.copies("alpha")]
    fig, axes = plt.subplots(1, N_CHAINS, figsize=(12, 4.0), sharex=True, sharey=True, layout="constrained")
    summary = {}
    for chain, ax in zip(range(1, N_CHAINS + 1), axes):
        for s in series:
            r = metrics[(metrics.label == s.label) & (metrics.chain == chain)].sort_values("plan")
            ax.semilogy(r.plan, np.maximum(r.rel_max_alpha_error, FLOOR), **s.kw(ms=3, lw=1))
        for angle in chain_angles:
            ax.axvline(angle, color=DECORATION, lw=0.8, ls=":")
        ax.set_title(f"chain {chain} (its plane at {chain_angles[chain - 1]:.0f}°)", fontsize=9)
        ax.set_xlabel("plan angle of the line (°)")
    axes[0].set_ylabel("max |Δα| / peak |α|")
    for s in series:
        rows = metrics[metrics.label == s.label]
        summary[s.label] = {"max_abs_alpha_error": float(rows.max_abs_alpha_error.max()),
                            "max_rel_alpha_error": float(rows.rel_max_alpha_error.max()),
                            "peak_alpha": float(rows.peak_alpha.max()), "paths": int(rows.path.nunique())}
    legend_outside(fig, ncol=4)
    fig.suptitle("Arm-acceleration deviation on cycloidal rest-to-rest lines (dotted: chain planes)")
    return {"paths": save(fig, out, "fig11_alpha_deviation"), "summary": summary,
            "from_reference": [s.label for s in every if s.copies("alpha")]}


def caption(data: dict) -> str:
    worst = [v["max_rel_alpha_error"] for v in data["summary"].values() if np.isfinite(v["max_rel_alpha_error"])]
    text = ("**Figure 11.** Each chain's arm-acceleration deviation from the loop closure, relative to its peak, "
            "against the direction of cycloidal rest-to-rest lines (0.2 m in 0.25 s, elevation 45°)")
    if worst:
        text += f"; the worst variant stays within {fmt(max(worst))} of the peak"
    text += "."
    if data.get("from_reference"):
        text += f" Not drawn: {', '.join(f'`{k}`' for k in data['from_reference'])}, whose α is the closed form's."
    return text


def table(data: dict) -> list[dict]:
    return [{"pipeline-variant": k, "max abs Δα (rad/s²)": v["max_abs_alpha_error"],
             "of peak": v["max_rel_alpha_error"], "lines": v["paths"]} for k, v in data["summary"].items()]
