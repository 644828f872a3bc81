"""Figure 9: the workspace of every mapped robot (``delta-study maps``): on the horizontal slice at the working
height and the vertical slice through chain 1's plane, the condition number of the velocity Jacobian and the
distance to the nearest singularity (inverse or direct), blank where the platform cannot go.

Reads ``results/maps/<robot>/workspace.csv`` and its manifest (``study.experiments.maps``), nothing else."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.colors import LogNorm

from study.report.figures.common import plt, save
from study.paths import ResultsDir
from study.delta.library import robot_names


def mapped_robots(results: Path) -> list[Path]:
    """Folders ``results/maps/<robot>`` holding a workspace table and a manifest, the library's order first."""
    root = ResultsDir(results).maps
    folders = [p for p in sorted(root.glob("*")) if (p / "workspace.csv").is_file() and (p / "manifest.json").is_file()]
    order = {name: k for k, name in enumerate(robot_names())}
    return sorted(folders, key=lambda p: (order.get(p.name, len(order)), p.name))


def grid(frame: pd.DataFrame, column: str):
    """The in-plane axes (u, v) (m) and ``column`` as an array (len(u), len(v)), NaN off the workspace."""
    u = np.sort(frame.drop_duplicates("i").set_index("i").u.sort_index().to_numpy())
    v = frame.drop_duplicates("j").set_index("j").v.sort_index().to_numpy()
    values = np.full((len(u), len(v)), np.nan)
    values[frame.i.to_numpy(), frame.j.to_numpy()] = frame[column].to_numpy()
    return u, v, values


def _panel(ax, u, v, values, norm, cmap, label, fig):
    mesh = ax.pcolormesh(1e3 * u, 1e3 * v, np.ma.masked_invalid(values).T, shading="nearest", norm=norm,
                         cmap=cmap, rasterized=True)
    fig.colorbar(mesh, ax=ax, label=label, shrink=0.85)
    ax.set_aspect("equal")
    ax.grid(False)


def _mark_chains(ax, alpha: list[float], extent: float) -> None:
    """Dashed lines from the axis along each chain's e_r (the chain planes seen from above)."""
    for k, a in enumerate(alpha):
        ax.plot([0, 1e3 * extent * math.cos(a)], [0, 1e3 * extent * math.sin(a)], color="k", lw=0.7, ls="--")
        ax.annotate(f"{k + 1}", (1e3 * extent * math.cos(a), 1e3 * extent * math.sin(a)), fontsize=7)


def nearest_singularity(frame: pd.DataFrame) -> pd.Series:
    """The smaller of the distances to the inverse and the direct singularity (deg), per row."""
    return frame[["inverse_deg", "direct_deg"]].min(axis=1, skipna=False)


def make(results: Path, out: Path) -> dict:
    folders = mapped_robots(results)
    if not folders:
        raise FileNotFoundError(f"no maps under {ResultsDir(results).maps}: run `delta-study maps` first")
    fig, axes = plt.subplots(len(folders), 4, figsize=(15, 3.6 * len(folders) + 0.5), squeeze=False,
                             layout="constrained")
    data = {"robots": {}}
    for row, folder in zip(axes, folders):
        manifest = json.loads((folder / "manifest.json").read_text())
        table = pd.read_csv(folder / "workspace.csv")
        table["nearest_deg"] = nearest_singularity(table)
        robot = manifest["robot"]
        z_w = manifest["working_height"]
        summary = {"label": robot["name"], "working_height": z_w, "home_z": None, "slices": {}}
        for k, slice_name in enumerate(("horizontal", "vertical")):
            frame = table[table.slice == slice_name]
            inside = frame[frame.reachable]
            for col, column, norm, cmap, label in (
                    (k, "cond", LogNorm(vmin=1.0, vmax=max(inside.cond.max(), 10.0)), "viridis_r",
                     "cond(dθ/dP)"),
                    (k + 2, "nearest_deg", LogNorm(vmin=max(inside.nearest_deg.min(), 1e-2), vmax=90.0), "magma",
                     "nearest singularity (°)")):
                u, v, values = grid(frame, column)
                _panel(row[col], u, v, values, norm, cmap, label, fig)
                ax = row[col]
                if slice_name == "horizontal":
                    _mark_chains(ax, robot["alpha"], 0.8 * max(abs(u).max(), abs(v).max()))
                    ax.set_xlabel("x (mm)")
                    ax.set_ylabel("y (mm)")
                    ax.set_title(f"{robot['name']}: z = {1e3 * z_w:.0f} mm", fontsize=9)
                else:
                    ax.axvline(0.0, color="k", lw=0.7, ls="--")  # the central axis
                    ax.plot([1e3 * robot["R"]], [0.0], "k^", ms=5)  # chain 1's arm joint
                    ax.set_xlabel("s along chain 1's e_r (mm)")
                    ax.set_ylabel("z (mm)")
                    ax.set_title(f"{robot['name']}: plane of chain 1", fontsize=9)
            best = inside.loc[inside.cond.idxmin()]
            summary["slices"][slice_name] = {
                "reachable_points": int(len(inside)), "grid_points": int(len(frame)),
                "cond_min": float(inside.cond.min()), "cond_median": float(inside.cond.median()),
                "cond_max": float(inside.cond.max()), "cond_min_at": [float(best.x), float(best.y), float(best.z)],
                "inverse_deg_min": float(inside.inverse_deg.min()), "direct_deg_min": float(inside.direct_deg.min()),
                "u_range": [float(inside.u.min()), float(inside.u.max())],
                "v_range": [float(inside.v.min()), float(inside.v.max())]}
        data["robots"][folder.name] = summary
    fig.suptitle("Workspace maps: condition number of the velocity Jacobian (left pair) and distance to the "
                 "nearest singularity (right pair); blank: unreachable; dashed: chain planes", fontsize=10)
    data["paths"] = save(fig, out, "fig9_workspace")
    return data


def caption(data: dict) -> str:
    return ("**Figure 9.** Where each robot works well: the condition number of dθ/dP (left pair; every entry in "
            "rad/m) and the angular distance to the nearest inverse or direct singularity (right pair), on the "
            "horizontal slice at the working height (best conditioning on the central axis) and in chain 1's "
            "plane; blank is unreachable.")


def table(data: dict) -> list[dict]:
    rows = []
    for robot in data["robots"].values():
        for name, s in robot["slices"].items():
            rows.append({"robot": robot["label"], "slice": name,
                         "reachable extent (mm)": f"{1e3 * s['u_range'][0]:.0f} to {1e3 * s['u_range'][1]:.0f}",
                         "cond min": f"{s['cond_min']:.3g}", "cond median": f"{s['cond_median']:.3g}",
                         "cond max": s["cond_max"], "nearest inverse (°)": f"{s['inverse_deg_min']:.2g}",
                         "nearest direct (°)": f"{s['direct_deg_min']:.2g}"})
    return rows
