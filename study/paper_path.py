"""The paper's own path through every pipeline and variant, with what the figures need beyond metrics.

``delta-study paper`` writes to ``results/paper/``:

- ``samples.csv``: tidy per sample and chain (theta, omega, the loop-closure reference beside them);
- ``extras.csv``: per-sample series a pipeline reports in ``PipelineResult.extra`` (e.g. the simplified
  model's platform orientation-angle rates: the paper's Figure 5), one column per component;
- ``status.csv``: per choice, status and message (a refused or failed choice is a finding, kept);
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

from study import loop_closure as lc
from study.io import write_csv, write_json
from study.params import Robot
from study.pipelines import REFERENCE, describe_pipeline, run_pipeline
from study.provenance import provenance
from study.sweep import STUDY_CHOICES, PipelineChoice, short_label
from study.trajectory import Trajectory, straight_line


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
    frame.insert(0, "variant", result.variant_label)
    frame.insert(0, "pipeline", result.pipeline)
    frame.insert(0, "label", short_label(result.pipeline, result.variant_label))
    return frame


def jacobian_sparsity_frame(robot: Robot, variant: dict | None = None) -> pd.DataFrame:
    """Nonzeros (row, col) of the simplified model's C_q: its structural pattern (every entry the
    assembly writes, ``study.mbs.pipeline.jacobian_sparsity``)."""
    from study.mbs.pipeline import jacobian_sparsity
    from study.pipelines import resolve_variant
    pattern = np.asarray(jacobian_sparsity(robot, resolve_variant("simplified", variant)), dtype=bool)
    rows, cols = np.nonzero(pattern)
    return pd.DataFrame({"row": rows, "col": cols, "n_rows": pattern.shape[0], "n_cols": pattern.shape[1]})


#: On the paper's path only: the paper's own 3-1-3 platform angles solved as MATLAB's linsolve would
#: (unguarded LU), for its Figure 5. Not swept: where its first exact zero pivot falls (and the numbers
#: turn NaN) depends on rounding, so its metrics are not reproducible across machines.
PAPER_PATH_CHOICES = (*STUDY_CHOICES, "simplified:orientation=euler313,solver=linsolve")


def write_paper_data(robot: Robot, out_dir: str | Path, choices=PAPER_PATH_CHOICES) -> Path:
    out_dir = Path(out_dir)
    trajectory = straight_line(robot)
    reference = run_pipeline(REFERENCE, robot, trajectory)
    samples, extras, status, described = [], [], [], {}
    for text in choices:
        choice = PipelineChoice.parse(text)
        try:
            result = run_pipeline(choice.name, robot, trajectory, dict(choice.overrides))
        except Exception as exc:  # a refused choice is kept as a finding
            status.append({"choice": str(choice), "pipeline": choice.name, "status": "failed",
                           "message": str(exc).splitlines()[0]})
            continue
        frame = result.to_frame()
        frame["theta_ref"] = reference.theta.reshape(-1)
        frame["omega_ref"] = reference.omega.reshape(-1)
        frame.insert(0, "label", short_label(result.pipeline, result.variant_label))
        samples.append(frame)
        extra = _extras_frame(result)
        if extra is not None:
            extras.append(extra)
        status.append({"choice": str(choice), "pipeline": choice.name, "variant": result.variant_label,
                       "status": result.status, "message": result.message,
                       "us_per_sample": result.us_per_sample})
        try:
            described[str(choice)] = describe_pipeline(choice.name, robot, dict(choice.overrides))
        except Exception as exc:
            described[str(choice)] = {"error": str(exc).splitlines()[0]}
    write_csv(pd.concat(samples, ignore_index=True), out_dir / "samples.csv")
    write_csv(pd.concat(extras, ignore_index=True) if extras else pd.DataFrame(columns=["label", "pipeline", "variant", "t"]),
              out_dir / "extras.csv")
    write_csv(pd.DataFrame(status), out_dir / "status.csv")
    write_csv(robot_poses(robot, trajectory), out_dir / "poses.csv")
    sparsity = {}
    for name, variant in (("hybrid", None), ("euler313", {"orientation": "euler313"})):
        try:
            frame = jacobian_sparsity_frame(robot, variant)
        except Exception as exc:
            sparsity[name] = str(exc).splitlines()[0]
            continue
        frame.insert(0, "variant", name)
        sparsity[name] = frame
    frames = [f for f in sparsity.values() if isinstance(f, pd.DataFrame)]
    if frames:
        write_csv(pd.concat(frames, ignore_index=True), out_dir / "jacobian_sparsity.csv")
    write_json(described, out_dir / "describe.json")
    write_json({"kind": "paper-path", "path": trajectory.label, "robot": robot.to_dict(),
                "choices": list(choices), "provenance": provenance()}, out_dir / "manifest.json")
    return out_dir
