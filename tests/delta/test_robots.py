"""The robot library: every robot file loads and runs, names resolve, the RL5-1450's derived
parameters reproduce the CIIRC data set, and the workspace extent agrees with forward kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from study.errors import ParameterError
from study.delta.kinematics import forward_kinematics, inverse_kinematics
from study.pipelines.loop_closure import run as loop_closure
from study.paths import MODELS
from study.pipelines import get_spec, run_pipeline
from study.delta.library import describe, describe_robots, load, reach, reachable_mask, resolve, robot_names
from study.delta.trajectory import straight_line

LIBRARY = ("d3s800", "rl5_1450", "desktop_mc3", "extreme")


def test_library_lists_every_robot_file_default_first():
    names = robot_names()
    assert names[0] == "d3s800"
    assert set(LIBRARY) <= set(names)
    assert sorted(names) == sorted(p.stem for p in MODELS.glob("*.toml"))


def test_resolve_names_paths_and_refuses_the_rest(tmp_path):
    assert resolve("rl5_1450") == MODELS / "rl5_1450.toml"
    own = tmp_path / "mine.toml"
    own.write_text((MODELS / "d3s800.toml").read_text())
    assert resolve(str(own)) == own
    with pytest.raises(ParameterError) as info:
        resolve("no_such_robot")
    text = str(info.value)
    assert "\n" not in text and "no_such_robot" in text and "rl5_1450" in text


def test_a_name_of_models_wins_over_a_file_of_that_name_here(tmp_path, monkeypatch):
    """One rule for the command line and the library: a name of models/ names that robot wherever the
    study is run; a stray file of that name in the working folder does not change it."""
    from study import load_robot

    monkeypatch.chdir(tmp_path)
    (tmp_path / "rl5_1450").write_text("not a robot file")
    assert resolve("rl5_1450") == MODELS / "rl5_1450.toml"
    assert load_robot("rl5_1450") == load("rl5_1450")
    assert load_robot("rl5_1450").name != load().name


@pytest.mark.parametrize("name", LIBRARY)
def test_every_robot_runs_loop_closure_and_simplified_from_home(name):
    robot = load(name)
    # home: every forearm exactly Lf long with all arms horizontal (the loop closure's own definition of home,
    # checked through the geometry: |b_ij - c_ij| = Lf for the six joints)
    b = robot.upper_joints(np.zeros(3))
    c = robot.lower_joints(robot.home)
    np.testing.assert_allclose(np.linalg.norm(b - c, axis=-1), robot.Lf, rtol=0, atol=1e-12)
    # a short path from home, 10 ms at 10 % of the robot's reach per second, in the paper's direction
    trajectory = straight_line(robot, speed=0.1 * (robot.L + robot.Lf), duration=0.01)
    reference = loop_closure(robot, trajectory, {})
    np.testing.assert_allclose(reference.theta[0], 0.0, atol=1e-12)
    simplified = run_pipeline("simplified", robot, trajectory)
    accuracy = get_spec("simplified").stated_accuracy(simplified.variant)
    assert simplified.status == "ok"
    # an independent model (66 absolute coordinates, Newton) against the closed form, at its stated accuracy
    assert np.max(np.abs(simplified.theta - reference.theta)) < accuracy.abs_theta
    assert np.max(np.abs(simplified.omega - reference.omega)) < accuracy.abs_omega


def test_rl5_parameters_reproduce_the_ciirc_kinematic_model():
    robot = load("rl5_1450")
    # the data set's model ends each parallelogram at r3 = 0.125 m from the platform centre (dr = r0 - r3)
    assert robot.r_eff == pytest.approx(0.125, abs=1e-12)
    assert (robot.R, robot.L, robot.Lf, robot.Lr) == (0.330, 0.420, 1.055, 0.135)
    np.testing.assert_allclose(np.degrees(robot.alpha), (0.0, 120.0, 240.0))


# Three samples of the data set's trajectory Trj1_RL5_1450_6kg_Ts_1ms.mat (rows 1000, 2500, 4000): joint
# angles q1..q5 (rad) and the tool centre point H (m), as published (testbedCIIRC/delta-robot-public).
CIIRC_SAMPLES = [
    ([-0.6294038995784155, -0.18485534559620148, 0.0950094402685806, 0.6197664173831867, -0.6937683776677465],
     [-0.2971866204182826, -0.11859134741938263, -1.1949833333333333]),
    ([0.14243207328302643, 0.1512087898853856, -0.45783056130316396, -2.3407599618405417, -1.4219808281236],
     [0.17568755687627263, 0.27598047479117566, -1.0337151990033995]),
    ([0.0036921774973509014, 0.43313192806961237, -0.2048889131735971, 0.25970499269675595, 1.3498376434924144],
     [0.15087642879580115, 0.2588557108726023, -0.9944853817874048]),
]
Q0 = math.radians(5.327998)  # the data set's arm-angle offset (elbow 39 mm off the CAD arm axis)
H4, R5 = 0.132, 0.135  # the data set's wrist: D to E straight down, then the swivel arm of length r5


@pytest.mark.parametrize("q, tcp", CIIRC_SAMPLES)
def test_rl5_forward_kinematics_matches_the_data_sets_trajectory(q, tcp):
    """An independent reference: the data set's own simulated trajectory. Our forward kinematics (with
    theta = -(q - q0): the data set's angle is positive up) puts the platform centre D; the tool point lies
    h4 + r5 cos(q5) below it (the wrist's vertical offset, which does not depend on q4). Agreement to 1e-9 m
    (the data set stores doubles; the residual is its own roundoff, measured 1e-14 m) shows R, L, Lf, the
    chain angles and r cos(delta) = 0.125 m are the data set's."""
    robot = load("rl5_1450")
    D = forward_kinematics(robot, -(np.asarray(q[:3]) - Q0))
    assert D[2] - H4 - R5 * math.cos(q[4]) == pytest.approx(tcp[2], abs=1e-9)


def test_rl5_masses_are_the_data_sets_reduced():
    """The [inertia] numbers recomputed from the data set's solids (RL5_6kg_Inertia_Mass.m)."""
    inertia = load("rl5_1450").inertia
    arm, pin = 3.696, 0.226
    com = np.array([0.2463, 0.027])
    elbow = np.array([0.41819, 0.039])  # CAD elbow, |.| = L
    along = com @ elbow / np.linalg.norm(elbow)
    moi_com = 0.208218 - 3.47 * 0.17224**2 - 0.226 * 0.42**2
    gearbox = 55**2 * 2.07e-4
    assert inertia.arm_mass == pytest.approx(arm + pin, abs=1e-12)
    assert inertia.arm_com == pytest.approx((arm * along + pin * 0.42) / (arm + pin), abs=1e-6)
    assert inertia.arm_inertia == pytest.approx(moi_com + arm * com @ com + pin * 0.42**2 + 1.56006e-05 + gearbox,
                                                abs=1e-6)
    assert (inertia.forearm_mass, inertia.platform_mass, inertia.rod_mass) == (0.525, 2.916, 0.0)


def test_extreme_robot_is_kinematics_only_and_unequally_spaced():
    robot = load("extreme")
    assert robot.inertia is None
    spacing = np.diff(np.degrees(np.append(robot.alpha, robot.alpha[0] + 2 * math.pi)))
    assert sorted(np.round(spacing, 9)) == [110.0, 120.0, 130.0]
    assert robot.r_eff > robot.R  # the platform's joints lie outside the base's


def test_reachable_points_round_trip_through_forward_kinematics():
    """reachable_mask says the platform can be at P in the working assembly mode; forward kinematics (the
    lower intersection of three spheres, another construction) must return P from the arm angles."""
    robot = load("d3s800")
    rng = np.random.default_rng(13)
    P = rng.uniform([-1.0, -1.0, -1.3], [1.0, 1.0, 0.0], size=(400, 3))
    mask = reachable_mask(robot, P)
    assert 20 < mask.sum() < 380
    theta = inverse_kinematics(robot, P)
    for point, th in zip(P[mask][:40], theta[mask][:40]):
        np.testing.assert_allclose(forward_kinematics(robot, th), point, atol=1e-9)
    # refused: above the base plane, and a point no chain can reach
    assert not reachable_mask(robot, np.array([0.0, 0.0, 0.01]))
    assert not reachable_mask(robot, np.array([0.0, 0.0, -(robot.L + robot.Lf) - 0.01]))


def test_describe_robots_extent_holds_home_and_stays_within_reach():
    table = describe_robots(points_per_reach=20)
    assert list(table.name[: len(LIBRARY)]) == ["d3s800", *sorted(LIBRARY[1:])]
    for name, row in table.set_index("name").iterrows():
        robot = load(name)
        assert row.reachable_points > 0
        # home is inside the extent, up to one grid spacing (the grid need not pass through it)
        for k, axis in enumerate("xyz"):
            assert row[f"{axis}_min"] - row.grid_spacing <= robot.home[k] <= row[f"{axis}_max"] + row.grid_spacing
        assert max(abs(row.x_min), abs(row.x_max), abs(row.y_min), abs(row.y_max)) <= reach(robot)
        assert -(robot.L + robot.Lf) <= row.z_min and row.z_max < 0.0
    row = describe(load("d3s800"), "d3s800", points_per_reach=20)
    assert row["home_z"] == pytest.approx(-0.845243, abs=1e-6)  # models/README.md
