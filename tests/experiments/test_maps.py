"""Workspace maps: the Jacobian measures against finite differences and closed forms at home, the
working height, the tables and manifest the maps write, and the figures that read them."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from study.delta.kinematics import arm_rates, inverse_kinematics
from study.experiments.maps import DEVIATION_VARIANT, MapOptions, jacobian_measures, working_height
from study.paths import maps_dir
from study.pipelines import run_pipeline
from study.delta.library import load
from study.delta.trajectory import straight_line

#: A tiny map: 9 x 9 points per slice, 3 x 3 deviation points (5 runs or so), a coarse pre-pass.
TINY = MapOptions(points=9, deviation_points=3, prepass_points=61, height_points=60)


def fd_jacobian(robot, P, h=1e-6):
    """dtheta/dP by central differences of the closed-form inverse kinematics (rad/m): an independent
    route to the velocity Jacobian (truncation error ~h^2 |theta'''| ~ 1e-12, roundoff ~1e-16/h = 1e-10)."""
    J = np.empty((3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        J[:, k] = (inverse_kinematics(robot, P + e) - inverse_kinematics(robot, P - e)) / (2 * h)
    return J


@pytest.mark.parametrize("name", ["d3s800", "rl5_1450", "extreme"])
def test_condition_number_matches_finite_differences(name):
    robot = load(name)
    points = robot.home + np.array([[0.0, 0.0, 0.0], [0.12, -0.05, -0.1], [-0.2, 0.1, 0.05]])
    measures = jacobian_measures(robot, points)
    for k, P in enumerate(points):
        sigma = np.linalg.svd(fd_jacobian(robot, P), compute_uv=False)
        # rtol 1e-6: the finite-difference Jacobian is good to ~1e-10 rad/m on entries of order 1 rad/m
        assert measures["cond"][k] == pytest.approx(sigma[0] / sigma[2], rel=1e-6)
        assert measures["sigma_min_L"][k] == pytest.approx(robot.L * sigma[2], rel=1e-6)


def test_singularity_distances_at_home_in_closed_form():
    """At home every arm is horizontal, so its tip moves along -e_z and each forearm d_i = g e_r,i + h e_z
    (g = R + L - r cos(delta), h = |P_z|): the inverse distance is the forearm's elevation asin(h / Lf), and
    for chains 120 deg apart det[n_1 n_2 n_3] = (3 sqrt(3) / 2) (g / Lf)^2 (h / Lf)."""
    robot = load("d3s800")
    m = jacobian_measures(robot, robot.home[None, :])
    g, h = robot.R + robot.L - robot.r_eff, -robot.home[2]
    assert m["inverse_deg"][0] == pytest.approx(math.degrees(math.asin(h / robot.Lf)), abs=1e-10)
    assert abs(m["det_forearms"][0]) == pytest.approx(1.5 * math.sqrt(3) * (g / robot.Lf) ** 2 * h / robot.Lf,
                                                      rel=1e-12)
    # the direct distance: a forearm's angle from the plane of the other two, here by explicit vectors
    n = np.array([(g * np.cos(a), g * np.sin(a), h) for a in robot.alpha]) / robot.Lf
    normal = np.cross(n[1], n[2])
    assert m["direct_deg"][0] == pytest.approx(
        math.degrees(math.asin(abs(n[0] @ normal) / np.linalg.norm(normal))), abs=1e-9)


def test_working_height_is_a_minimum_of_the_condition_number_on_the_axis():
    robot = load("d3s800")
    z = working_height(robot, TINY)
    step = (robot.L + robot.Lf) / TINY.height_points
    conds = [np.linalg.cond(fd_jacobian(robot, np.array([0.0, 0.0, zz]))) for zz in (z - step, z, z + step)]
    assert conds[1] <= min(conds[0], conds[2]) * (1 + 1e-6)


@pytest.fixture(scope="module")
def tiny_maps(tiny_maps_results):
    """The D3S-800's maps on the TINY grid: the session's (tests/conftest.py), computed once."""
    results, run, options = tiny_maps_results
    assert options == TINY
    return results, run


def test_compute_maps_writes_tidy_tables_and_a_manifest(tiny_maps):
    tmp_path, run = tiny_maps
    robot = load("d3s800")
    folder = maps_dir(tmp_path, "d3s800")
    assert run.folder == folder
    workspace = pd.read_csv(folder.workspace)
    deviation = pd.read_csv(folder.deviation)
    manifest = json.loads(folder.manifest.read_text())
    # one row per grid point of each slice
    assert len(workspace) == 2 * TINY.points**2 and len(deviation) == 2 * TINY.deviation_points**2
    assert set(workspace.slice) == {"horizontal", "vertical"}
    assert workspace[~workspace.reachable].cond.isna().all()
    assert (workspace[workspace.reachable].cond >= 1.0).all()
    horizontal = workspace[workspace.slice == "horizontal"]
    np.testing.assert_allclose(horizontal.z, run.working_height)
    # the vertical slice lies in chain 1's plane: (x, y) along e_r,1
    vertical = workspace[workspace.slice == "vertical"]
    e_r = robot.e_r[0]
    np.testing.assert_allclose(vertical.x * e_r[1] - vertical.y * e_r[0], 0.0, atol=1e-12)
    assert manifest["provenance"]["packages"]["numpy"] and manifest["working_height"] == run.working_height
    # each deviation row is the run at its own point (the worker plumbing keeps rows and points together)
    ran = deviation[deviation.reachable]
    assert len(ran) > 0 and (deviation[~deviation.reachable].status == "unreachable").all()
    row = ran.iloc[len(ran) // 2]
    trajectory = straight_line(robot, plan=math.radians(TINY.plan_deg), elevation=math.radians(TINY.elevation_deg),
                               speed=TINY.speed_per_reach * (robot.L + robot.Lf),
                               duration=(TINY.samples - 1) * TINY.dt, dt=TINY.dt,
                               start=row[["x", "y", "z"]].to_numpy(dtype=float))
    result = run_pipeline("simplified", robot, trajectory, DEVIATION_VARIANT)
    theta = inverse_kinematics(robot, trajectory.position)
    omega = arm_rates(robot, trajectory.position, theta, trajectory.velocity)
    rel = np.max(np.abs(result.omega - omega), axis=0) / np.max(np.abs(omega), axis=0)
    assert row.status == result.status
    assert row.rel_omega_error == pytest.approx(rel.max(), rel=1e-9)


def test_figures_read_the_maps_and_quote_them(tiny_maps, written_report):
    # Figures 9 and 14 as the session's report drew them (tests/conftest.py: its small study holds a copy of
    # these maps), against the maps' own tables
    folder, made, _ = written_report
    fig9_workspace, data = made["fig9_workspace"]
    fig14_deviation_map, data10 = made["fig14_deviation_map"]
    results, _ = tiny_maps
    workspace = pd.read_csv(maps_dir(results, "d3s800").workspace)
    inside = workspace[(workspace.slice == "horizontal") & workspace.reachable]
    summary = data["robots"]["d3s800"]["slices"]["horizontal"]
    assert summary["cond_max"] == inside.cond.max() and summary["reachable_points"] == len(inside)
    assert f"{summary['cond_min']:.3g}" in str(fig9_workspace.table(data))
    deviation = pd.read_csv(maps_dir(results, "d3s800").deviation)
    worst = deviation[deviation.slice == "horizontal"].rel_omega_error.max()
    assert data10["robots"]["d3s800"]["slices"]["horizontal"]["rel_max"] == worst
    assert {"D3S-800"} == {row["robot"] for row in fig14_deviation_map.table(data10)}
    assert all((folder / "figures" / f"{n}.png").is_file() for n in ("fig9_workspace", "fig14_deviation_map"))
