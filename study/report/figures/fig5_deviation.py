"""Figure 5, the central figure: deviation of each chain's arm rate from the loop closure against the
plan angle of the path (log scale), chain angles marked, one panel per pipeline and variant."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.experiments.cases import N_CHAINS
from study.report.figures.common import chain_angles_deg, fmt, plt, save
from study.io import read_metrics
from study.paths import ResultsDir
from study.pipelines import REFERENCE

FLOOR = 1e-16  # rad/s: exact zeros drawn at the floor of the log axis


def make(results: Path, out: Path, elevation: float = 45.0) -> dict:
    sweep = ResultsDir(results).sweep
    chain_angles = chain_angles_deg(sweep.manifest)
    metrics = read_metrics(sweep.metrics)
    # the paper's kind of path: constant-speed lines at this elevation
    metrics = metrics[(metrics.elevation == elevation) & (metrics.pipeline != REFERENCE)
                      & (metrics.path_kind == "line") & (metrics.law == "constant")]
    labels = list(dict.fromkeys(metrics.label))
    n = len(labels)
    cols = min(3, n)
    rows_n = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows_n, cols, figsize=(4.3 * cols, 3.0 * rows_n), sharex=True, squeeze=False)
    summary = {}
    for ax, label in zip(axes.flat, labels):
        rows = metrics[metrics.label == label]
        for chain, colour in zip((1, 2, 3), ("tab:blue", "tab:orange", "tab:green")):
            r = rows[rows.chain == chain].sort_values("plan")
            ok = r.status != "failed"
            ax.semilogy(r.plan[ok], np.maximum(r.max_abs_omega_error[ok], FLOOR), ".-", color=colour, lw=1,
                        ms=3, label=f"chain {chain}")
            if (~ok).any():
                ax.plot(r.plan[~ok], np.full((~ok).sum(), FLOOR), "x", color="red")
        for angle in chain_angles:
            ax.axvline(angle, color="grey", lw=0.8, ls=":")
            ax.axvline((angle + 180) % 360, color="grey", lw=0.5, ls=":", alpha=0.5)
        ax.set_title(label, fontsize=8)
        failed = int((rows.status == "failed").sum() // N_CHAINS)
        summary[label] = {"max_abs_omega_error": float(rows.max_abs_omega_error.max()),
                          "median_abs_omega_error": float(rows.max_abs_omega_error.median()),
                          "max_rel_omega_error": float(rows.rel_max_omega_error.max()),
                          "failed_cases": failed}
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("plan angle of the path (°)")
    for ax in axes[:, 0]:
        ax.set_ylabel("max |Δω| (rad/s)")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"Arm-rate deviation from the loop closure against plan angle (elevation {elevation:.0f}°; "
                 "dotted: chain planes)")
    return {"paths": save(fig, out, "fig5_deviation"), "summary": summary}


def caption(data: dict) -> str:
    text = "; ".join(f"{k}: max {fmt(v['max_abs_omega_error'])}, median {fmt(v['median_abs_omega_error'])} rad/s"
                     + (f", {v['failed_cases']} failed" if v["failed_cases"] else "")
                     for k, v in data["summary"].items())
    return f"**Figure 5.** Per-chain arm-rate deviation against plan angle at elevation 45 deg. {text}."
