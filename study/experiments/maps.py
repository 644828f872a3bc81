"""Workspace maps of a robot: what a designer looks at first, on two slices of the workspace.

Slices
------
- ``horizontal``: the plane z = z_w at the working height z_w, the height on the central axis (x = y = 0)
  where the condition number of the velocity Jacobian is smallest (searched on ``MapOptions.height_points``
  heights between the base plane and the lowest reachable point of the axis).
- ``vertical``: the plane through the z axis and chain 1's arm (spanned by e_r,1 and e_z); its in-plane
  coordinate is ``s`` along e_r,1 (m), so that x = s cos(alpha_1), y = s sin(alpha_1).

Each slice is gridded over the bounding box of its reachable points (found on a fine pre-pass), with one cell
of margin; ``reachable`` is ``study.delta.library.reachable_mask``.

Quantities per grid point (table ``workspace.csv``, one row per point; NaN where unreachable)
----------------------------------------------------------------------------------------------
- ``cond``: the 2-norm condition number of the velocity Jacobian J = dtheta/dP (rad/m), row i = d_i^T /
  (d_i . db_i/dtheta), from ``study.delta.kinematics.arm_rate_jacobian``. Every entry of J has the same unit, so
  its condition number is already dimensionless (any scaling of J by a constant, e.g. by L, leaves it
  unchanged); 1 is isotropic. ``sigma_min_L``, ``sigma_max_L``: the extreme singular values of L J
  (dimensionless: arm-tip speed L |omega| per platform speed, in the best and the worst direction).
- ``inverse_deg``: distance to the inverse (serial) singularity, the smallest over chains of the angle between
  the forearm vector d_i and the plane normal to the arm tip's motion db_i/dtheta (asin of
  |d_i . db_i/dtheta| / (|d_i| L)); 0 where a forearm lies in that plane (arm and forearm aligned in the arm's
  plane: the chain's boundary, where omega_i -> infinity). ``inverse_chain``: the chain that sets it.
- ``direct_deg``: distance to the direct (parallel) singularity: the smallest angle between one forearm
  direction n_i = d_i / |d_i| and the plane of the other two, asin(|det N| / max_i |n_j x n_k|); 0 where the
  three forearms are coplanar (the platform gains a motion the locked arms do not resist).
  ``det_forearms`` = det[n_1 n_2 n_3].

Deviation map (table ``deviation.csv``, a coarser grid of the same slices)
---------------------------------------------------------------------------
At every reachable point a very short straight path (``MapOptions.samples`` samples at ``dt``, direction plan
45 deg / elevation 45 deg as the paper's, speed ``speed_per_reach`` x (L + Lf) per second) is run through the
simplified pipeline's diagnostic variant ``flarm=azimuth,solver=lstsq`` and the loop closure; the map value
``rel_omega_error`` is the largest over chains of max_t |omega - omega_ref| / max_t |omega_ref| (the
``rel_max_omega_error`` metric), with the pipeline's ``status``. A path the loop closure refuses (it leaves the
workspace within its few samples) is recorded as status ``refused`` with NaN.
"""

from __future__ import annotations

import json
import math
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from study.errors import StudyError, UnreachableError
from study.experiments.compare import compare
from study.experiments.design import DEVIATION_PIPELINE, DEVIATION_VARIANT
from study.experiments.workers import worker_pool
from study.io import atomic_paths
from study.delta.kinematics import arm_rate_jacobian, inverse_kinematics
from study.delta.robot import Robot
from study.paths import MapsDir
from study.pipelines import study_packages
from study.provenance import provenance
from study.delta.library import reach, reachable_mask
from study.delta.trajectory import straight_line

SLICES = ("horizontal", "vertical")
#: |omega_ref| below this fraction of the path's largest |omega_ref| is a chain at rest: its relative error
#: is not defined (0/0), so it is left out of the maximum over chains.
REST_FRACTION = 1e-9


