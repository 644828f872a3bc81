"""Figure 2 (the paper's Figures 6 and 7): arm angular velocity against time on the paper's path, each
chain, every pipeline and variant overlaid, the loop closure dashed; their deviation from it below."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.report.figures.common import REFERENCE_LINE, chain_angles_deg, fmt, legend_outside, plt, save, series_in
from study.paths import ResultsDir
from study.pipelines import REFERENCE
from study.report.tables import read_table

FLOOR = 1e-17  # rad/s: exact zeros drawn at the floor of the log axis


def make(results: Path, out: Path) -> dict:
    paper = ResultsDir(results).paper
    chain_angles = chain_angles_deg(paper.manifest)
    samples = read_table(paper.samples)
    series = series_in(samples)
    fig, axes = plt.subplots(2, 3, figsize=(12, 7), sharex=True, sharey="row", layout="constrained")
    worst: dict[str, list[float]] = {s.label: [] for s in series}
    for i in (1, 2, 3):
        top, bottom = axes[0, i - 1], axes[1, i - 1]
        chain = samples[samples.chain == i]
        for s in series:
            rows = chain[chain.label == s.label]
            error = np.abs(rows.omega - rows.omega_ref)
            every = max(len(rows) // 8, 1)
            top.plot(rows.t, rows.omega, **s.kw(markevery=every))
            bottom.semilogy(rows.t, np.maximum(error, FLOOR), **s.kw(markevery=every, lw=0.9))
            worst[s.label].append(float(np.nanmax(error)) if error.notna().any() else float("nan"))
        ref = chain[chain.pipeline == REFERENCE]
        top.plot(ref.t, ref.omega, label=REFERENCE, **REFERENCE_LINE)
        top.set_title(f"arm {i} (chain plane at {chain_angles[i - 1]:.0f}°)", fontsize=9)
        bottom.set_xlabel("t (s)")
    axes[0, 0].set_ylabel("ω (rad/s)")
    axes[1, 0].set_ylabel("|ω − ω of the loop closure| (rad/s)")
    legend_outside(fig, ncol=3)
    fig.suptitle("Arm angular velocities on the paper's path (plan 45°, elevation 45°, 0.8 m/s)")
    return {"paths": save(fig, out, "fig2_arm_rates"), "max_abs_omega_error": worst}


def caption(data: dict) -> str:
    worst = [max(v) for v in data["max_abs_omega_error"].values() if np.isfinite(max(v, default=np.nan))]
    spread = f" The largest deviations span {fmt(min(worst))} to {fmt(max(worst))} rad/s." if worst else ""
    return ("**Figure 2** (paper Figures 6-7). Arm rates on the paper's path, the loop closure dashed (top), and "
            "each variant's deviation from it on one log scale (bottom): at rounding level a variant reproduces "
            f"the closed form, far above it deviates.{spread}")


def table(data: dict) -> list[dict]:
    return [{"pipeline-variant": label, **{f"max abs Δω chain {i} (rad/s)": v for i, v in enumerate(values, 1)}}
            for label, values in data["max_abs_omega_error"].items()]
