"""Figure 14: where in the workspace the simplified model's diagnostic variant ``flarm=azimuth,solver=lstsq``
fails worst: its relative arm-rate error on a very short path started at each point of the two slices of
Figure 9 (coarser grid), for every mapped robot.

Reads ``results/maps/<robot>/deviation.csv`` and its manifest (``study.experiments.maps``), nothing else."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.colors import LogNorm

from study.report.figures.common import fmt, plt, save
from study.paths import ResultsDir
from study.pipelines import get_spec
from study.report.figures.fig9_workspace import _mark_chains, _panel, grid, mapped_robots

FLOOR = 1e-16  # a relative error of exactly zero is drawn at this floor of the log scale


def make(results: Path, out: Path) -> dict:
    folders = [f for f in mapped_robots(results) if (f / "deviation.csv").is_file()]
    if not folders:
        raise FileNotFoundError(f"no deviation maps under {ResultsDir(results).maps}: run `delta-study maps` first")
    fig, axes = plt.subplots(len(folders), 2, figsize=(8.5, 3.6 * len(folders) + 0.5), squeeze=False,
                             layout="constrained")
    data = {"robots": {}}
    for row, folder in zip(axes, folders):
        manifest = json.loads((folder / "manifest.json").read_text())
        robot = manifest["robot"]
        table = pd.read_csv(folder / "deviation.csv", keep_default_na=True)
        table["rel"] = np.maximum(table.rel_omega_error, FLOOR)
        ran = table[table.reachable & np.isfinite(table.rel_omega_error)]
        vmax = max(float(ran.rel.max()) if len(ran) else 1.0, 1e-3)
        summary = {"label": robot["name"], "variant": manifest["deviation_variant"],
                   "samples": manifest["options"]["samples"], "seconds": manifest["seconds"].get("deviation"),
                   "slices": {}}
        for ax, slice_name in zip(row, ("horizontal", "vertical")):
            frame = table[table.slice == slice_name]
            u, v, values = grid(frame, "rel")
            _panel(ax, u, v, values, LogNorm(vmin=max(float(ran.rel.min()), FLOOR) if len(ran) else 1e-3,
                                             vmax=vmax), "inferno", "max |Δω| / peak |ω|", fig)
            if slice_name == "horizontal":
                _mark_chains(ax, robot["alpha"], 0.8 * max(abs(u).max(), abs(v).max()))
                ax.set_xlabel("x (mm)")
                ax.set_ylabel("y (mm)")
                ax.set_title(f"{robot['name']}: z = {1e3 * manifest['working_height']:.0f} mm", fontsize=9)
            else:
                ax.axvline(0.0, color="k", lw=0.7, ls="--")
                ax.plot([1e3 * robot["R"]], [0.0], "k^", ms=5)
                ax.set_xlabel("s along chain 1's e_r (mm)")
                ax.set_ylabel("z (mm)")
                ax.set_title(f"{robot['name']}: plane of chain 1", fontsize=9)
            done = frame[frame.reachable & np.isfinite(frame.rel_omega_error)]
            worst = done.loc[done.rel_omega_error.idxmax()] if len(done) else None
            summary["slices"][slice_name] = {
                "points_run": int(frame.reachable.sum()),
                "statuses": {str(k): int(n) for k, n in frame[frame.reachable].status.value_counts().items()},
                "rel_min": float(done.rel_omega_error.min()) if len(done) else None,
                "rel_median": float(done.rel_omega_error.median()) if len(done) else None,
                "rel_max": float(done.rel_omega_error.max()) if len(done) else None,
                "worst_at": None if worst is None else [float(worst.x), float(worst.y), float(worst.z)]}
        data["robots"][folder.name] = summary
    label = get_spec("simplified").short_label(next(iter(data["robots"].values()))["variant"])
    data["label"] = label
    fig.suptitle(f"Relative arm-rate error of {label}\non a short path from each point (blank: unreachable or "
                 "refused)", fontsize=10)
    data["paths"] = save(fig, out, "fig14_deviation_map")
    return data


def caption(data: dict) -> str:
    smallest = [s["rel_min"] for r in data["robots"].values() for s in r["slices"].values() if s["rel_min"] is not None]
    label = data.get("label", "the diagnostic variant")
    text = (f"**Figure 14.** Where `{label}` (forearm headings held instead of their spins, least squares) "
            "fails worst: its largest relative arm-rate error on a short path in the paper's direction from "
            "every point of Figure 9's slices (coarser grid)")
    if smallest:
        text += f"; it is at least {fmt(min(smallest))} everywhere it ran"
    return text + "."


def table(data: dict) -> list[dict]:
    rows = []
    for robot in data["robots"].values():
        for name, s in robot["slices"].items():
            at = ", ".join(f"{1e3 * c:.0f}" for c in s["worst_at"]) if s["worst_at"] else "n/a"
            rows.append({"robot": robot["label"], "slice": name, "points run": s["points_run"],
                         "median": s["rel_median"], "max": s["rel_max"], "worst at (mm)": f"({at})",
                         "statuses": ", ".join(f"{k} {n}" for k, n in s["statuses"].items())})
    return rows
