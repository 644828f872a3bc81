"""Figure 7: convergence with the sample interval dt: MuJoCo's error against its timestep, the
``integrate`` variant's drift against dt (and Exudyn for comparison)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

import matplotlib.ticker

from study.experiments.cases import PipelineChoice
from study.report.figures.common import Series, legend_outside, plt, save, variant_from_text
from study.paths import ResultsDir

SLOPE_FLOOR = 1e-10  # rad, rad/s: errors below this are Newton tolerance or roundoff, not discretisation


def _series(group: pd.DataFrame) -> Series:
    """The pipeline-variant of one choice's rows (MuJoCo's timestep study is MuJoCo's own variant)."""
    if "variant" in group and isinstance(group.variant.iloc[0], str) and group.variant.iloc[0]:
        return Series.of(group.pipeline.iloc[0], variant_from_text(group.variant.iloc[0]))
    choice = PipelineChoice.parse(group.choice.iloc[0])
    return Series.of(choice.name, choice.resolved())


def make(results: Path, out: Path) -> dict:
    table = pd.read_csv(ResultsDir(results).convergence.table, keep_default_na=False, na_values=[""])
    table = table[table.status != "failed"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.9), sharex=True, layout="constrained")
    slopes = {}
    for _, group in table.groupby("choice", sort=False):
        s = _series(group)
        worst = group.groupby("dt").agg(theta=("max_abs_theta_error", "max"), omega=("max_abs_omega_error", "max"))
        dt = worst.index.to_numpy()
        for ax, column in zip(axes, ("theta", "omega")):
            ax.loglog(1e3 * dt, np.maximum(worst[column], 1e-16), **s.kw(ms=5, lw=1.3))
        # A slope only means something above the solver's own tolerance; below it the error is noise.
        slopes[s.label] = {column: float(np.polyfit(np.log(dt), np.log(worst[column]), 1)[0])
                           if worst[column].min() > SLOPE_FLOOR else None for column in ("theta", "omega")}
    axes[0].set_ylabel("max |Δθ| over chains (rad)")
    axes[1].set_ylabel("max |Δω| over chains (rad/s)")
    ticks = sorted(set(1e3 * table.dt))
    for ax in axes:
        ax.set_xlabel("dt, or MuJoCo's timestep (ms)")
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
    legend_outside(fig, ncol=4)
    fig.suptitle("Error against the loop closure as the sample interval shrinks (paper's path)")
    return {"paths": save(fig, out, "fig7_convergence"), "slopes": slopes}


def caption(data: dict) -> str:
    return ("**Figure 7.** Error against the sample interval on the paper's path (MuJoCo: its own timestep "
            "inside 1 ms samples). The slope of a log-log line is the order of convergence (table); a line at "
            "the solver's tolerance has none: its error does not come from dt.")


def table(data: dict) -> list[dict]:
    slope = lambda v: f"{v:.2f}" if v is not None else "none (at solver tolerance)"  # noqa: E731
    return [{"pipeline-variant": k, "slope of max abs Δθ": slope(v["theta"]), "slope of max abs Δω": slope(v["omega"])}
            for k, v in data["slopes"].items()]
