"""Figure 5, the central figure: each chain's arm-rate deviation from the loop closure against the plan
angle of the path, one panel per chain on one shared log scale, every pipeline and variant a series in its
own style, the chain planes marked."""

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

FLOOR = 1e-16  # rad/s: exact zeros drawn at the floor of the log axis


def make(results: Path, out: Path, elevation: float = 45.0) -> dict:
    sweep = ResultsDir(results).sweep
    chain_angles = chain_angles_deg(sweep.manifest)
    metrics = read_table(sweep.metrics, read_metrics)
    # the paper's kind of path: constant-speed lines at this elevation
    metrics = metrics[(metrics.elevation == elevation) & (metrics.pipeline != REFERENCE)
                      & (metrics.path_kind == "line") & (metrics.law == "constant")]
    series = series_in(metrics)
    fig, axes = plt.subplots(1, N_CHAINS, figsize=(12, 4.2), sharex=True, sharey=True, layout="constrained")
    summary = {}
    for chain, ax in zip(range(1, N_CHAINS + 1), axes):
        for s in series:
            r = metrics[(metrics.label == s.label) & (metrics.chain == chain)].sort_values("plan")
            ok = r.status != "failed"
            ax.semilogy(r.plan[ok], np.maximum(r.max_abs_omega_error[ok], FLOOR), **s.kw(ms=3, lw=1))
            if (~ok).any():  # a failed case: a cross at the floor, in the series' colour
                ax.plot(r.plan[~ok], np.full((~ok).sum(), FLOOR), "x", color=s.style.colour)
        for angle in chain_angles:
            ax.axvline(angle, color=DECORATION, lw=0.8, ls=":")
        ax.set_title(f"chain {chain} (its plane at {chain_angles[chain - 1]:.0f}°)", fontsize=9)
        ax.set_xlabel("plan angle of the path (°)")
    axes[0].set_ylabel("max |Δω| (rad/s)")
    for s in series:
        rows = metrics[metrics.label == s.label]
        summary[s.label] = {"max_abs_omega_error": float(rows.max_abs_omega_error.max()),
                            "median_abs_omega_error": float(rows.max_abs_omega_error.median()),
                            "max_rel_omega_error": float(rows.rel_max_omega_error.max()),
                            "paths": int(rows.path.nunique()),
                            "failed_cases": int((rows.status == "failed").sum() // N_CHAINS)}
    legend_outside(fig, ncol=3)
    fig.suptitle(f"Arm-rate deviation from the loop closure against plan angle (constant-speed lines, elevation "
                 f"{elevation:.0f}°; dotted: chain planes)", fontsize=10)
    return {"paths": save(fig, out, "fig5_deviation"), "summary": summary}


def caption(data: dict) -> str:
    worst = [v["max_abs_omega_error"] for v in data["summary"].values() if np.isfinite(v["max_abs_omega_error"])]
    spread = f" The variants' worst deviations span {fmt(min(worst))} to {fmt(max(worst))} rad/s." if worst else ""
    return ("**Figure 5.** Each chain's arm-rate deviation from the loop closure against the direction of the "
            "path, the three chains on one log scale; structure at the dotted chain planes ties a deviation to the "
            f"chains' geometry.{spread}")


def table(data: dict) -> list[dict]:
    return [{"pipeline-variant": label, "max abs Δω (rad/s)": v["max_abs_omega_error"],
             "median (rad/s)": v["median_abs_omega_error"], "max relative": v["max_rel_omega_error"],
             "paths": v["paths"], "failed": v["failed_cases"]} for label, v in data["summary"].items()]
