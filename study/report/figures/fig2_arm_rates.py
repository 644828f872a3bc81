"""Figure 2 (the paper's Figures 6 and 7): arm angular velocity against time on the paper's path, each
chain, every pipeline and variant overlaid, the loop closure dashed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.report.figures.common import chain_angles_deg, colour, fmt, plt, save
from study.paths import ResultsDir
from study.pipelines import REFERENCE


def make(results: Path, out: Path) -> dict:
    paper = ResultsDir(results).paper
    chain_angles = chain_angles_deg(paper.manifest)
    samples = pd.read_csv(paper.samples)
    labels = list(dict.fromkeys(samples.label))
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), sharex=True)
    worst = {}
    for i in (1, 2, 3):
        top, bottom = axes[0, i - 1], axes[1, i - 1]
        chain = samples[samples.chain == i]
        for label in labels:
            rows = chain[chain.label == label]
            if rows.pipeline.iloc[0] == REFERENCE:
                continue
            error = np.abs(rows.omega - rows.omega_ref)
            top.plot(rows.t, rows.omega, color=colour(label, labels), lw=1.2, label=label)
            # exact zeros drawn at 1e-17 so that the log axis keeps them
            bottom.semilogy(rows.t, np.maximum(error, 1e-17), color=colour(label, labels), lw=1)
            worst[(label, i)] = float(np.nanmax(error)) if error.notna().any() else float("nan")
        ref = chain[chain.pipeline == REFERENCE]
        top.plot(ref.t, ref.omega, "k--", lw=1.5, label="loop-closure")
        top.set_title(f"arm {i} (chain at {chain_angles[i - 1]:.0f}°)")
        bottom.set_xlabel("t (s)")
    axes[0, 0].set_ylabel("ω (rad/s)")
    axes[1, 0].set_ylabel("|ω − ω loop closure| (rad/s)")
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=4, fontsize=7, bbox_to_anchor=(0.5, -0.06))
    fig.suptitle("Arm angular velocities on the paper's path (plan 45°, elevation 45°, 0.8 m/s)")
    return {"paths": save(fig, out, "fig2_arm_rates"),
            "max_abs_omega_error": {label: [worst[(label, i)] for i in (1, 2, 3)]
                                    for label in dict.fromkeys(label for label, _ in worst)}}


def caption(data: dict) -> str:
    text = "; ".join(f"{label}: {' / '.join(fmt(v) for v in values)}"
                     for label, values in data["max_abs_omega_error"].items())
    return ("**Figure 2** (paper Figures 6-7). Arm rates on the paper's path, the loop closure dashed, and "
            f"their deviation below. Max abs domega (rad/s) for chains 1 / 2 / 3: {text}.")
