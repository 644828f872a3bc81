"""Figure 1: the robot and the paper's path, a 3-D view of the Delta at the start and end of the path."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from study.report.figures.common import DECORATION, legend_outside, plt, save
from study.paths import ResultsDir
from study.report.tables import read_table


def make(results: Path, out: Path) -> dict:
    paper = ResultsDir(results).paper
    poses = pd.read_csv(paper.poses)
    samples = read_table(paper.samples)
    fig = plt.figure(figsize=(6.5, 6.0), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    # the robot in neutral shades (it is no pipeline-variant): the start dark, the end light
    for pose, style in (("start", dict(color="0.1")), ("end", dict(color="0.55"))):
        p = poses[poses.pose == pose]
        get = lambda kind, i, j=0: p[(p.point == kind) & (p.chain == i) & (p.j == j)][["x", "y", "z"]].to_numpy()[0]  # noqa: E731
        for i in (1, 2, 3):
            a, b = get("a", i), get("b", i)
            ax.plot(*zip(a, b), lw=3, **style)
            for j in (1, 2):
                bij, cij = get("b_ij", i, j), get("c_ij", i, j)
                ax.plot(*zip(bij, cij), lw=1, **style)
        c = p[p.point == "c_ij"][["x", "y", "z"]].to_numpy()
        ax.plot(*zip(*c[[0, 1, 2, 3, 4, 5, 0]]), lw=1.5, **style, label=f"{pose} (t = {p.t.iloc[0]:.2f} s)")
        base = p[p.point == "a"][["x", "y", "z"]].to_numpy()
        ax.plot(*zip(*base[[0, 1, 2, 0]]), color=DECORATION, lw=1)
    lc = samples[(samples.pipeline == "loop-closure") & (samples.chain == 1)]
    ax.plot(lc.px, lc.py, lc.pz, color="black", ls="--", lw=1.2, label="path of P (20 cm, plan 45°, elevation 45°)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    # Equal scale on the three axes, so the robot is not distorted.
    xyz = poses[["x", "y", "z"]].to_numpy()
    centre, half = (xyz.max(0) + xyz.min(0)) / 2, (xyz.max(0) - xyz.min(0)).max() / 2
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=18, azim=-60)
    legend_outside(fig, ncol=2)
    fig.suptitle("D3S-800 at the start and end of the paper's path")
    travel = float(((lc[["px", "py", "pz"]].iloc[-1] - lc[["px", "py", "pz"]].iloc[0]) ** 2).sum() ** 0.5)
    return {"paths": save(fig, out, "fig1_robot"), "travel_m": travel}


def caption(data: dict) -> str:
    return f"**Figure 1.** The D3S-800 at the start and end of the paper's path ({data['travel_m']:.3f} m)."


def table(data: dict) -> list[dict]:
    return []
