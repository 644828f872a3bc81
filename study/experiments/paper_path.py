"""The paper's own path through every pipeline and variant, with what the figures need beyond metrics.

``delta-study paper`` writes to ``results/paper/``:

- ``samples.csv``: tidy per sample and chain (theta, omega, the loop-closure reference beside them);
- ``extras.csv``: per-sample series a pipeline reports in ``PipelineResult.extra`` (e.g. the simplified
  model's platform orientation-angle rates: the paper's Figure 5), one column per component;
- ``status.csv``: per choice, status and message (a refused or failed choice is a finding, kept);
- ``cycle_samples.csv``, ``cycle_extras.csv``, ``cycle_status.csv``: the same for the pick-and-place cycle (``CYCLE_PATH``);
- ``poses.csv``: joint positions of the robot at the start and end of the path (Figure 1);
- ``jacobian_sparsity.csv``: the structural nonzero pattern of the simplified model's Jacobian C_q
  (the paper's Figure 8);
- ``describe.json``: every pipeline's own counts (Table 1);
- ``manifest.json``: provenance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.delta import kinematics as lc
from study.io import write_csv, write_json
from study.delta.robot import Robot
from study.experiments.cases import PipelineChoice, variant_column
from study.paths import PaperDir
from study.experiments.compare import compare, reference_run
from study.pipelines import describe_pipeline, get_spec
from study.pipelines import study_packages
from study.provenance import provenance
from study.experiments.design import CYCLE_CHOICES, CYCLE_PATH, PAPER_PATH_CHOICES, SPARSITY_VARIANTS
from study.delta.trajectory import PathSpec, Trajectory


def robot_poses(robot: Robot, trajectory: Trajectory) -> pd.DataFrame:
    """Joint positions a_i, b_i, b_ij, c_ij and P at the first and last sample (closed form), tidy."""
    rows = []
    for label, k in (("start", 0), ("end", trajectory.n - 1)):
        P = trajectory.position[k]
        theta = lc.inverse_kinematics(robot, P)
        points = {"a": robot.a, "b": robot.arm_tips(theta)}
        for kind, xyz in points.items():
            for i in range(3):
                rows.append({"pose": label, "t": trajectory.t[k], "point": kind, "chain": i + 1, "j": 0,
                             "x": xyz[i, 0], "y": xyz[i, 1], "z": xyz[i, 2]})
        for kind, xyz in (("b_ij", robot.upper_joints(theta)), ("c_ij", robot.lower_joints(P))):
            for i in range(3):
                for j in range(2):
                    rows.append({"pose": label, "t": trajectory.t[k], "point": kind, "chain": i + 1, "j": j + 1,
                                 "x": xyz[i, j, 0], "y": xyz[i, j, 1], "z": xyz[i, j, 2]})
        rows.append({"pose": label, "t": trajectory.t[k], "point": "P", "chain": 0, "j": 0,
                     "x": P[0], "y": P[1], "z": P[2]})
    return pd.DataFrame(rows)


def _extras_frame(result) -> pd.DataFrame | None:
    if not result.extra:
        return None
    columns = {"t": result.t}
    for name, values in result.extra.items():
        values = np.asarray(values, dtype=float)
        if values.ndim == 1:
            columns[name] = values
        else:
            for c in range(values.shape[1]):
                columns[f"{name}_{c}"] = values[:, c]
    frame = pd.DataFrame(columns)
    for key, value in sorted(result.variant.items(), reverse=True):
        frame.insert(0, variant_column(key), value)
    frame.insert(0, "variant", result.variant_label)
    frame.insert(0, "pipeline", result.pipeline)
    frame.insert(0, "label", get_spec(result.pipeline).short_label(result.variant))
    return frame


def jacobian_sparsity_frame(described: dict) -> pd.DataFrame:
    """Nonzeros (row, col) of a model's C_q, from its ``describe`` (``jacobian_structure``: every entry the
    assembly writes)."""
    structure = described["jacobian_structure"]
    nonzeros = np.asarray(structure["nonzeros"], dtype=int).reshape(-1, 2)
    n_rows, n_cols = structure["shape"]
    return pd.DataFrame({"row": nonzeros[:, 0], "col": nonzeros[:, 1], "n_rows": n_rows, "n_cols": n_cols})


def path_samples(robot: Robot, trajectory: Trajectory, choices) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Every choice on one trajectory: tidy samples with the reference beside them, the extra series, and
    each choice's status (a refused or failed choice is kept as a finding)."""
    reference = reference_run(robot, trajectory)
    samples, extras, status = [], [], []
    for text in choices:
        choice = PipelineChoice.parse(text)
        comparison = compare(robot, trajectory, choice.name, dict(choice.overrides), reference=reference)
        if comparison.failed:  # a refused choice is kept as a finding
            status.append({"choice": str(choice), "pipeline": choice.name, "status": comparison.status,
                           "message": comparison.message})
            continue
        result = comparison.result
        frame = comparison.samples()
        for key, value in sorted(result.variant.items(), reverse=True):
            frame.insert(2, variant_column(key), value)
        frame.insert(0, "label", get_spec(result.pipeline).short_label(result.variant))
        samples.append(frame)
        extra = _extras_frame(result)
        if extra is not None:
            extras.append(extra)
        status.append({"choice": str(choice), "pipeline": choice.name, "variant": result.variant_label,
                       "status": result.status, "message": result.message,
                       "us_per_sample": result.us_per_sample})
    extras_frame = (pd.concat(extras, ignore_index=True) if extras
                    else pd.DataFrame(columns=["label", "pipeline", "variant", "t"]))
    return pd.concat(samples, ignore_index=True), extras_frame, pd.DataFrame(status)


