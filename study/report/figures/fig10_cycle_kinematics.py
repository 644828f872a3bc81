"""Figure 10: arm angles, rates and accelerations through the pick-and-place cycle, each pipeline's default
overlaid, the loop closure dashed (issue 11)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.report.figures.common import colour, fmt, plt, save
from study.paths import ResultsDir
from study.pipelines import REFERENCE, pipeline_names

QUANTITIES = (("theta", "θ (rad)"), ("omega", "ω (rad/s)"), ("alpha", "α (rad/s²)"))


def make(results: Path, out: Path) -> dict:
    samples = pd.read_csv(ResultsDir(results).paper.cycle_samples, keep_default_na=False, na_values=[""])
    # each pipeline's default variant (its label is its name); the reference drawn dashed
    defaults = [label for label in dict.fromkeys(samples.label) if label in pipeline_names() and label != REFERENCE]
    fig, axes = plt.subplots(len(QUANTITIES), 3, figsize=(12, 8), sharex=True)
    worst: dict[str, dict[str, list[float]]] = {}
    for row, (name, axis_label) in enumerate(QUANTITIES):
        for i in (1, 2, 3):
            ax = axes[row, i - 1]
            chain = samples[samples.chain == i]
            for label in defaults:
                rows = chain[chain.label == label]
                if rows[name].isna().all():
                    continue
                ax.plot(rows.t, rows[name], color=colour(label, defaults), lw=1.2, label=label)
                error = float(np.nanmax(np.abs(rows[name] - rows[f"{name}_ref"])))
                worst.setdefault(label, {}).setdefault(name, []).append(error)
            ref = chain[chain.pipeline == REFERENCE]
            ax.plot(ref.t, ref[name], "k--", lw=1.2, label="loop closure")
            if row == 0:
                ax.set_title(f"arm {i}")
            if i == 1:
                ax.set_ylabel(axis_label)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=5, fontsize=7, bbox_to_anchor=(0.5, -0.04))
    fig.suptitle("Arm angles, rates and accelerations through the pick-and-place cycle")
    travel = float(np.max(np.abs(samples[samples.pipeline == REFERENCE].alpha_ref)))
    return {"paths": save(fig, out, "fig10_cycle_kinematics"), "max_abs_error": worst, "peak_alpha": travel}


def caption(data: dict) -> str:
    parts = []
    for label, by in data["max_abs_error"].items():
        alpha = by.get("alpha")
        omega = by.get("omega")
        text = f"{label}: max |dω| {fmt(max(omega))} rad/s" if omega else label
        if alpha:
            text += f", max |dα| {fmt(max(alpha))} rad/s²"
        parts.append(text)
    return ("**Figure 10.** Arm angles, rates and accelerations through the pick-and-place cycle (25 mm up, "
            "305 mm across, 25 mm down and back, cycloidal segments), the loop closure dashed; peak |α| "
            f"{data['peak_alpha']:.3g} rad/s². Largest deviations over the chains: " + "; ".join(parts) + ".")
