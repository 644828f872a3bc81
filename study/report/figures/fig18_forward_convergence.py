"""Figure 18: the forward engines' error against their step on the cycle (log-log, the observed order in
the table), beside the exact dynamics under a torque linear between step ends (grey); and the energy drift
of a free swing under gravity (torques zero) against time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

import matplotlib.ticker

from study.experiments.forward_study import energy_summary
from study.paths import ResultsDir
from study.report.figures.common import DECORATION, legend_outside, plt, save
from study.report.figures.fig17_forward_cycle import series_of

#: J: a drift of exactly zero (the swing's first sample) drawn at this floor on the log scale.
FLOOR = 1e-16
#: An engine "lies on" the linear-torque line when its error at every common step is within this fraction
#: of the line's (the engines' own integration and constraint errors then add less than that).
ON_LINE = 0.05


def make(results: Path, out: Path) -> dict:
    folder = ResultsDir(results).forward
    convergence = pd.read_csv(folder.convergence, keep_default_na=False, na_values=[""])
    energy = pd.read_csv(folder.energy, keep_default_na=False, na_values=[""])
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    rows, orders, linear = [], {}, {}
    summary = energy_summary(energy).set_index("choice") if len(energy) else pd.DataFrame()
    for choice, g in convergence[convergence.kind == "engine"].groupby("choice", sort=False):
        s = series_of(choice)
        orders[s.label] = float(g.order.iloc[0])
        left.loglog(1e3 * g.step, g.max_theta_error, **s.kw(ms=5, lw=1.3))
        rows.append({"pipeline-variant": s.label, "steps (ms)": ", ".join(f"{1e3 * h:g}" for h in g.step),
                     "observed order": f"{orders[s.label]:.2f}",
                     "max abs Δθ at the coarsest (rad)": float(g.max_theta_error.iloc[0]),
                     "free-swing drift (J)": float(summary.max_drift_J[choice]) if choice in summary.index else None,
                     "drift / max kinetic energy": float(summary.rel_drift[choice]) if choice in summary.index else None})
    for choice, g in convergence[convergence.kind == "linear_torque"].groupby("choice", sort=False):
        linear = dict(zip(g.step, g.max_theta_error))
        left.loglog(1e3 * g.step, g.max_theta_error, color=DECORATION, ls="--", lw=1.3, label=choice)
        rows.append({"pipeline-variant": choice, "steps (ms)": ", ".join(f"{1e3 * h:g}" for h in g.step),
                     "observed order": f"{g.order.iloc[0]:.2f}",
                     "max abs Δθ at the coarsest (rad)": float(g.max_theta_error.iloc[0]),
                     "free-swing drift (J)": None, "drift / max kinetic energy": None})
    engines = convergence[convergence.kind == "engine"]
    on_line = []
    for choice, g in engines.groupby("choice", sort=False):
        common = [(e, linear[h]) for h, e in zip(g.step, g.max_theta_error) if h in linear]
        if common and all(abs(e - ref) <= ON_LINE * ref for e, ref in common):
            on_line.append(series_of(choice).label)
    ticks = sorted(set(1e3 * convergence.step))
    left.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    left.set_xticks(ticks, [f"{t:g}" for t in ticks])
    left.set_xlabel("step (ms)")
    left.set_ylabel("max |θ − θ_ref| over the cycle (rad)")
    left.set_title("Error against the step (estimate off)")
    for choice, g in energy.groupby("choice", sort=False):
        s = series_of(choice)
        right.semilogy(g.t, np.maximum(np.abs(g.drift.to_numpy()), FLOOR), **s.kw(markevery=30))
    right.set_xlabel("t (s)")
    right.set_ylabel("|E − E(0)| (J), the reference's energy")
    right.set_title("Free swing under gravity, torques zero")
    legend_outside(fig, ncol=3)
    return {"paths": save(fig, out, "fig18_forward_convergence"), "orders": orders, "linear_torque": linear,
            "rows": rows, "on_line": on_line}


def caption(data: dict) -> str:
    on_line = data.get("on_line") or []
    grey = (f"{' and '.join(on_line)} lie within {ON_LINE:.0%} of the grey line, the exact dynamics under a "
            "torque linear between step ends" if on_line else
            "grey: the exact dynamics under a torque linear between step ends")
    return (f"**Figure 18.** Left: each engine's cycle error against its step, the slope its order; {grey}. "
            "Right: the reference's energy along each engine's free swing, torques zero. Orders and drifts in "
            "the table.")


def table(data: dict) -> list[dict]:
    return data["rows"]