@dataclass(frozen=True)
class MapOptions:
    """Every setting of the maps (written into the manifest).

    Attributes
    ----------
    points : int
        Grid points per side of each slice for ``workspace.csv`` (61: ~3700 points per slice, < 1 s).
    deviation_points : int
        Grid points per side of each slice for ``deviation.csv``; each reachable point runs the simplified
        model once (~0.03 s with one BLAS thread, ~0.1-0.3 s on a loaded machine), so 21 (about 500 runs)
        keeps a robot's two maps under a minute (measured on this 2-core machine with two workers: 10-19 s
        per robot of the library).
    prepass_points : int
        Points per side of the pre-pass that finds the reachable bounding box of a slice.
    height_points : int
        Heights searched on the central axis for the working height.
    samples : int
        Samples of the short path at each point of the deviation map (>= 2).
    dt : float
        Sample interval of that path (s).
    speed_per_reach : float
        Its speed in units of (L + Lf) per second (0.6: the paper's 0.8 m/s on the D3S-800's 1.33 m).
    plan_deg, elevation_deg : float
        Its direction (the paper's: 45 deg, 45 deg).
    """

    points: int = 61
    deviation_points: int = 21
    prepass_points: int = 241
    height_points: int = 400
    samples: int = 3
    dt: float = 1e-3
    speed_per_reach: float = 0.6
    plan_deg: float = 45.0
    elevation_deg: float = 45.0

    def __post_init__(self) -> None:
        for name in ("points", "deviation_points", "prepass_points", "height_points"):
            if getattr(self, name) < 3:
                raise StudyError(f"map option {name} must be at least 3, got {getattr(self, name)}")
        if self.samples < 2:
            raise StudyError(f"map option samples must be at least 2, got {self.samples}")


