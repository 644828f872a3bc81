"""Figure 17: the open-loop cycle in every forward engine: the arm-angle error against the reference motion
through the pick-and-place cycle under the reference torques (the largest of the three chains per sample,
log scale), each engine's accuracy figure of the forward-dynamics study dotted in its colour."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.paths import ResultsDir
from study.pipelines import get_spec
from study.report.figures.common import fmt, plt, save

#: rad: an error of exactly zero (a sample the run starts from) drawn at this floor on the log scale;
#: below RK4's roundoff over the cycle (~1e-13 rad), so no measured error is lifted by it.
FLOOR = 1e-16


def cycle_table(results: Path) -> pd.DataFrame:
    """One row per engine: step, max arm-angle error, max rate error over the chain's peak, the figure to
    reach, the status (``results/forward/cycle.csv``)."""
    table = pd.read_csv(ResultsDir(results).forward.cycle, keep_default_na=False, na_values=[""])
    return table[["choice", "pipeline", "step", "max_theta_error", "target_theta", "max_rel_omega_error",
                  "target_rel_omega", "status"]]


def make(results: Path, out: Path) -> dict:
    folder = ResultsDir(results).forward
    samples = pd.read_csv(folder.cycle_samples, keep_default_na=False, na_values=[""])
    table = cycle_table(results)
    fig, ax = plt.subplots(figsize=(8.5, 3.6))
    for _, row in table.iterrows():
        rows = samples[samples.choice == row.choice]
        if rows.empty:
            continue
        worst = rows.groupby("t").theta_error.max()
        spec = get_spec(row.pipeline)
        ax.semilogy(worst.index, np.maximum(worst.to_numpy(), FLOOR), color=spec.colour, lw=1.1,
                    label=f"{spec.label} (step {row.step * 1e3:g} ms)")
        if np.isfinite(row.target_theta):
            ax.axhline(row.target_theta, color=spec.colour, ls=":", lw=1.2)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("max over chains |θ − θ_ref| (rad)")
    ax.set_title("Open loop under the reference torques: pick-and-place cycle (dotted: each engine's figure)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return {"paths": save(fig, out, "fig17_forward_cycle"), "table": table,
            "errors": dict(zip(table.choice, table.max_theta_error)),
            "within": int(np.sum(table.max_theta_error <= table.target_theta)), "engines": len(table)}


def caption(data: dict) -> str:
    worst = max(data["errors"].items(), key=lambda kv: kv[1] if np.isfinite(kv[1]) else np.inf)
    return (f"**Figure 17.** Arm-angle error of each forward engine against the reference motion on the 0.5 s "
            f"cycle under the reference torques, open loop; dotted: each engine's accuracy figure. "
            f"{data['within']} of {data['engines']} engines stay within theirs; the largest error is "
            f"{fmt(worst[1])} rad ({worst[0].partition(':')[0]}).")
