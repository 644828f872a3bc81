"""Figure 18: the forward engines' error against their step on the cycle (log-log, the observed order in
the legend), and the energy drift of a free swing under gravity (torques zero) against time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

import matplotlib.ticker

from study.experiments.forward_study import energy_summary
from study.paths import ResultsDir
from study.pipelines import get_spec
from study.report.figures.common import fmt, plt, save

#: J: a drift of exactly zero (the swing's first sample) drawn at this floor on the log scale.
FLOOR = 1e-16
#: One marker per engine in the convergence panel (two engines' errors may coincide: both visible).
MARKERS = ("o", "s", "^", "D", "v", "P")


def _pipeline(choice: str) -> str:
    return choice.partition(":")[0]


def make(results: Path, out: Path) -> dict:
    folder = ResultsDir(results).forward
    convergence = pd.read_csv(folder.convergence, keep_default_na=False, na_values=[""])
    energy = pd.read_csv(folder.energy, keep_default_na=False, na_values=[""])
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.8))
    orders, linear = {}, {}
    engines = convergence[convergence.kind == "engine"]
    for k, (choice, g) in enumerate(engines.groupby("choice", sort=False)):
        spec = get_spec(_pipeline(choice))
        orders[choice] = float(g.order.iloc[0])
        left.loglog(1e3 * g.step, g.max_theta_error, MARKERS[k % len(MARKERS)] + "-", color=spec.colour,
                    label=f"{spec.label}: order {orders[choice]:.2f}", ms=5 + 2 * (k % 2), mfc="none" if k % 2 else None)
    for choice, g in convergence[convergence.kind == "linear_torque"].groupby("choice", sort=False):
        linear = dict(zip(g.step, g.max_theta_error))
        left.loglog(1e3 * g.step, g.max_theta_error, "k--", lw=1, label=f"{choice}: order {g.order.iloc[0]:.2f}")
    ticks = sorted(set(1e3 * convergence.step))
    left.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    left.set_xticks(ticks, [f"{t:g}" for t in ticks])
    left.set_xlabel("step (ms)")
    left.set_ylabel("max |θ − θ_ref| over the cycle (rad)")
    left.set_title("Error against the step (estimate off)")
    left.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.16), ncol=2, frameon=False)
    for choice, g in energy.groupby("choice", sort=False):
        spec = get_spec(_pipeline(choice))
        right.semilogy(g.t, np.maximum(np.abs(g.drift.to_numpy()), FLOOR), color=spec.colour, lw=1.1,
                       label=spec.label)
    right.set_xlabel("t (s)")
    right.set_ylabel("|E − E(0)| (J), reference's energy")
    right.set_title("Free swing under gravity, torques zero")
    right.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    summary = energy_summary(energy)
    table = summary.assign(order=summary.choice.map(orders))[["choice", "order", "max_drift_J", "rel_drift",
                                                              "status"]]
    return {"paths": save(fig, out, "fig18_forward_convergence"), "orders": orders, "linear_torque": linear,
            "drift": dict(zip(summary.choice, summary.max_drift_J)), "table": table}


def caption(data: dict) -> str:
    orders = ", ".join(f"{_pipeline(c)} {v:.2f}" for c, v in data["orders"].items())
    drift = ", ".join(f"{_pipeline(c)} {fmt(v)}" for c, v in data["drift"].items())
    coarsest = max(data["linear_torque"]) if data.get("linear_torque") else None
    linear = (f" Dashed: exact dynamics, torque linear between step ends ({fmt(data['linear_torque'][coarsest])} "
              f"rad at {1e3 * coarsest:g} ms)." if coarsest else "")
    return (f"**Figure 18.** Left: cycle arm-angle error against the step; orders {orders}.{linear} Right: "
            f"free-swing energy drift (J, reference's energy function): {drift}.")
