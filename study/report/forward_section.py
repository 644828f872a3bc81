"""The report's forward-dynamics words, from ``results/forward/`` (``delta-study forward``).

``answer(results)``: at most one line for the report's answer in brief (can the engines be used as
plants, and within what); ``section(results, figures)``: the ``### Forward dynamics`` subsection (what was
run, the table per engine, the two figures, and for an engine that misses its accuracy figure, why, from
the measurements). Every number is read from the tables the forward study wrote; nothing is computed
here but maxima and ratios of them. Both return no lines when the study's tables are missing.

The cost is a timing (CPU time of the integration per simulated second, this machine), read from the bench
run of this report (``results/bench.json``, its ``forward`` section), not from the forward study's tables
(those may be taken from the step store, computed elsewhere): it is printed in its own table whose every
row says ``seconds``, so that the report check (``stale``), which skips lines
quoting a time, never compares it, while every accuracy number of the main table stays checked.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from study.experiments.design import CYCLE_PATH
from study.experiments.forward_study import LINEAR_TORQUE_ENGINES, energy_summary
from study.paths import ResultsDir
from study.pipelines import get_spec
from study.report.figures import table_markdown
from study.report.figures.common import fmt
from study.report.figures.fig18_forward_convergence import ON_LINE

#: The two figures of the section, by their names in ``FIGURES``.
FIGURE_NAMES = ("fig17_forward_cycle", "fig18_forward_convergence")


def _tables(results: Path):
    folder = ResultsDir(Path(results)).forward
    read = lambda p: pd.read_csv(p, keep_default_na=False, na_values=[""])  # noqa: E731
    return read(folder.cycle), read(folder.convergence), read(folder.energy)


def _bench_cost(results: Path) -> tuple[list[dict], int | None]:
    """The bench's forward timings (``results/bench.json``: ``forward.choices``), one dict per choice that
    was timed, and the bench's rounds; no rows when the bench did not run or skipped the part."""
    path = ResultsDir(Path(results)).bench
    try:
        choices = json.loads(path.read_text()).get("forward", {}).get("choices", {})
    except (OSError, ValueError, AttributeError):
        return [], None
    rows = [{"choice": c, **v} for c, v in choices.items()
            if isinstance(v, dict) and math.isfinite(v.get("cpu_s_per_simulated_s", math.nan))]
    return rows, max((int(r["rounds"]) for r in rows), default=None)


def _label(pipeline: str) -> str:
    return get_spec(pipeline).label


