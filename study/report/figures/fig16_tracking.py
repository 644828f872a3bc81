"""Figure 16: computed-torque tracking of the pick-and-place cycle with each controller model, the
controller's masses right and off by +20 %, on both plants: max |P - P_d| and the error at the pick and
place points (``delta-study design``, results/design/tracking.csv)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.patches import Patch

from study.report.figures.common import plt, save
from study.report.figures.fig15_mass_sensitivity import model_colour

PANELS = (("max_position_error", "max |P − P_d| over the cycle"),
          ("pick_place_error", "|P − P_d| at the pick and place points"))
#: How a bar says its mass case and plant (the model is its colour).
HATCH = {"right": "", "off": "///"}
ALPHA = {"reference": 1.0, "pinocchio": 0.45}


def make(results: Path, out: Path) -> dict:
    from study.experiments.design_study import MASSES_OFF, MASSES_RIGHT, DesignData, display
    data = DesignData.load(results)
    track = data.tracking
    error = float(data.manifest["choices"]["mass_error"])
    off_label = f"masses {100 * error:+g} %"
    models = list(dict.fromkeys(track["model"]))
    plants = list(dict.fromkeys(track["plant"]))
    present = set(zip(track["plant"], track["masses"]))
    cases = [(plant, masses) for plant in plants for masses in (MASSES_RIGHT, MASSES_OFF) if (plant, masses) in present]
    width = 0.8 / len(cases)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), layout="constrained")
    for ax, (key, title) in zip(axes, PANELS):
        for i, model in enumerate(models):
            for j, (plant, masses) in enumerate(cases):
                row = track[(track["model"] == model) & (track["plant"] == plant) & (track["masses"] == masses)]
                if row.empty:
                    continue
                value = 1e3 * float(row[key].iloc[0])
                ax.bar(i + (j - 0.5 * (len(cases) - 1)) * width, value, width, color=model_colour(model),
                       alpha=ALPHA.get(plant, 0.7), hatch=HATCH[masses], edgecolor="black", lw=0.4)
        ax.set_yscale("log")
        low = 1e3 * float(track[key].min())
        ax.set_ylim(0.5 * low, None)  # every bar visibly above the axis on the log scale
        ax.set_xticks(range(len(models)), [display(m).replace(" ", "\n", 1) for m in models],
                      fontsize=7, rotation=25, ha="right", rotation_mode="anchor")
        for tick, model in zip(ax.get_xticklabels(), models):
            tick.set_color(model_colour(model))
        ax.set_ylabel("tracking error (mm)")
        ax.set_title(title, fontsize=9)
    handles = [Patch(facecolor="0.5", alpha=ALPHA.get(plant, 0.7), hatch=HATCH[masses], edgecolor="black",
                     label=f"{plant} plant, {'masses right' if masses == MASSES_RIGHT else off_label}")
               for plant, masses in cases]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=7,
               title="bar colour: the controller's model", title_fontsize=7)
    opts = data.manifest["choices"]["loop"]
    fig.suptitle(f"Computed-torque tracking of the {data.manifest['choices']['path']['duration']:g} s cycle "
                 f"({data.manifest['choices']['tracking_robot']}, {opts['bandwidth']:g} Hz at {opts['rate']:g} Hz)")
    # one row per model: the reference plant's figures, and how far the other plants are from them
    rows, spread = [], {}
    for model in models:
        ref = track[(track["model"] == model) & (track["plant"] == plants[0])].set_index("masses")
        row = {"model": display(model)}
        for masses, label in ((MASSES_RIGHT, "masses right"), (MASSES_OFF, off_label)):
            if masses in ref.index:
                row[f"max, {label} (mm)"] = 1e3 * float(ref.loc[masses, "max_position_error"])
                row[f"pick/place, {label} (mm)"] = 1e3 * float(ref.loc[masses, "pick_place_error"])
        others = track[(track["model"] == model) & (track["plant"] != plants[0])]
        diffs = [abs(o.max_position_error / ref.loc[o.masses, "max_position_error"] - 1.0)
                 for o in others.itertuples() if o.masses in ref.index]
        spread[model] = float(max(diffs)) if diffs else float("nan")
        row["status"] = ", ".join(sorted(set(track.loc[track["model"] == model, "status"])))
        rows.append(row)
    table = pd.DataFrame(rows)
    return {"paths": save(fig, out, "fig16_tracking"), "table": table, "plants": plants,
            "plant_spread": spread, "off_label": off_label}


def caption(data: dict) -> str:
    table = data["table"].set_index("model")
    off = f"max, {data['off_label']} (mm)"
    text = ("**Figure 16.** Computed-torque tracking of the cycle per controller model, masses right (plain) and "
            f"{data['off_label'].replace('masses ', 'every mass ')} in the controller (hatched)")
    spread = [v for v in data["plant_spread"].values() if np.isfinite(v)]
    if len(data["plants"]) > 1 and spread:
        text += f", {' and '.join(data['plants'])} plants (agreeing within {max(spread):.1e} relative)"
    parts = [f"{model} {table.loc[model, off]:.3g}" for model in table.index if off in table.columns]
    return text + (f". Max error (mm), masses off: {'; '.join(parts)}." if parts else ".")


def table(data: dict) -> list[dict]:
    """The table rendered under the figure (one dict a row)."""
    return data["table"].to_dict("records")