def write_paper_data(robot: Robot, out_dir: str | Path, choices=PAPER_PATH_CHOICES,
                     cycle_choices=CYCLE_CHOICES) -> Path:
    folder = PaperDir(Path(out_dir))
    trajectory = PathSpec().trajectory(robot)
    samples, extras, status = path_samples(robot, trajectory, choices)
    described = {}
    for text in choices:
        choice = PipelineChoice.parse(text)
        try:
            described[str(choice)] = describe_pipeline(choice.name, robot, dict(choice.overrides))
        except Exception as exc:
            described[str(choice)] = {"error": str(exc).splitlines()[0]}
    write_csv(samples, folder.samples)
    write_csv(extras, folder.extras)
    write_csv(status, folder.status)
    if cycle_choices:
        cycle = CYCLE_PATH.trajectory(robot)
        cycle_samples, cycle_extras, cycle_status = path_samples(robot, cycle, cycle_choices)
        write_csv(cycle_samples, folder.cycle_samples)
        write_csv(cycle_extras, folder.cycle_extras)
        write_csv(cycle_status, folder.cycle_status)
    write_csv(robot_poses(robot, trajectory), folder.poses)
    frames = []
    for name, variant in SPARSITY_VARIANTS.items():
        try:
            frame = jacobian_sparsity_frame(describe_pipeline("simplified", robot, variant))
        except Exception:  # a model that cannot be built has no pattern to draw: Figure 4 says so
            continue
        frame.insert(0, "variant", name)
        frames.append(frame)
    if frames:
        write_csv(pd.concat(frames, ignore_index=True), folder.sparsity)
    for info in described.values():
        info.pop("jacobian_structure", None)  # in jacobian_sparsity.csv, not repeated in describe.json
    write_json(described, folder.describe)
    write_json({"kind": "paper-path", "path": trajectory.label, "robot": robot.to_dict(),
                "choices": list(choices), "cycle": {"path": CYCLE_PATH.trajectory(robot).label,
                                                    "choices": list(cycle_choices)},
                "provenance": provenance(study_packages())}, folder.manifest)
    return folder.root