def _md(frame: pd.DataFrame) -> list[str]:
    lines = ["| " + " | ".join(frame.columns) + " |", "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(str(v).replace("|", "\\|") for v in row) + " |" for row in frame.itertuples(index=False)]
    return lines


def _within(row) -> bool:
    return (row.status == "ok" and math.isfinite(row.max_theta_error) and row.max_theta_error <= row.target_theta
            and math.isfinite(row.max_rel_omega_error) and row.max_rel_omega_error <= row.target_rel_omega)


def answer(results: Path) -> list[str]:
    """One line: which engines reproduce the cycle open loop within their figure, with the numbers."""
    try:
        cycle, _, _ = _tables(results)
    except FileNotFoundError:
        return []
    good = [r for r in cycle.itertuples() if _within(r)]
    bad = [r for r in cycle.itertuples() if not _within(r)]
    text = (f"- **As plants:** driven open loop by the reference torques through the {CYCLE_PATH.duration:g} s pick-and-place cycle, "
            f"{len(good)} of {len(cycle)} forward engines reproduce the motion within their accuracy figure "
            f"(max arm-angle error: "
            + ", ".join(f"{_label(r.pipeline)} {fmt(r.max_theta_error)} rad" for r in good) + ")")
    if bad:
        text += "; " + ", ".join(f"{_label(r.pipeline)} does not ({fmt(r.max_theta_error)} rad against "
                                 f"{r.target_theta:g}, status {r.status})" for r in bad)
    return [text + "."]


def _why_missed(row, convergence: pd.DataFrame) -> str:
    """A measured reason for an engine that misses its figure: its run failed, or its error against the
    step (order and the finest step's error), or its own status."""
    if row.status == "failed" or not math.isfinite(row.max_theta_error):
        return f"- {_label(row.pipeline)}: the run gave no result ({row.status}: {row.message})."
    rows = convergence[(convergence.choice == row.choice) & (convergence.kind == "engine")].sort_values("step")
    if len(rows):
        finest = rows.iloc[0]
        return (f"- {_label(row.pipeline)}: {fmt(row.max_theta_error)} rad at its default step "
                f"{row.step * 1e3:g} ms against the figure {row.target_theta:g} rad; its error falls with "
                f"order {finest.order:.2f} in the step, to {fmt(finest.max_theta_error)} rad at "
                f"{finest.step * 1e3:g} ms (status {row.status}).")
    return (f"- {_label(row.pipeline)}: {fmt(row.max_theta_error)} rad against the figure {row.target_theta:g} rad "
            f"(status {row.status}; no step study of this engine).")


def section(results: Path, figures: dict) -> list[str]:
    """The ``### Forward dynamics`` subsection (markdown lines)."""
    try:
        cycle, convergence, energy = _tables(results)
    except FileNotFoundError as exc:
        return ["### Forward dynamics", "", f"Not run: its input is missing ({exc.filename}); run "
                "`delta-study forward`.", ""]
    drift = energy_summary(energy).set_index("choice") if len(energy) else pd.DataFrame()
    orders = convergence[convergence.kind == "engine"].groupby("choice").order.first()
    table = pd.DataFrame({
        "engine": [_label(p) for p in cycle.pipeline],
        "step (ms)": [f"{1e3 * s:g}" for s in cycle.step],
        "max abs arm-angle error (rad)": cycle.max_theta_error.map(fmt),
        "figure (rad)": cycle.target_theta.map(lambda v: f"{v:g}"),
        "max rate error / peak": cycle.max_rel_omega_error.map(fmt),
        "figure (of peak)": cycle.target_rel_omega.map(lambda v: f"{v:g}"),
        "status": cycle.status,
        "observed order": [f"{orders[c]:.2f}" if c in orders.index and np.isfinite(orders[c]) else "n/a"
                           for c in cycle.choice],
        "free-swing energy drift (J)": [fmt(drift.max_drift_J[c]) if c in drift.index else "n/a"
                                        for c in cycle.choice],
    })
    lines = ["### Forward dynamics", "",
             "Every engine with a forward mode was driven by the reference torques (the closed form's, along "
             f"the path's law at any time) from the start of the {CYCLE_PATH.duration:g} s pick-and-place cycle, open "
             "loop, at its "
             "default step, its own status from its step-halving estimate. The exact answer of that problem is "
             "the reference motion itself, so the error is |theta - theta_ref| per sample and chain, and the "
             "rate error is taken over the chain's peak rate. Error against the step: the same run at "
             + "; ".join(f"{_label(c.partition(':')[0])} "
                         + ", ".join(f"{1e3 * s:g}" for s in g.step) + " ms"
                         for c, g in convergence[convergence.kind == "engine"].groupby("choice", sort=False))
             + ", estimate off; the order is the log-log slope. Energy: a free swing from rest at home, "
             "torques zero, gravity on, over "
             f"{energy.t.max():g} s (it ends before the robot falls to its stretched boundary); E = T + U is the "
             "reference's mass model evaluated on each engine's arm angles and rates, so it measures the "
             "engine's motion with the reference's energy function (a model whose masses differ shows that as "
             "drift too).", "",
             *_md(table), ""]
    for name in FIGURE_NAMES:
        info = figures.get(name, {})
        if "paths" in info:
            lines += [f"![{name}](figures/{Path(info['paths'][0]).name})", "", info["caption"], "",
                      *table_markdown(info.get("table"))]
        else:
            lines += [f"- `{name}`: not drawn ({info.get('missing', 'not made')}).", ""]
    missed = [r for r in cycle.itertuples() if not _within(r)]
    if missed:
        lines += ["Where an engine misses its figure:", ""] + [_why_missed(r, convergence) for r in missed] + [""]
    else:
        lines += ["No engine misses its figure on the cycle.", ""]
    linear = convergence[convergence.kind == "linear_torque"].sort_values("step")
    engines = convergence[(convergence.kind == "engine") & convergence.pipeline.isin(LINEAR_TORQUE_ENGINES)]
    pairs, agree = [], True
    for _, r in linear.iterrows():
        same = engines[np.isclose(engines.step, r.step)]
        if len(same):
            agree &= bool(np.all(np.abs(same.max_theta_error - r.max_theta_error) <= ON_LINE * r.max_theta_error))
            pairs.append(f"{1e3 * r.step:g} ms: {fmt(r.max_theta_error)} rad against "
                         + ", ".join(f"{_label(e.pipeline)} {fmt(e.max_theta_error)}" for e in same.itertuples()))
    if pairs:
        verdict = (f"makes the same error, within {ON_LINE:.0%} at every step, so their error is that "
                   "representation of the input, not their integrator or constraints" if agree else
                   f"does not make the same error (more than {ON_LINE:.0%} apart at some step): their own "
                   "integration or constraints add to it")
        lines += ["MuJoCo and Exudyn read the torque at their step ends only, linear in between; the exact "
                  "dynamics driven by that same piecewise-linear torque (integrated by the reference's RK4 at "
                  f"its default step; its error falls at order {linear.order.iloc[0]:.2f} in the spacing of the "
                  f"torque's samples) {verdict} ("
                  + "; ".join(pairs) + ").", ""]
    cost, rounds = _bench_cost(results)
    if cost:
        lines += ["Cost (timings of this machine, not results, from this report's bench run `results/bench.json`: "
                  "CPU seconds of the integration per simulated second at the default step without the estimate, "
                  f"the set-up cancelled by differencing two run lengths, median of {rounds} with the "
                  "interquartile range; a run with its status adds its step-halving run, half as much again):", "",
                  "| engine | step (ms) | CPU per simulated second | interquartile range |", "|---|---|---|---|"]
        lines += [f"| {_label(r['choice'].partition(':')[0])} | {1e3 * r['step_s']:g} | "
                  f"{r['cpu_s_per_simulated_s']:.3g} seconds | {r['quartiles_s'][0]:.3g}-{r['quartiles_s'][1]:.3g} "
                  "seconds |" for r in cost]
        lines += [""]
    return lines
