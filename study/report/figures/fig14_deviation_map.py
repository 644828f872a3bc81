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
from study.report.figures.fig9_workspace import _mark_chains, _panel, grid, mapped_robots

FLOOR = 1e-16  # a relative error of exactly zero is drawn at this floor of the log scale


def make(results: Path, out: Path) -> dict:
    folders = [f for f in mapped_robots(results) if (f / "deviation.csv").is_file()]
    if not folders:
        raise FileNotFoundError(f"no deviation maps under {ResultsDir(results).maps}: run `delta-study maps` first")
    fig, axes = plt.subplots(len(folders), 2, figsize=(8.5, 3.4 * len(folders)), squeeze=False)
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
    fig.suptitle("Relative arm-rate error of simplified flarm=azimuth,solver=lstsq on a short path from each "
                 "point (blank: unreachable or refused)", fontsize=10)
    fig.tight_layout()
    data["paths"] = save(fig, out, "fig14_deviation_map")
    return data


def caption(data: dict) -> str:
    parts = []
    for robot in data["robots"].values():
        h, v = robot["slices"]["horizontal"], robot["slices"]["vertical"]
        worst = max((h, v), key=lambda s: -1.0 if s["rel_max"] is None else s["rel_max"])
        at = ", ".join(f"{1e3 * c:.0f}" for c in worst["worst_at"]) if worst["worst_at"] else "n/a"
        statuses = ", ".join(f"{k} {n}" for k, n in h["statuses"].items())
        parts.append(f"{robot['label']}: median {fmt(h['rel_median'])} on the horizontal slice, "
                     f"{fmt(v['rel_median'])} in chain 1's plane, worst {fmt(worst['rel_max'])} at ({at}) mm "
                     f"(horizontal statuses: {statuses})")
    samples = next(iter(data["robots"].values()))["samples"]
    smallest = [s["rel_min"] for r in data["robots"].values() for s in r["slices"].values() if s["rel_min"] is not None]
    return ("**Figure 14.** The simplified model's diagnostic variant flarm=azimuth,solver=lstsq (forearm "
            "headings held instead of their spins, minimum-norm least squares) run from every point of the "
            f"coarse grid on a {samples}-sample path in the paper's direction; colour: the largest over chains "
            "of max |Δω| / peak |ω| against the loop closure; the smallest value over every point run is "
            f"{fmt(min(smallest) if smallest else None)}. " + "; ".join(parts) + ".")