def jacobian_measures(robot: Robot, P: np.ndarray) -> dict[str, np.ndarray]:
    """The per-point quantities of ``workspace.csv`` (see the module docstring) at points ``P`` (n, 3) (m).

    Unreachable points get NaN (no mask is applied here beyond what the formulas give: call it on reachable
    points, or mask afterwards)."""
    P = np.asarray(P, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta = inverse_kinematics(robot, P)
        J_theta, d = arm_rate_jacobian(robot, P, theta)  # (n, 3), (n, 3, 3)
        finite = np.all(np.isfinite(theta), axis=-1)
        J = np.where(finite[:, None, None], d / J_theta[..., None], 0.0)
        sigma = np.linalg.svd(J, compute_uv=False)  # (n, 3), descending
        cond = sigma[:, 0] / sigma[:, 2]
        length = np.linalg.norm(d, axis=-1)
        inverse = np.degrees(np.arcsin(np.clip(np.abs(J_theta) / (length * robot.L), 0.0, 1.0)))
        n = d / length[..., None]
        det = np.linalg.det(n)
        pair_cross = np.linalg.norm(np.cross(n[:, [1, 2, 0]], n[:, [2, 0, 1]]), axis=-1)  # |n_j x n_k|
        direct = np.degrees(np.arcsin(np.clip(np.abs(det) / pair_cross.max(axis=-1), 0.0, 1.0)))
    nan = ~finite
    out = {"cond": cond, "sigma_min_L": robot.L * sigma[:, 2], "sigma_max_L": robot.L * sigma[:, 0],
           "inverse_deg": inverse.min(axis=-1), "inverse_chain": (np.argmin(inverse, axis=-1) + 1).astype(float),
           "direct_deg": direct, "det_forearms": det}
    for key in out:
        out[key] = np.where(nan, np.nan, out[key])
    return out


def working_height(robot: Robot, options: MapOptions = MapOptions()) -> float:
    """z (m) on the central axis with the smallest condition number (module docstring)."""
    z = -np.linspace(0.0, robot.L + robot.Lf, options.height_points + 1)[1:]
    P = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    mask = reachable_mask(robot, P)
    if not mask.any():
        raise StudyError(f"robot {robot.name!r}: no reachable point on the central axis")
    cond = jacobian_measures(robot, P[mask])["cond"]
    return float(z[mask][np.nanargmin(cond)])


def _slice_points(robot: Robot, slice_name: str, u: np.ndarray, v: np.ndarray, z_w: float) -> np.ndarray:
    """3-D points of a slice for in-plane coordinates u, v (same shape): (x, y) at z_w, or (s, z)."""
    if slice_name == "horizontal":
        return np.stack([u, v, np.full_like(u, z_w)], axis=-1)
    e_r = robot.e_r[0]
    return np.stack([u * e_r[0], u * e_r[1], v], axis=-1)


def slice_grid(robot: Robot, slice_name: str, points: int, z_w: float, options: MapOptions = MapOptions()):
    """In-plane grid axes (u, v) of a slice over its reachable bounding box, plus one cell of margin.

    Returns
    -------
    u, v : ndarray, shape (points,)
        x and y (horizontal) or s and z (vertical) (m).
    """
    if slice_name not in SLICES:
        raise StudyError(f"unknown slice {slice_name!r}; known: {', '.join(SLICES)}")
    half = reach(robot)
    pre_u = np.linspace(-half, half, options.prepass_points)
    pre_v = pre_u if slice_name == "horizontal" else -np.linspace(0.0, robot.L + robot.Lf, options.prepass_points)[1:]
    U, V = np.meshgrid(pre_u, pre_v, indexing="ij")
    mask = reachable_mask(robot, _slice_points(robot, slice_name, U, V, z_w))
    if not mask.any():
        raise StudyError(f"robot {robot.name!r}: no reachable point on the {slice_name} slice")
    step_u, step_v = pre_u[1] - pre_u[0], abs(pre_v[1] - pre_v[0])
    u = np.linspace(U[mask].min() - step_u, U[mask].max() + step_u, points)
    top = V[mask].max() + step_v
    if slice_name == "vertical":  # the margin must not cross the base plane (z < 0 is the workspace)
        top = min(top, -1e-9)
    v = np.linspace(V[mask].min() - step_v, top, points)
    return u, v


def _grid_frame(robot: Robot, name: str, slice_name: str, u: np.ndarray, v: np.ndarray, z_w: float) -> pd.DataFrame:
    U, V = np.meshgrid(u, v, indexing="ij")
    P = _slice_points(robot, slice_name, U, V, z_w).reshape(-1, 3)
    frame = pd.DataFrame({"robot": name, "slice": slice_name, "i": np.repeat(np.arange(len(u)), len(v)),
                          "j": np.tile(np.arange(len(v)), len(u)), "u": U.ravel(), "v": V.ravel(),
                          "x": P[:, 0], "y": P[:, 1], "z": P[:, 2]})
    frame["reachable"] = reachable_mask(robot, P)
    return frame


def workspace_map(robot: Robot, name: str, options: MapOptions = MapOptions(), z_w: float | None = None) -> pd.DataFrame:
    """``workspace.csv``: both slices, one row per grid point (module docstring)."""
    z_w = working_height(robot, options) if z_w is None else z_w
    frames = []
    for slice_name in SLICES:
        u, v = slice_grid(robot, slice_name, options.points, z_w, options)
        frame = _grid_frame(robot, name, slice_name, u, v, z_w)
        P = frame[["x", "y", "z"]].to_numpy()
        measures = jacobian_measures(robot, P)
        inside = frame.reachable.to_numpy()
        for key, values in measures.items():
            frame[key] = np.where(inside, values, np.nan)
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def _deviation_at(robot: Robot, P0: np.ndarray, options: MapOptions) -> dict:
    """Compare the diagnostic variant with the loop closure on the short path from ``P0``."""
    speed = options.speed_per_reach * (robot.L + robot.Lf)
    trajectory = straight_line(robot, plan=math.radians(options.plan_deg),
                               elevation=math.radians(options.elevation_deg), speed=speed,
                               duration=(options.samples - 1) * options.dt, dt=options.dt, start=P0)
    comparison = compare(robot, trajectory, DEVIATION_PIPELINE, DEVIATION_VARIANT)
    if comparison.failed:
        if not isinstance(comparison.error, StudyError):  # an engine's or a bug's: not a map value
            raise comparison.error
        # the loop closure refuses the path (it leaves the workspace), or the solver stops
        status = "refused" if isinstance(comparison.error, UnreachableError) else "error"
        return {"status": status, "rel_omega_error": np.nan, "abs_theta_error": np.nan,
                "message": comparison.message[:200]}
    metrics = comparison.metrics
    peak = metrics.peak_omega.to_numpy()
    moving = peak > REST_FRACTION * max(peak.max(), np.finfo(float).tiny)
    rel = metrics.rel_max_omega_error.to_numpy()
    return {"status": comparison.status, "rel_omega_error": float(np.nanmax(np.where(moving, rel, np.nan))),
            "abs_theta_error": float(metrics.max_abs_theta_error.max()), "message": comparison.message[:200]}


def _deviation_chunk(robot: Robot, points: np.ndarray, options: MapOptions) -> list[dict]:
    """``_deviation_at`` on each of ``points`` (n, 3): one task of a worker process."""
    return [_deviation_at(robot, point, options) for point in points]


#: Points per task of the deviation workers: small enough to balance two workers, large enough that the
#: pickling of a task (a Robot and a few points) is negligible against its ~0.3 s of solving.
DEVIATION_CHUNK = 8
def deviation_map(robot: Robot, name: str, options: MapOptions = MapOptions(), z_w: float | None = None,
                  jobs: int = 1, pool=None) -> pd.DataFrame:
    """``deviation.csv``: both slices on the coarse grid, one row per grid point (module docstring).

    The runs go to ``pool`` (a ``study.experiments.workers.worker_pool``), or to a pool of ``jobs`` workers
    made for this map; the table does not depend on either.
    """
    if not isinstance(jobs, int) or jobs < 1:
        raise StudyError(f"jobs must be a positive integer, got {jobs!r}")
    z_w = working_height(robot, options) if z_w is None else z_w
    frames = []
    for slice_name in SLICES:
        u, v = slice_grid(robot, slice_name, options.deviation_points, z_w, options)
        frames.append(_grid_frame(robot, name, slice_name, u, v, z_w))
    frame = pd.concat(frames, ignore_index=True)
    inside = np.flatnonzero(frame.reachable.to_numpy())
    points = frame[["x", "y", "z"]].to_numpy()[inside]
    chunks = [points[k:k + DEVIATION_CHUNK] for k in range(0, len(points), DEVIATION_CHUNK)]
    with (nullcontext(pool) if pool is not None else worker_pool(jobs)) as workers:
        rows = [row for chunk in workers.map(_deviation_chunk, [robot] * len(chunks), chunks,
                                             [options] * len(chunks)) for row in chunk]
    table = pd.DataFrame({"status": "unreachable", "rel_omega_error": np.nan, "abs_theta_error": np.nan,
                          "message": ""}, index=frame.index)
    for k, row in zip(inside, rows):
        for key, value in row.items():
            table.at[k, key] = value
    return pd.concat([frame, table], axis=1)


@dataclass
class MapsRun:
    """What ``compute_maps`` wrote: the folder, the working height and the seconds each map took."""

    folder: MapsDir
    working_height: float
    seconds: dict = field(default_factory=dict)


def compute_maps(robot: Robot, name: str, out: Path, options: MapOptions = MapOptions(),
                 deviation: bool = True, jobs: int = 1, pool=None) -> MapsRun:
    """Compute and write the maps of robot ``name`` (``workspace.csv``, ``deviation.csv`` unless
    ``deviation`` is False, ``manifest.json``) in the folder ``out`` (the study's is
    ``study.paths.maps_dir(results, name)``), all files together or none. ``pool``: a ``worker_pool`` of
    ``jobs`` workers to run the deviation map in (default: one made for it)."""
    folder = MapsDir(Path(out))
    seconds = {}
    start = time.perf_counter()
    z_w = working_height(robot, options)
    workspace = workspace_map(robot, name, options, z_w)
    seconds["workspace"] = time.perf_counter() - start
    tables = {folder.workspace: workspace}
    if deviation:
        start = time.perf_counter()
        tables[folder.deviation] = deviation_map(robot, name, options, z_w, jobs, pool)
        seconds["deviation"] = time.perf_counter() - start
    manifest = {"robot_name": name, "robot": robot.to_dict(), "working_height": z_w,
                "slices": {"horizontal": f"z = {z_w:.6g} m", "vertical": "plane of e_z and chain 1's e_r, u = s"},
                "deviation_variant": DEVIATION_VARIANT, "options": asdict(options), "jobs": jobs, "seconds": seconds,
                "tables": [p.name for p in tables], "provenance": provenance(study_packages())}
    folder.root.mkdir(parents=True, exist_ok=True)
    targets = [*tables, folder.manifest]
    with atomic_paths(*targets) as temporaries:
        for (path, table), tmp in zip(tables.items(), temporaries):
            table.to_csv(tmp, index=False)
        Path(temporaries[-1]).write_text(json.dumps(manifest, indent=2, default=str) + "\n")
    return MapsRun(folder, z_w, seconds)
