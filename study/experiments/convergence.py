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
from study.experiments.compare import Comparison, compare, reference_run
from study.experiments.design import (CONVERGENCE_CHOICES, CONVERGENCE_DTS as DTS, MUJOCO_TIMESTEP_VARIANT,
                                     MUJOCO_TIMESTEPS)
from study.experiments.metrics import METRIC_COLUMNS
from study.delta.robot import Robot
from study.pipelines import study_packages
from study.provenance import provenance
from study.experiments.cases import PipelineChoice
from study.paths import ConvergenceDir
from study.delta.trajectory import PathSpec



#: Columns of the convergence table.
CONVERGENCE_COLUMNS = ("choice", "pipeline", "variant", "dt", "chain", *METRIC_COLUMNS, "us_per_sample", "status",
                       "message")


def _rows(comparison: Comparison, choice: str, pipeline: str, dt: float) -> pd.DataFrame:
    """The comparison's per-chain rows under the table's identity columns (``variant`` empty on a failure)."""
    labels = {"choice": choice, "pipeline": pipeline, "dt": dt}
    if not comparison.failed:
        labels["variant"] = comparison.result.variant_label
    return comparison.metric_rows(labels).reindex(columns=list(CONVERGENCE_COLUMNS))


def convergence(robot: Robot, choices=CONVERGENCE_CHOICES, dts=DTS) -> pd.DataFrame:
    """Per choice, dt and chain: max |d theta|, max |d omega|, max residual on the paper's path."""
    frames = []
    for text in choices:
        choice = PipelineChoice.parse(text)
        for dt in dts:
            trajectory = PathSpec(dt=dt).trajectory(robot)
            comparison = compare(robot, trajectory, choice.name, dict(choice.overrides),
                                 reference=reference_run(robot, trajectory))
            frames.append(_rows(comparison, str(choice), choice.name, dt))
    return pd.concat(frames, ignore_index=True)


def mujoco_timestep_convergence(robot: Robot, timesteps=MUJOCO_TIMESTEPS) -> pd.DataFrame:
    """MuJoCo's native stepping on the paper's path (1 ms samples) as its own timestep shrinks, in the
    columns of ``convergence`` (``dt`` holds the MuJoCo timestep, ``Options.max_timestep``)."""
    from dataclasses import replace

    from study.pipelines.mujoco.pipeline import Options

    trajectory = PathSpec().trajectory(robot)
    reference = reference_run(robot, trajectory)
    frames = []
    for timestep in timesteps:
        comparison = compare(robot, trajectory, "mujoco", MUJOCO_TIMESTEP_VARIANT,
                             options=replace(Options(), max_timestep=timestep), reference=reference,
                             record=False)
        frames.append(_rows(comparison, "mujoco (timestep)", "mujoco", comparison.result.options["timestep"]))
    return pd.concat(frames, ignore_index=True)


def write_convergence(robot: Robot, out_dir: str | Path) -> Path:
    folder = ConvergenceDir(Path(out_dir))
    table = pd.concat([convergence(robot), mujoco_timestep_convergence(robot)], ignore_index=True)
    write_csv(table, folder.table)
    write_json({"kind": "dt-convergence", "choices": list(CONVERGENCE_CHOICES), "dts": list(DTS),
                "mujoco_timesteps": list(MUJOCO_TIMESTEPS),
                "path": "paper (plan 45, elevation 45 deg, 0.8 m/s, 0.25 s)", "robot": robot.to_dict(),
                "provenance": provenance(study_packages())}, folder.manifest)
    return folder.root
