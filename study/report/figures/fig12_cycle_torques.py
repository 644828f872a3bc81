"""Figure 12: actuator torques through the pick-and-place cycle: the reference (virtual power on the closed
form) with its split into gravity, inertia and velocity terms above, every pipeline's deviation from it below,
in percent of the chain's peak on one log scale."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.report.figures.common import REFERENCE_LINE, legend_outside, plt, save, series_in
from study.paths import ResultsDir
from study.pipelines import REFERENCE
from study.report.tables import read_table

#: The reference's terms: neutral shades and line styles (they are no pipeline-variants).
TERMS = (("gravity", dict(color="0.45", ls=":")), ("inertia", dict(color="0.25", ls="-")),
         ("velocity", dict(color="0.65", ls="-.")))
FLOOR = 1e-12  # %: exact zeros drawn at the floor of the log axis


def make(results: Path, out: Path) -> dict:
    paper = ResultsDir(results).paper
    samples = read_table(paper.cycle_samples, keep_default_na=False, na_values=[""])
    extras = read_table(paper.cycle_extras, keep_default_na=False, na_values=[""])
    ref = samples[samples.pipeline == REFERENCE]
    if ref.tau.isna().all():
        raise FileNotFoundError("no reference torques in the cycle data (the robot has no [inertia] section)")
    with_tau = samples[(samples.pipeline != REFERENCE) & samples.tau.notna()]
    series = series_in(with_tau)
    fig, axes = plt.subplots(2, 3, figsize=(12, 7), sharex=True, sharey="row", layout="constrained",
                             gridspec_kw={"height_ratios": [1, 1.3]})
    deviation, peaks, shares = {s.label: [] for s in series}, {}, {}
    terms = extras[extras.pipeline == REFERENCE]
    for i in (1, 2, 3):
        top, bottom = axes[0, i - 1], axes[1, i - 1]
        r = ref[ref.chain == i]
        peak = float(np.max(np.abs(r.tau)))
        peaks[i] = peak
        # the reference's terms for this chain (extras columns tau_<term>_<chain index>)
        total = sum(np.abs(terms[f"tau_{term}_{i - 1}"].to_numpy()) for term, _ in TERMS)
        for term, line in TERMS:
            values = terms[f"tau_{term}_{i - 1}"].to_numpy()
            top.plot(terms.t, values, lw=1, label=f"reference: {term} term", **line)
            shares.setdefault(term, []).append(float(np.sum(np.abs(values)) / np.sum(total)))
        top.plot(r.t, r.tau, label=REFERENCE, **REFERENCE_LINE)
        top.set_title(f"arm {i} (peak |τ| {peak:.2f} N m)", fontsize=9)
        for s in series:
            rows = with_tau[(with_tau.label == s.label) & (with_tau.chain == i)]
            error = 100.0 * np.abs(rows.tau.to_numpy() - rows.tau_ref.to_numpy()) / peak
            bottom.semilogy(rows.t, np.maximum(error, FLOOR), **s.kw(markevery=max(len(rows) // 8, 1), ms=3, lw=0.9))
            deviation[s.label].append(float(np.max(error)))
        bottom.set_xlabel("t (s)")
    axes[0, 0].set_ylabel("reference τ and its terms (N m)")
    axes[1, 0].set_ylabel("|Δτ| (% of the chain's peak)")
    legend_outside(fig, ncol=3)
    fig.suptitle("Actuator torques through the pick-and-place cycle (payload 0)")
    return {"paths": save(fig, out, "fig12_cycle_torques"), "max_deviation_percent": deviation,
            "peak_tau": peaks, "shares": shares}


def caption(data: dict) -> str:
    inertia = data["shares"].get("inertia")
    text = ("**Figure 12.** The reference's actuator torques through the pick-and-place cycle with their gravity, "
            "inertia and velocity terms (top), and each pipeline's deviation from them on one log scale (bottom)")
    if inertia:
        text += f"; inertia carries {100 * min(inertia):.0f} to {100 * max(inertia):.0f} % of the torque's magnitude"
    return text + "."


def table(data: dict) -> list[dict]:
    chains = list(data["peak_tau"])
    rows = [{"quantity": "reference peak abs τ (N m)", **{f"chain {i}": f"{data['peak_tau'][i]:.2f}" for i in chains}}]
    rows += [{"quantity": f"{term} term's share (%)", **{f"chain {i}": f"{100 * v:.0f}" for i, v in zip(chains, values)}}
             for term, values in data["shares"].items()]
    rows += [{"quantity": f"{label}: max abs Δτ (% of peak)", **{f"chain {i}": v for i, v in zip(chains, values)}}
             for label, values in data["max_deviation_percent"].items()]
    return rows
