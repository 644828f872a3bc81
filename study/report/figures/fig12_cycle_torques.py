"""Figure 12: actuator torques through the pick-and-place cycle, every pipeline that computes them overlaid,
the reference (virtual power on the closed form) dashed, the deviation below in percent of the chain's peak;
and the reference's split into gravity, inertia and velocity terms (issue 12)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.report.figures.common import colour, plt, save
from study.paths import ResultsDir
from study.pipelines import REFERENCE

TERMS = ("gravity", "inertia", "velocity")


def make(results: Path, out: Path) -> dict:
    paper = ResultsDir(results).paper
    samples = pd.read_csv(paper.cycle_samples, keep_default_na=False, na_values=[""])
    extras = pd.read_csv(paper.cycle_extras, keep_default_na=False, na_values=[""])
    ref = samples[samples.pipeline == REFERENCE]
    if ref.tau.isna().all():
        raise FileNotFoundError("no reference torques in the cycle data (the robot has no [inertia] section)")
    with_tau = samples[(samples.pipeline != REFERENCE) & samples.tau.notna()]
    labels = list(dict.fromkeys(with_tau.label))
    fig, axes = plt.subplots(3, 3, figsize=(12, 8.5), sharex=True, gridspec_kw={"height_ratios": [2, 1, 1.2]})
    deviation, peaks, shares = {}, {}, {}
    terms = extras[extras.pipeline == REFERENCE]
    for i in (1, 2, 3):
        top, middle, bottom = axes[0, i - 1], axes[1, i - 1], axes[2, i - 1]
        r = ref[ref.chain == i]
        peak = float(np.max(np.abs(r.tau)))
        peaks[i] = peak
        for label in labels:
            rows = with_tau[(with_tau.label == label) & (with_tau.chain == i)]
            top.plot(rows.t, rows.tau, color=colour(label, labels), lw=1.1, label=label)
            error = 100.0 * np.abs(rows.tau.to_numpy() - rows.tau_ref.to_numpy()) / peak
            middle.plot(rows.t, error, color=colour(label, labels), lw=1)
            deviation.setdefault(label, []).append(float(np.max(error)))
        top.plot(r.t, r.tau, "k--", lw=1.3, label="reference")
        top.set_title(f"arm {i} (peak |τ| {peak:.2f} N m)")
        # the reference's terms for this chain (extras columns tau_<term>_<chain index>)
        total = sum(np.abs(terms[f"tau_{term}_{i - 1}"].to_numpy()) for term in TERMS)
        for term, c in zip(TERMS, ("tab:brown", "tab:purple", "tab:cyan")):
            values = terms[f"tau_{term}_{i - 1}"].to_numpy()
            bottom.plot(terms.t, values, color=c, lw=1, label=term)
            shares.setdefault(term, []).append(float(np.sum(np.abs(values)) / np.sum(total)))
        bottom.set_xlabel("t (s)")
    axes[0, 0].set_ylabel("τ (N m)")
    axes[1, 0].set_ylabel("|Δτ| (% of peak)")
    axes[2, 0].set_ylabel("reference terms (N m)")
    axes[2, 0].legend(fontsize=7)
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=5, fontsize=7, bbox_to_anchor=(0.5, -0.03))
    fig.suptitle("Actuator torques through the pick-and-place cycle")
    return {"paths": save(fig, out, "fig12_cycle_torques"), "max_deviation_percent": deviation,
            "peak_tau": peaks, "shares": shares}


def caption(data: dict) -> str:
    dev = "; ".join(f"{label}: {' / '.join(f'{v:.2g}' for v in values)} %"
                    for label, values in data["max_deviation_percent"].items())
    share = ", ".join(f"{term} {' / '.join(f'{100 * v:.0f}' for v in values)} %"
                      for term, values in data["shares"].items())
    peaks = " / ".join(f"{v:.2f}" for v in data["peak_tau"].values())
    return ("**Figure 12.** Actuator torques through the pick-and-place cycle (payload 0), the reference dashed "
            f"(peak |τ| {peaks} N m for chains 1 / 2 / 3), each pipeline's largest deviation in percent of the "
            f"chain's peak: {dev}. The reference's terms, as shares of the sum of their magnitudes over the "
            f"cycle (chains 1 / 2 / 3): {share}.")
