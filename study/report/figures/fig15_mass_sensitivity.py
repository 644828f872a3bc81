"""Figure 15: each torque model's signed error on the peak and the RMS torque over the pick-and-place cycle,
against the mass varied (each mass of [inertia] at 0.5x, 1x, 2x, and the payload from 0 to the rated one),
per robot; above zero the model over-estimates (a motor chosen with it is conservative), below it does not
(``delta-study design``, results/design/sensitivity.csv)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.report.figures.common import plt, save

#: One colour and marker per controller or torque model, the same in Figures 15 and 16: the pipelines'
#: own styles where the model is a pipeline's variant (simplified blue and teal, lumped-mass olive), the
#: reference black, the models without inertia (controller only) purple and red.
MODEL_STYLES = {"reference": ("black", "s"), "simplified:rod_mass=lumped": ("tab:blue", "o"),
                "simplified:rod_mass=ignored": ("#469990", "<"), "lumped-mass:split=half": ("tab:olive", "D"),
                "lumped-mass:split=two-thirds": ("#808000", "d"), "gravity": ("#911eb4", "^"),
                "none": ("#e6194b", "x")}
#: Readable names of the varied masses, in the order of the x axis.
GROUPS = {"arm_mass": "arm mass", "arm_inertia": "arm inertia", "forearm_mass": "forearm mass",
          "rod_mass": "rod mass", "platform_mass": "platform mass", "payload": "payload"}
METRICS = (("peak_tau_error", "peak |τ|"), ("rms_tau_error", "RMS τ"))


def percent_range(lo: float, hi: float) -> str:
    """A signed relative error range in percent ('-8.86 to -1.93'), or 'exact' within EXACT_REL."""
    from study.experiments.design_study import EXACT_REL, side
    if side(lo, hi) == "exact":
        return f"exact (within {100 * EXACT_REL:g})"
    return f"{100 * lo:+.2f} to {100 * hi:+.2f}"


def model_colour(model: str) -> str:
    return MODEL_STYLES.get(model, ("grey", "x"))[0]


def model_marker(model: str) -> str:
    return MODEL_STYLES.get(model, ("grey", "x"))[1]


def _points(frame: pd.DataFrame, rated: float) -> list[tuple[str, str, pd.DataFrame]]:
    """(group, tick label, rows) in x order for one robot: each varied mass at its factors with the
    nominal robot at 1x, and the payload from 0 (nominal) up."""
    nominal = frame[frame["varied"] == "nominal"]
    out = []
    for group in GROUPS:
        rows = frame[frame["varied"] == group]
        if rows.empty:
            continue  # a mass the robot does not have (the RL5-1450's rods)
        key = "payload" if group == "payload" else "factor"
        values = sorted({*rows[key], 0.0 if group == "payload" else 1.0})
        for v in values:
            at = nominal if v == (0.0 if group == "payload" else 1.0) else rows[rows[key] == v]
            tick = f"{v / rated:g}" if group == "payload" else f"×{v:g}"
            out.append((group, tick, at))
    return out


def make(results: Path, out: Path) -> dict:
    from study.experiments.design_study import DesignData, display, error_ranges
    data = DesignData.load(results)
    sens = data.sensitivity
    robots = list(dict.fromkeys(sens["robot"]))
    models = [m for m in dict.fromkeys(sens["model"]) if m != "reference"]
    rated = data.manifest["rated_payload"]
    fig, axes = plt.subplots(len(robots), 2, figsize=(12, 3.4 * len(robots) + 0.8), squeeze=False,
                             sharey="row", layout="constrained")
    width = 0.6 / max(1, len(models))  # models side by side within a tick
    for r, robot in enumerate(robots):
        points = _points(sens[sens["robot"] == robot], rated.get(robot, 1.0))
        for c, (key, title) in enumerate(METRICS):
            ax = axes[r, c]
            ax.axhline(0.0, color="black", lw=0.8)
            for k, model in enumerate(models):
                offset = (k - 0.5 * (len(models) - 1)) * width
                for group in GROUPS:
                    idx = [i for i, p in enumerate(points) if p[0] == group]
                    if not idx:
                        continue
                    values = [100.0 * points[i][2].loc[points[i][2]["model"] == model, key].to_numpy() for i in idx]
                    lo = np.array([v.min() for v in values])
                    hi = np.array([v.max() for v in values])
                    mid = 0.5 * (lo + hi)
                    x = np.array(idx) + offset
                    # the series (a line carrying its label) and its chain range as bars in its colour
                    ax.plot(x, mid, color=model_colour(model), marker=model_marker(model), ms=3.5, lw=1,
                            label=display(model) if group == points[0][0] else None)
                    ax.errorbar(x, mid, yerr=[mid - lo, hi - mid], fmt="none", ecolor=model_colour(model),
                                elinewidth=1, capsize=1.5)
            ax.set_xticks(range(len(points)), [p[1] for p in points], fontsize=7)
            for i, (group, _, _) in enumerate(points):
                if i and points[i - 1][0] != group:
                    ax.axvline(i - 0.5, color="0.6", lw=0.6)
            for group in dict.fromkeys(p[0] for p in points):
                idx = [i for i, p in enumerate(points) if p[0] == group]
                name = GROUPS[group] + (" (of rated)" if group == "payload" else "")
                ax.text(np.mean(idx), -0.16, name, transform=ax.get_xaxis_transform(), ha="center", va="top",
                        fontsize=7)
            ax.set_xlim(-0.5, len(points) - 0.5)
            ax.set_title(f"{robot}: error of the {title} over the cycle", fontsize=9)
            ax.text(0.01, 0.97, "over-estimate: conservative", transform=ax.transAxes, va="top", fontsize=7,
                    color="darkgreen")
            ax.text(0.01, 0.03, "under-estimate: not conservative", transform=ax.transAxes, va="bottom",
                    fontsize=7, color="darkred")
        axes[r, 0].set_ylabel("signed error (% of the reference)")
        for ax in axes[r]:  # the sides shaded once the row's shared y range is known
            bottom, top = ax.get_ylim()
            bottom, top = min(bottom, -0.2 * abs(top)), max(top, 0.2 * abs(bottom))
            ax.axhspan(0.0, top, color="tab:green", alpha=0.07, lw=0)
            ax.axhspan(bottom, 0.0, color="tab:red", alpha=0.07, lw=0)
            ax.set_ylim(bottom, top)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(models), fontsize=7,
               title="model (bar: range over the three chains)", title_fontsize=7)
    fig.suptitle("Torque errors of each model over the mass sweep")
    ranges = error_ranges(sens)
    table = pd.DataFrame({
        "robot": ranges["robot"], "model": [display(m) for m in ranges["model"]],
        "peak error (%)": [percent_range(a, b) for a, b in zip(ranges["peak_tau_error_min"], ranges["peak_tau_error_max"])],
        "RMS error (%)": [percent_range(a, b) for a, b in zip(ranges["rms_tau_error_min"], ranges["rms_tau_error_max"])],
        "peak side": ranges["peak_side"], "RMS side": ranges["rms_side"],
        "tracking max (mm)": [f"{1e3 * a:.3f} to {1e3 * b:.3f}" if np.isfinite(a) else "not run" for a, b in
                              zip(ranges["max_tracking_error_min"], ranges["max_tracking_error_max"])]})
    n_variants = sens.groupby("robot")[["varied", "value"]].apply(lambda f: len(f.drop_duplicates())).to_dict()
    return {"paths": save(fig, out, "fig15_mass_sensitivity"), "ranges": ranges.to_dict("records"),
            "variants": n_variants, "table": table}


def caption(data: dict) -> str:
    from study.experiments.design_study import display
    ranges = [{**r, "model": display(r["model"])} for r in data["ranges"]]
    under = sorted({r["model"] for r in ranges if r["peak_side"] == "under"})
    over = sorted({r["model"] for r in ranges if r["peak_side"] == "over"})
    worst = max(ranges, key=lambda r: max(abs(r["peak_tau_error_min"]), abs(r["peak_tau_error_max"])))
    text = ("**Figure 15.** Signed peak and RMS torque errors over the cycle as each mass is halved or doubled "
            "and the payload raised to its rated value; bars span the chains. ")
    if under:
        text += f"Always under (not conservative): {', '.join(under)}. "
    if over:
        text += f"Always over: {', '.join(over)}. "
    extreme = max(abs(worst["peak_tau_error_min"]), abs(worst["peak_tau_error_max"]))
    return text + f"Largest peak error {100 * extreme:.1f} % ({worst['model']}, {worst['robot']})."


def table(data: dict) -> list[dict]:
    """The table rendered under the figure (one dict a row)."""
    return data["table"].to_dict("records")
