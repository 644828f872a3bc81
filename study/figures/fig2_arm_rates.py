"""Figure 2 (the paper's Figures 6 and 7): arm angular velocity against time on the paper's path, each
chain, every pipeline and variant overlaid, the loop closure dashed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.figures._common import CHAIN_ANGLES_DEG, colour, plt, save


def make(results: Path, out: Path) -> dict:
    samples = pd.read_csv(results / "paper" / "samples.csv")
    labels = list(dict.fromkeys(samples.label))
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), sharex=True)
    worst = {}
    for i, ax in enumerate(axes, start=1):
        chain = samples[samples.chain == i]
        for label in labels:
            rows = chain[chain.label == label]
            if label == "loop-closure":
                continue
            ax.plot(rows.t, rows.omega, color=colour(label, labels), lw=1.2, label=label)
            worst[(label, i)] = float(np.nanmax(np.abs(rows.omega - rows.omega_ref)))
        ref = chain[chain.label == "loop-closure"]
        ax.plot(ref.t, ref.omega, "k--", lw=1.5, label="loop-closure")
        ax.set_title(f"arm {i} (chain at {CHAIN_ANGLES_DEG[i - 1]:.0f}°)")
        ax.set_xlabel("t (s)")
    axes[0].set_ylabel("ω (rad/s)")
    axes[-1].legend(fontsize=7, loc="best")
    fig.suptitle("Arm angular velocities on the paper's path (plan 45°, elevation 45°, 0.8 m/s)")
    return {"paths": save(fig, out, "fig2_arm_rates"),
            "max_abs_omega_error": {f"{label} | chain {i}": v for (label, i), v in worst.items()}}
