"""Figure 10: arm angles, rates and accelerations through the pick-and-place cycle, each pipeline's default
overlaid, the loop closure dashed. A pipeline that takes a quantity from the closed form (``from_reference``
in its spec) is not drawn for it: comparing it with the reference is no test."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.report.figures.common import REFERENCE_LINE, legend_outside, plt, save, series_in
from study.paths import ResultsDir
from study.pipelines import REFERENCE
from study.report.tables import read_table

QUANTITIES = (("theta", "θ (rad)"), ("omega", "ω (rad/s)"), ("alpha", "α (rad/s²)"))


def make(results: Path, out: Path) -> dict:
    samples = read_table(ResultsDir(results).paper.cycle_samples, keep_default_na=False, na_values=[""])
    # each pipeline's default variant (no non-default value in its label)
    series = [s for s in series_in(samples) if s.label == s.pipeline]
    fig, axes = plt.subplots(len(QUANTITIES), 3, figsize=(12, 8), sharex=True, sharey="row", layout="constrained")
    worst: dict[str, dict[str, float]] = {s.label: {} for s in series}
    copied: dict[str, list[str]] = {}
    for row, (name, axis_label) in enumerate(QUANTITIES):
        for i in (1, 2, 3):
            ax = axes[row, i - 1]
            chain = samples[samples.chain == i]
            for s in series:
                rows = chain[chain.label == s.label]
                if s.copies(name):
                    if name not in copied.setdefault(s.label, []):
                        copied[s.label].append(name)
                    continue
                if rows[name].isna().all():
                    continue
                ax.plot(rows.t, rows[name], **s.kw(markevery=max(len(rows) // 10, 1), ms=3))
                error = float(np.nanmax(np.abs(rows[name] - rows[f"{name}_ref"])))
                worst[s.label][name] = max(worst[s.label].get(name, 0.0), error)
            ref = chain[chain.pipeline == REFERENCE]
            ax.plot(ref.t, ref[name], label=REFERENCE, **REFERENCE_LINE)
            if row == 0:
                ax.set_title(f"arm {i}", fontsize=9)
            if i == 1:
                ax.set_ylabel(axis_label)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    legend_outside(fig, ncol=5)
    fig.suptitle("Arm angles, rates and accelerations through the pick-and-place cycle")
    ref = samples[samples.pipeline == REFERENCE]
    peaks = {name: float(np.max(np.abs(ref[f"{name}_ref"]))) for name, _ in QUANTITIES}
    # on the curve at the figure's scale: within 1 % of the quantity's peak
    on_curve = all(error < 1e-2 * peaks[q] for by in worst.values() for q, error in by.items())
    return {"paths": save(fig, out, "fig10_cycle_kinematics"), "max_abs_error": worst, "peak_alpha": peaks["alpha"],
            "peaks": peaks, "on_curve": on_curve, "from_reference": copied}


def caption(data: dict) -> str:
    text = ("**Figure 10.** Arm angles, rates and accelerations through the pick-and-place cycle (25 mm up, "
            f"305 mm across, 25 mm down and back; peak |α| {data['peak_alpha']:.3g} rad/s²), the loop closure "
            "dashed" + (": every drawn pipeline lies on it at this scale." if data.get("on_curve") else "."))
    if data.get("from_reference"):
        names = ", ".join(f"`{k}`" for k in data["from_reference"])
        text += f" Not drawn: {names}, {'which take' if len(data['from_reference']) > 1 else 'which takes'} them from the closed form."
    return text


def table(data: dict) -> list[dict]:
    columns = {"theta": "max abs Δθ (rad)", "omega": "max abs Δω (rad/s)", "alpha": "max abs Δα (rad/s²)"}
    rows = [{"pipeline-variant": label, **{columns[q]: by.get(q) for q in columns}}
            for label, by in data["max_abs_error"].items() if by]
    rows += [{"pipeline-variant": label, **{columns[q]: "from the closed form" for q in quantities}}
             for label, quantities in data.get("from_reference", {}).items()]
    return rows
