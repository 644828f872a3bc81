"""The robot library: the robot files in ``models/``, named by their file stem, and their workspaces.

``--robot NAME`` accepts a name from ``models/`` (``d3s800``, ``rl5_1450``, ...) or the path of a robot file;
``resolve`` turns either into a path and ``load`` into a validated ``Robot``. ``describe_robots`` is the
table of ``delta-study robots``: each robot's home and the extent of its reachable workspace on a grid.

Reachable (``reachable_mask``, the rule of ``study.delta.kinematics.reachability``, which every command's
refusal uses too): below the base plane (z < 0, where the inverse kinematics' elbow-out branch is
the working one), every chain closes its loop (discriminant > 0), no chain is at an inverse singularity
(|d . db/dtheta| >= ``SINGULAR_TOLERANCE`` L Lf: the criteria of ``study.delta.kinematics.check_reachable``,
evaluated on many points at once), and the platform is in the working assembly mode: det[d_1 d_2 d_3] of the
three forearm vectors has the sign it has at home. That determinant vanishes exactly where P crosses the plane
of the three sphere centres k_i = b_i - r cos(delta) e_r,i (the direct singularity: the forearms coplanar), and
its sign tells the lower intersection of the spheres (the one ``forward_kinematics`` returns) from the upper.
No joint limits are modelled: this is the kinematic workspace, larger than any real robot's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.errors import ParameterError
from study.delta.kinematics import reachability
from study.delta.robot import Robot, load_robot
from study.paths import DEFAULT_ROBOT, MODELS

#: Grid points per unit of (L + Lf) for the workspace extent of ``describe_robots``: 40 gives a spacing of
#: 1/40 of the robot's reach (33 mm on the D3S-800) and ~4e5 points per robot, evaluated in ~0.2 s.
EXTENT_POINTS_PER_REACH = 40


def robot_names(models: Path = MODELS) -> list[str]:
    """Names of the robot files in ``models`` (file stems), the study's default robot first."""
    names = sorted(p.stem for p in Path(models).glob("*.toml") if p.is_file())
    default = DEFAULT_ROBOT.stem
    return ([default] if default in names else []) + [n for n in names if n != default]


def resolve(name_or_path: str | Path, models: Path = MODELS) -> Path:
    """The robot file of a name from ``models/`` or of a path.

    The one rule of the study (the command line's ``--robot`` and ``study.load_robot`` alike): a name of
    ``models`` (a file stem, no folder part, no ``.toml``) names that robot, even where a file of that name
    lies in the working folder, so that a name means the same robot wherever the study is run; anything
    else is a path, which must exist. Raises a one-line ParameterError naming the input and the known
    names otherwise.
    """
    text = str(name_or_path).strip()
    names = robot_names(models)
    if text in names:
        return Path(models) / f"{text}.toml"
    path = Path(text).expanduser()
    if text and path.exists():
        return path
    known = ", ".join(names) or "none"
    raise ParameterError(f"unknown robot {text!r}: neither a robot name ({known}) nor an existing file")


def load(name_or_path: str | Path | None = None, models: Path = MODELS) -> Robot:
    """The validated robot of a name or path (default: the study's robot)."""
    return load_robot(DEFAULT_ROBOT if name_or_path is None else resolve(name_or_path, models))


def load_robots(names_or_paths=None, models: Path = MODELS) -> dict[str, Robot]:
    """Robots by their ``[robot]`` name, each loaded by the one rule of ``resolve`` (default: the study's
    robot); two different robots of one name are refused in one line (their cases would share a key)."""
    robots: dict[str, Robot] = {}
    for text in names_or_paths or [None]:
        robot = load(text, models)
        if robot.name in robots and robots[robot.name] != robot:
            raise ParameterError(f"two robots are named {robot.name!r}; give each file its own [robot] name")
        robots[robot.name] = robot
    return robots


def reach(robot: Robot) -> float:
    """Largest horizontal distance of P from the axis any pose can have, an upper bound (m):
    the arm tip at most R + L from the axis, the lower-joint midpoint Lf further, P r cos(delta) back."""
    return robot.R + robot.L + robot.Lf + robot.r_eff


def reachable_mask(robot: Robot, P: np.ndarray) -> np.ndarray:
    """True where the platform centre can be at ``P`` (..., 3) (m): ``kinematics.reachability``, the rule
    every command's refusal uses. Shape (...)."""
    return reachability(robot, P)[0] == 0


def workspace_grid(robot: Robot, points_per_reach: int = EXTENT_POINTS_PER_REACH):
    """A regular grid over the box that holds every reachable point, and its reachable mask.

    The box is |x|, |y| <= ``reach(robot)``, -(L + Lf) <= z < 0 (P is at most L + Lf below the base plane);
    spacing (L + Lf) / ``points_per_reach``.

    Returns
    -------
    points : ndarray, shape (n, 3)
        Grid points (m).
    mask : ndarray of bool, shape (n,)
    spacing : float
        m.
    """
    spacing = (robot.L + robot.Lf) / points_per_reach
    half = reach(robot)
    xy = np.arange(-half, half + 0.5 * spacing, spacing)
    z = -np.arange(spacing, robot.L + robot.Lf + 0.5 * spacing, spacing)[::-1]
    X, Y, Z = np.meshgrid(xy, xy, z, indexing="ij")
    points = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    return points, reachable_mask(robot, points), spacing


def describe(robot: Robot, name: str = "", points_per_reach: int = EXTENT_POINTS_PER_REACH) -> dict:
    """One row of ``describe_robots``: the robot, its home and its reachable workspace extent."""
    points, mask, spacing = workspace_grid(robot, points_per_reach)
    inside = points[mask]
    row = {"name": name, "robot": robot.name, "home_x": robot.home[0], "home_y": robot.home[1],
           "home_z": robot.home[2], "R": robot.R, "r": robot.r, "L": robot.L, "Lf": robot.Lf, "Lr": robot.Lr,
           "alpha_deg": " ".join(f"{np.degrees(a):g}" for a in robot.alpha),
           "inertia": robot.inertia is not None, "grid_spacing": spacing, "reachable_points": int(mask.sum())}
    for k, axis in enumerate("xyz"):
        row[f"{axis}_min"] = float(inside[:, k].min()) if len(inside) else np.nan
        row[f"{axis}_max"] = float(inside[:, k].max()) if len(inside) else np.nan
    return row


def describe_robots(models: Path = MODELS, points_per_reach: int = EXTENT_POINTS_PER_REACH) -> pd.DataFrame:
    """Every robot of ``models``: name, home (m), workspace extent (reachable x/y/z ranges on a grid, m) and
    the number of reachable grid points (the grid spacing is a column: the counts of two robots compare
    volumes only in units of their own spacing cubed)."""
    return pd.DataFrame([describe(load(name, models), name, points_per_reach) for name in robot_names(models)])
