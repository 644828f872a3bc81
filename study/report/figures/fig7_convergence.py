"""Figure 7: convergence with the sample interval dt: MuJoCo's error against its timestep, the
``integrate`` variant's drift against dt (and Exudyn for comparison)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

import matplotlib.ticker

from study.report.figures.common import plt, save
from study.paths import ResultsDir

SLOPE_FLOOR = 1e-10  # rad, rad/s: errors below this are Newton tolerance or roundoff, not discretisation


def make(results: Path, out: Path) -> dict:
    table = pd.read_csv(ResultsDir(results).convergence.table, keep_default_na=False, na_values=[""])
    table = table[table.status != "failed"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    slopes = {}
    for choice, group in table.groupby("choice", sort=False):
        worst = group.groupby("dt").agg(theta=("max_abs_theta_error", "max"), omega=("max_abs_omega_error", "max"))
        dt = worst.index.to_numpy()
        for ax, column in zip(axes, ("theta", "omega")):
            ax.loglog(1e3 * dt, np.maximum(worst[column], 1e-16), "o-", label=choice)
        # A slope only means something above the solver's own tolerance; below it the error is noise.
        slopes[choice] = {column: float(np.polyfit(np.log(dt), np.log(worst[column]), 1)[0])
                          if worst[column].min() > SLOPE_FLOOR else None for column in ("theta", "omega")}
    axes[0].set_ylabel("max |Δθ| over chains (rad)")
    axes[1].set_ylabel("max |Δω| over chains (rad/s)")
    ticks = sorted(set(1e3 * table.dt))
    for ax in axes:
        ax.set_xlabel("dt, or MuJoCo's timestep (ms)")
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
    axes[0].legend(fontsize=7)
    fig.suptitle("Error against the loop closure as the sample interval shrinks (paper's path)")
    return {"paths": save(fig, out, "fig7_convergence"), "slopes": slopes}


def caption(data: dict) -> str:
    slope = lambda v: f"{v:.2f}" if v is not None else "none (at solver tolerance)"  # noqa: E731
    text = "; ".join(f"{k}: theta {slope(v['theta'])}, omega {slope(v['omega'])}" for k, v in data["slopes"].items())
    return (f"**Figure 7.** Error against dt (MuJoCo: its timestep inside 1 ms samples) on the paper's path; "
            f"log-log slopes of the max errors: {text}.")
