"""The animation of the report: the robot through the pick-and-place cycle (GIF, matplotlib with Pillow),
drawn from the closed-form poses of the cycle the paper step recorded (``results/paper/cycle_samples.csv``)
for the robot of its manifest. Not a numbered figure: the report links it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter

from study.report.figures.common import plt
from study.io import atomic_path
from study.delta.robot import Robot
from study.paths import ResultsDir
from study.pipelines import REFERENCE
from study.report.tables import read_table

#: Frames per second of the GIF, and every how many samples a frame is drawn (1 ms samples: 20 ms a frame,
#: the cycle in real time at 50 fps).
FPS = 50
STRIDE = 20


def make(results: Path, out: Path) -> dict:
    paper = ResultsDir(results).paper
    samples = read_table(paper.cycle_samples, keep_default_na=False, na_values=[""])
    robot = Robot.from_dict(json.loads(paper.manifest.read_text())["robot"])
    ref = samples[samples.pipeline == REFERENCE].sort_values(["t", "chain"])
    theta = ref.theta.to_numpy().reshape(-1, 3)
    P = ref[["px", "py", "pz"]].to_numpy()[::3]
    t = ref.t.to_numpy()[::3]
    frames = list(range(0, len(t), STRIDE)) + [len(t) - 1]
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    lines = {"arm": [ax.plot([], [], [], lw=3, color="tab:blue")[0] for _ in range(3)],
             "forearm": [ax.plot([], [], [], lw=1, color="tab:red")[0] for _ in range(6)],
             "platform": ax.plot([], [], [], lw=1.5, color="black")[0]}
    ax.plot(P[:, 0], P[:, 1], P[:, 2], "k:", lw=0.8)
    base = robot.a[[0, 1, 2, 0]]
    ax.plot(base[:, 0], base[:, 1], base[:, 2], color="grey")
    span = robot.R + robot.L + 0.1
    ax.set_xlim(-span, span)
    ax.set_ylim(-span, span)
    ax.set_zlim(P[:, 2].min() - 0.1, 0.1)
    ax.set_box_aspect((1, 1, (0.2 - P[:, 2].min()) / (2 * span)))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    title = ax.set_title("")

    def draw(k):
        tips = robot.arm_tips(theta[k])
        upper, lower = robot.upper_joints(theta[k]), robot.lower_joints(P[k])
        for i, line in enumerate(lines["arm"]):
            line.set_data_3d(*zip(robot.a[i], tips[i]))
        for n, line in enumerate(lines["forearm"]):
            i, j = divmod(n, 2)
            line.set_data_3d(*zip(upper[i, j], lower[i, j]))
        ring = lower.reshape(-1, 3)[[0, 1, 2, 3, 4, 5, 0]]
        lines["platform"].set_data_3d(ring[:, 0], ring[:, 1], ring[:, 2])
        title.set_text(f"pick-and-place cycle, t = {t[k]:.3f} s")
        return []

    animation = FuncAnimation(fig, draw, frames=frames, blit=False)
    path = Path(out) / "cycle.gif"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        # Pillow picks the format from the file name: write beside the temporary under a .gif name
        gif = tmp.with_name(tmp.name + ".gif")
        try:
            animation.save(gif, writer=PillowWriter(fps=FPS))
            gif.replace(tmp)
        finally:
            gif.unlink(missing_ok=True)
    plt.close(fig)
    return {"paths": [str(path)], "frames": len(frames), "duration_s": float(t[-1] - t[0])}


def caption(data: dict) -> str:
    return (f"**Animation.** The robot through the pick-and-place cycle (`figures/cycle.gif`, {data['frames']} "
            f"frames over {data['duration_s']:.2f} s, closed-form poses).")


def table(data: dict) -> list[dict]:
    return []
