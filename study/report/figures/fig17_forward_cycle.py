"""Figure 17: the open-loop cycle in every forward engine: the arm-angle error against the reference motion
through the pick-and-place cycle under the reference torques (the largest of the three chains per sample,
log scale), each engine's accuracy figure of the forward-dynamics study dotted in its colour."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.experiments.cases import PipelineChoice
from study.paths import ResultsDir
from study.report.figures.common import Series, legend_outside, plt, save
from study.report.tables import read_table

#: rad: an error of exactly zero (the sample a run starts from) drawn at this floor on the log scale;
#: below RK4's roundoff over the cycle (~1e-13 rad), so no measured error is lifted by it.
FLOOR = 1e-16


def series_of(choice: str) -> Series:
    """The pipeline-variant of a forward choice as the figures draw it (its spec's label and style)."""
    parsed = PipelineChoice.parse(choice)
    return Series.of(parsed.name, parsed.resolved())


def make(results: Path, out: Path) -> dict:
    folder = ResultsDir(results).forward
    samples = read_table(folder.cycle_samples, keep_default_na=False, na_values=[""])
    cycle = pd.read_csv(folder.cycle, keep_default_na=False, na_values=[""])
    fig, ax = plt.subplots(figsize=(8.5, 4.2), layout="constrained")
    rows = []
    for row in cycle.itertuples():
        s = series_of(row.choice)
        drawn = samples[samples.choice == row.choice]
        if len(drawn):
            worst = drawn.groupby("t").theta_error.max()
            ax.semilogy(worst.index, np.maximum(worst.to_numpy(), FLOOR), **s.kw(markevery=50))
        if np.isfinite(row.target_theta):
            ax.axhline(row.target_theta, color=s.style.colour, ls=":", lw=1.2, label="_figure")
        rows.append({"pipeline-variant": s.label, "step (ms)": f"{1e3 * row.step:g}",
                     "max abs Δθ (rad)": float(row.max_theta_error), "figure (rad)": f"{row.target_theta:g}",
                     "max abs Δω / peak": float(row.max_rel_omega_error),
                     "figure (of peak)": f"{row.target_rel_omega:g}", "status": row.status})
    ax.set_xlabel("t (s)")
    ax.set_ylabel("max over chains |θ − θ_ref| (rad)")
    ax.set_title("Open loop under the reference torques, pick-and-place cycle (dotted: each engine's figure)")
    legend_outside(fig, ncol=3)
    within = int(np.sum(cycle.max_theta_error <= cycle.target_theta))
    return {"paths": save(fig, out, "fig17_forward_cycle"), "rows": rows,
            "errors": dict(zip(cycle.choice, cycle.max_theta_error)), "within": within, "engines": len(cycle)}


def caption(data: dict) -> str:
    return (f"**Figure 17.** Each forward engine driven open loop by the reference torques through the 0.5 s "
            f"cycle: its arm-angle error against the reference motion, and dotted its accuracy figure. "
            f"{data['within']} of {data['engines']} engines stay under their figure; the error of each is in "
            f"the table.")


def table(data: dict) -> list[dict]:
    return data["rows"]
