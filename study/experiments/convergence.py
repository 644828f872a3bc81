"""Convergence with the sample interval dt on the paper's path: how a pipeline's error against the loop
closure moves as dt shrinks.

Two questions of the study (Figure 7): the drift of the paper's 'direct' approach (simplified,
``position=integrate``: explicit integration of the solved velocities, no position correction; its
position error should fall like dt), and the error of MuJoCo's native soft-constraint stepping against
its own timestep inside each 1 ms sample (see models/mujoco/README.md). Exudyn's convergence in the
trajectory dt is recorded beside them, its raw generalized-alpha velocities and the projected ones.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from study.io import write_csv, write_json
from study.experiments.metrics import chain_metrics
from study.delta.robot import Robot
from study.pipelines import REFERENCE, run_pipeline
from study.provenance import provenance
from study.experiments.cases import PipelineChoice
from study.paths import ConvergenceDir
from study.delta.trajectory import PathSpec

CONVERGENCE_CHOICES = ("simplified:position=integrate,solver=lu", "exudyn:velocity=raw", "exudyn")
DTS = (5e-3, 2e-3, 1e-3, 5e-4, 2.5e-4)  # s: trajectory sample interval (each divides the 0.25 s path)
MUJOCO_TIMESTEPS = (1e-3, 5e-4, 2.5e-4, 1.25e-4)  # s: MuJoCo step inside the 1 ms sample (divisors of it)


def convergence(robot: Robot, choices=CONVERGENCE_CHOICES, dts=DTS) -> pd.DataFrame:
    """Per choice, dt and chain: max |d theta|, max |d omega|, max residual on the paper's path."""
    frames = []
    for text in choices:
        choice = PipelineChoice.parse(text)
        for dt in dts:
            trajectory = PathSpec(dt=dt).trajectory(robot)
            reference = run_pipeline(REFERENCE, robot, trajectory)
            try:
                result = run_pipeline(choice.name, robot, trajectory, dict(choice.overrides))
            except Exception as exc:  # recorded, the table goes on
                frames.append(pd.DataFrame([{"choice": str(choice), "pipeline": choice.name, "dt": dt,
                                             "chain": c, "status": "failed",
                                             "message": str(exc).splitlines()[0]} for c in (1, 2, 3)]))
                continue
            frame = chain_metrics(result, reference)
            frame.insert(0, "dt", dt)
            frame.insert(0, "variant", result.variant_label)
            frame.insert(0, "pipeline", choice.name)
            frame.insert(0, "choice", str(choice))
            frame["us_per_sample"] = result.us_per_sample
            frame["status"] = result.status
            frame["message"] = result.message
            frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def mujoco_timestep_convergence(robot: Robot, timesteps=MUJOCO_TIMESTEPS) -> pd.DataFrame:
    """MuJoCo's native stepping on the paper's path (1 ms samples) as its own timestep shrinks, in the
    columns of ``convergence`` (``dt`` holds the MuJoCo timestep, ``Options.max_timestep``)."""
    from dataclasses import replace

    from study.pipelines.mujoco.pipeline import Options

    trajectory = PathSpec().trajectory(robot)
    reference = run_pipeline(REFERENCE, robot, trajectory)
    frames = []
    for timestep in timesteps:
        result = run_pipeline("mujoco", robot, trajectory, {"method": "native"},
                              options=replace(Options(), max_timestep=timestep))
        frame = chain_metrics(result, reference)
        frame.insert(0, "dt", result.options["timestep"])
        frame.insert(0, "variant", result.variant_label)
        frame.insert(0, "pipeline", "mujoco")
        frame.insert(0, "choice", "mujoco (timestep)")
        frame["us_per_sample"] = result.us_per_sample
        frame["status"] = result.status
        frame["message"] = result.message
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def write_convergence(robot: Robot, out_dir: str | Path) -> Path:
    folder = ConvergenceDir(Path(out_dir))
    table = pd.concat([convergence(robot), mujoco_timestep_convergence(robot)], ignore_index=True)
    write_csv(table, folder.table)
    write_json({"kind": "dt-convergence", "choices": list(CONVERGENCE_CHOICES), "dts": list(DTS),
                "mujoco_timesteps": list(MUJOCO_TIMESTEPS),
                "path": "paper (plan 45, elevation 45 deg, 0.8 m/s, 0.25 s)", "robot": robot.to_dict(),
                "provenance": provenance()}, folder.manifest)
    return folder.root
