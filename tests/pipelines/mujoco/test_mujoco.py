"""The MuJoCo pipeline: the committed MJCF, its loops, and agreement with the loop closure."""

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from study.pipelines.mujoco import mjcf
from study.pipelines.mujoco import arms, rig
from study.pipelines.mujoco import pipeline as md
from study.errors import ParameterError, SolverError, UnreachableError
from study.delta.kinematics import arm_rates, check_reachable, inverse_kinematics
from study.delta.robot import LENGTH_KEYS
from study.pipelines import describe_pipeline, run_pipeline
from study.delta.trajectory import PathSpec, Trajectory, direction, straight_line
from paper_values import OMEGA_0, OMEGA_0_ATOL
from reference_paths import cycloidal_line

NATIVE = {"method": "native", "rods": "true"}

#: Short paths in every direction family the study sweeps (plan, elevation in deg); 40 samples each.
SHORT_PATHS = [(0, -30), (30, 80), (45, 45), (150, 0), (270, 60)]


def reference(robot, trajectory):
    theta = inverse_kinematics(robot, trajectory.position)
    return theta, arm_rates(robot, trajectory.position, theta, trajectory.velocity)


def test_rig_loads_and_qpos0_is_the_assembled_home_pose():
    # The slide-driven rig (drive=platform); the arm-actuated robot is tested in test_mujoco_model.py.
    model = mujoco.MjModel.from_xml_path(str(mjcf.MUJOCO_MODELS / mjcf.RIG_FILE))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    # Connects given by body + anchor are satisfied at qpos0 by construction: roundoff only.
    assert data.nefc == 3 * model.neq == 36
    assert np.max(np.abs(data.efc_pos)) < 1e-12
    # Visual-only geoms: the floor touches nothing.
    assert data.ncon == 0


def test_sites_sit_on_the_paper_geometry_at_a_closed_pose(robot):
    # Independent of the pipeline read-out: after assembly at some P, the MJCF's joint sites must be
    # the points b_ij, c_ij of study.delta.robot for the loop-closure theta (1e-9 m: assembly to 1e-12 m).
    delta = rig.build(robot)
    P = robot.home + np.array([0.05, -0.08, 0.12])
    rig.assemble(delta, P, np.zeros(3), md.Options())
    mujoco.mj_kinematics(delta.model, delta.data)
    theta = inverse_kinematics(robot, P)
    b, c = robot.upper_joints(theta), robot.lower_joints(P)
    for i in range(3):
        for j in range(2):
            name = f"{i + 1}{j + 1}"
            assert np.allclose(delta.data.site(f"b{name}").xpos, b[i, j], atol=1e-9)
            assert np.allclose(delta.data.site(f"c{name}").xpos, c[i, j], atol=1e-9)


@pytest.mark.parametrize("rods", ["true", "false"])
def test_native_steps_without_warnings_and_loop_gaps_stay_small(robot, rods):
    trajectory = straight_line(robot, duration=0.05)
    result = run_pipeline("mujoco", robot, trajectory, {"rods": rods})
    assert result.status == "ok" and result.options["substeps"] == 1
    assert result.options["model"]["solref"] == [4e-3, 1.0]
    # The soft connects open by ~1e-8 m at the default step (README table); 1e-7 m leaves a margin
    # of 10 and still far below what would show in theta (1e-7 m / L ~ 3e-7 rad).
    assert np.max(result.residual) < 1e-7
    assert np.max(result.extra["platform_gap"]) <= np.max(result.residual)
    assert ("rod_gap" in result.extra) == (rods == "true")


@pytest.mark.parametrize("plan, elevation", SHORT_PATHS)
def test_native_agrees_with_loop_closure_on_short_paths(robot, plan, elevation):
    trajectory = straight_line(robot, plan=math.radians(plan), elevation=math.radians(elevation),
                               duration=0.04)
    theta, omega = reference(robot, trajectory)
    result = run_pipeline("mujoco", robot, trajectory)
    # The acceptance thresholds: |d theta| < 1e-5 rad, |d omega| < 1e-3 of the chain's peak.
    assert np.max(np.abs(result.theta - theta)) < 1e-5
    peak = np.max(np.abs(omega), axis=0)
    assert np.all(np.max(np.abs(result.omega - omega), axis=0) < 1e-3 * peak)


def test_paper_path_check_values(robot, paper_path):
    result = run_pipeline("mujoco", robot, paper_path)
    # Check values of the common brief, printed to 4 (theta, deg) and 6 (omega, rad/s) decimals: compare
    # to half a unit of the last digit. theta: the native error at 0.25 s (~2e-8 rad = 1e-6 deg) is far
    # below 5e-5 deg. omega at t = 0 comes from the assembled initial state (measured error 1e-15 rad/s),
    # so only the check values' own rounding (< 5e-7) remains.
    assert np.allclose(np.degrees(result.theta[-1]), [-37.3024, -19.1356, -12.3278], rtol=0, atol=5e-5)
    assert np.allclose(result.omega[0], OMEGA_0, rtol=0, atol=OMEGA_0_ATOL)
    assert np.max(np.abs(result.platform - paper_path.position)) < 1e-8


@pytest.mark.parametrize("rods, rank", [("true", 27), ("false", 15)])
def test_projected_is_exact_kinematics(robot, rods, rank):
    trajectory = straight_line(robot, plan=math.radians(150), elevation=math.radians(-30), duration=0.02)
    theta, omega = reference(robot, trajectory)
    result = run_pipeline("mujoco", robot, trajectory, {"method": "projected", "rods": rods})
    # Gauss-Newton to |efc_pos| < 1e-12 m: theta and omega to roundoff times the conditioning.
    assert np.max(np.abs(result.theta - theta)) < 1e-9
    assert np.max(np.abs(result.omega - omega)) < 1e-9
    assert np.max(result.residual) < 1e-11
    # Dependent coordinates: 27 (rods) or 21 (no rods, 6 of them idle forearm spins, the null space).
    assert np.all(result.rank == rank) and np.all(np.isfinite(result.cond))
    assert "projected" in result.message


def test_describe_counts_come_from_the_model(robot):
    typical = describe_pipeline("mujoco", robot)
    assert typical["joints"] == {"hinge": 9, "ball": 6, "slide": 3}
    assert typical["constraints"] == {"connect": 12}
    assert (typical["nq"], typical["nv"], typical["dof"], typical["idle_dof"]) == (36, 30, 3, 0)
    # 3 arms, 6 forearms, 6 rods, the platform; the static base is the 17th body.
    assert (typical["bodies"], typical["moving_bodies"]) == (17, 16)
    # 3 rows fixing the platform orientation (already fixed by the slides) + 1 per rod (its length).
    assert typical["redundant"] == 9
    rodless = describe_pipeline("mujoco", robot, {"rods": "false"})
    assert (rodless["nv"], rodless["dof"], rodless["idle_dof"], rodless["redundant"]) == (24, 9, 6, 3)
    assert rodless["moving_bodies"] == 10


def test_timestep_convergence_error_falls_with_the_step(robot):
    """Through the pipeline face with options (study.experiments.convergence): the soft-constraint lag falls with the
    step; 4 x smaller steps must at least halve the worst rate error (first order or better)."""
    from study.experiments.convergence import mujoco_timestep_convergence
    table = mujoco_timestep_convergence(robot, timesteps=(1e-3, 2.5e-4))
    worst = table.groupby("dt").max_abs_omega_error.max()
    assert worst[2.5e-4] < 0.5 * worst[1e-3]


def test_a_mujoco_warning_is_a_solver_error(robot):
    # Regression: a run that goes unstable must fail loudly, not return MuJoCo's reset state. This path
    # leaves the workspace at t = 0.517 s (run() is called directly, past the reachability check).
    trajectory = straight_line(robot, duration=0.6)
    with pytest.raises(SolverError, match="MuJoCo warning"):
        md.run(robot, trajectory, {"method": "native", "rods": "true"})


# ---- accelerating paths: the feed-forward drive and MuJoCo's qacc ----

@pytest.mark.parametrize("plan, elevation, rods", [(117, 20, "true"), (270, 80, "true"), (0, -30, "false")])
def test_native_follows_a_rest_to_rest_line_and_its_qacc_is_the_arm_acceleration(robot, plan, elevation, rods):
    """The feed-forward drive on an accelerating path (before: m a(t_k) held over the sample, 0.5 mm off
    the path and 1.3e-3 rad in theta), and alpha = qacc against the closed form."""
    trajectory, theta, omega, alpha = cycloidal_line(robot, plan, elevation)
    result = md.run(robot, trajectory, {"method": "native", "rods": rods})
    assert result.status == "ok" and "qacc" in result.message
    # Platform: exact velocity at each sample, position O(h^3); the chains' reactions / 1e7 kg add ~1e-9 m
    # (measured 1e-8 to 3e-8 m): 1e-7 m leaves a margin.
    assert np.max(np.abs(result.platform - trajectory.position)) < 1e-7
    # The pipeline's promises (theta 1e-5 rad, omega 1e-3 of the chain's peak; measured 2e-7 rad, 3e-6),
    # and the stated figure for alpha, 1e-3 of the chain's peak |alpha| (measured 8e-5).
    assert np.max(np.abs(result.theta - theta)) < 1e-5
    assert np.all(np.max(np.abs(result.omega - omega), axis=0) < 1e-3 * np.max(np.abs(omega), axis=0))
    assert result.alpha.shape == (trajectory.n, 3)
    assert np.all(np.max(np.abs(result.alpha - alpha), axis=0) < 1e-3 * np.max(np.abs(alpha), axis=0))


def test_projected_alpha_is_the_exact_acceleration(robot):
    # projected's alpha solves efc_J qacc = -d(efc_J)/dt qvel (mj_jacDot), not a difference of its rates.
    trajectory, _, _, alpha = cycloidal_line(robot, 45, 45)
    result = md.run(robot, trajectory, {"method": "projected", "rods": "true"})
    assert "mj_jacDot" in result.message and result.status == "ok"
    # The reference differences the closed-form rates at 1e-6 s: truncation h^2 |alpha''| / 6 ~ 1e-9 and
    # roundoff 1e-16 |omega| / h ~ 1e-10 rad/s^2; MuJoCo's solve adds roundoff x cond (~1e-13 of the peak
    # ~50 rad/s^2). 1e-7 rad/s^2 is 2e-9 of the peak (the central differences it replaced were 4e-3 off).
    assert np.max(np.abs(result.alpha - alpha)) < 1e-7


def _projected_against_reference(robot, variant, **path):
    trajectory = PathSpec(**path).trajectory(robot)
    reference = run_pipeline("loop-closure", robot, trajectory)
    return run_pipeline("mujoco", robot, trajectory, variant), reference


def _rel(result, reference, quantity):
    ours, ref = getattr(result, quantity), getattr(reference, quantity)
    return float(np.max(np.max(np.abs(ours - ref), axis=0) / np.max(np.abs(ref), axis=0)))


@pytest.mark.parametrize("path", [dict(law="trapezoid", distance=0.1, duration=0.1),
                                  dict(law="cycloidal", distance=0.01, duration=0.05, dt=0.005)])
def test_projected_alpha_on_short_rest_to_rest_lines(robot, path):
    # Regression: the central-difference alpha said ok at 33 % (trapezoid: its acceleration jumps) and 6.5 %
    # (5 ms samples) of the peak |alpha|, against a promise of 1e-3.
    result, reference = _projected_against_reference(robot, {"method": "projected"}, **path)
    assert result.status == "ok"
    # exact kinematics: roundoff x cond (2.7 here), measured 1e-14 to 2e-14 of the peak
    assert _rel(result, reference, "alpha") < 1e-9


START_NEAR_FLAG = (0.20120685965904925, 0.2012068596590492, -0.5606933148605707)


def test_projected_stays_on_the_path_branch_far_from_home(robot):
    # Regression: Gauss-Newton from home straight to this start (cond 29.9) converged with chain 1 on its
    # other branch (theta -2.101 against -1.693 rad) and said ok; the continuation from home keeps the
    # branch, and MuJoCo's own pose is checked against the elbow-out rule at every sample.
    result, reference = _projected_against_reference(robot, {"method": "projected"}, law="cycloidal", plan=45,
                                                     elevation=45, distance=0.01, duration=0.05,
                                                     start=START_NEAR_FLAG)
    assert result.status == "ok"
    # exact kinematics at cond 30: roundoff x cond^2 ~ 1e-13 rad (measured 1.3e-12)
    assert np.max(np.abs(result.theta - reference.theta)) < 1e-10


def test_the_branch_check_flags_mujoco_pose_on_the_other_branch(robot, monkeypatch):
    # Without the continuation (assembly straight from home) the same path lands on the other branch:
    # the status must say so, from MuJoCo's own pose.
    monkeypatch.setattr(rig, "approach", lambda delta, position, options: None)
    result, _ = _projected_against_reference(robot, {"method": "projected"}, law="cycloidal", plan=45,
                                             elevation=45, distance=0.01, duration=0.05, start=START_NEAR_FLAG)
    assert result.status == "inaccurate" and "other arm branch" in result.message


FAR_START = (0.0, 0.8551320911846313, -0.845242784632898)


def test_arms_assemble_the_path_pose_far_from_home(robot):
    # Regression: the assembly from home put the platform at (0, -0.208, +0.579) instead of the path's
    # (0, 0.855, -0.845) and said ok with a torque error of 3.9 x the peak.
    result, reference = _projected_against_reference(robot, {"method": "projected", "drive": "arms"},
                                                     law="cycloidal", plan=90, elevation=0, distance=0.01,
                                                     duration=0.05, start=FAR_START)
    assert result.status == "ok"
    # MuJoCo's assembly to 1e-12 m at cond 15: platform within 1e-10 m, torques roundoff (measured 1e-11)
    assert np.max(np.abs(result.platform - reference.platform)) < 1e-10
    assert _rel(result, reference, "tau") < 1e-9


def test_the_pose_check_flags_an_arm_assembly_off_the_path(robot, monkeypatch):
    monkeypatch.setattr(arms, "approach_arms", lambda delta, theta, options: None)
    result, _ = _projected_against_reference(robot, {"method": "projected", "drive": "arms"}, law="cycloidal",
                                             plan=90, elevation=0, distance=0.01, duration=0.05, start=FAR_START)
    assert result.status == "inaccurate"
    assert "other arm branch" in result.message or "from the path's P" in result.message


def test_arms_assemble_where_gauss_newton_from_home_did_not_converge(robot):
    # Regression: "loop closure did not converge ... gap 0.198 m" on this reachable start (cond < 30).
    result, reference = _projected_against_reference(
        robot, {"method": "projected", "drive": "arms"}, law="cycloidal", plan=0, elevation=0, distance=0.01,
        duration=0.05, start=(0.36110226304275916, 0.4522721533702563, -0.977725721633434))
    assert result.status == "ok"
    assert np.max(np.abs(result.platform - reference.platform)) < 1e-10
    assert _rel(result, reference, "tau") < 1e-9


def test_arms_tracking_checks_its_alpha(robot):
    # Regression: the tracking simulation said ok at 5.2 x its alpha promise (1e-3 of the peak) on the
    # paper's line cut to 0.05 s (its peak |alpha| is small: the constant law); alpha now counts.
    result, reference = _projected_against_reference(robot, {"method": "native", "drive": "arms"}, duration=0.05)
    rel_alpha = _rel(result, reference, "alpha")
    assert rel_alpha > 1e-3  # the case is what the regression is about
    assert result.status == "inaccurate" and "acceleration" in result.message


# ---- honest status ----

def _boundary_distance(robot, u, start):
    """Largest s with start + s u reachable (bisection on check_reachable, to 1e-15 m)."""
    lo, hi = 0.0, 4.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        probe = Trajectory(np.zeros(1), (start + mid * u)[None], np.zeros((1, 3)), np.zeros((1, 3)))
        try:
            check_reachable(robot, probe)
            lo = mid
        except UnreachableError:
            hi = mid
    return lo


def _errors(result, theta, omega):
    """(max |d theta| rad, worst chain's max |d omega| / its peak |omega|) against the closed form."""
    relative = np.max(np.abs(result.omega - omega), axis=0) / np.max(np.abs(omega), axis=0)
    return np.max(np.abs(result.theta - theta)), np.max(relative)


def test_near_the_workspace_boundary_the_status_is_not_ok(robot, paper_path):
    """Regression: this path ends just inside the boundary (chain 3 at 1.6e3 rad/s in the closed
    form); MuJoCo said ok and was 93 % off."""
    trajectory = straight_line(robot, plan=math.radians(224.24), elevation=math.radians(41.1),
                               speed=1.933969846232269, duration=0.25)
    theta = inverse_kinematics(robot, trajectory.position)
    omega = arm_rates(robot, trajectory.position, theta, trajectory.velocity)
    result = md.run(robot, trajectory, NATIVE)
    d_theta, d_omega = _errors(result, theta, omega)
    assert d_omega > 0.5  # the failure is real (measured 0.93 of the peak rate on chain 3)
    assert result.status == "inaccurate"
    assert "\n" not in result.message and result.message.startswith("mujoco: predicted")
    # The paper's path keeps its ok (predicted rate error 5e-7 of the peak, measured 5e-7).
    assert run_pipeline("mujoco", robot, paper_path).status == "ok"


def test_a_near_singular_geometry_is_not_ok(robot):
    """Regression: Lf 1e-9 m longer than the horizontal gap at home puts home 3e-5 m below the
    base plane, the forearms horizontal, the arms at a singular pose (d2 moved inside the shorter
    forearm, as check_robot requires). Straight down is the one direction still reachable."""
    gap = robot.R + robot.L - robot.r_eff
    singular = dataclasses.replace(robot, Lf=gap + 1e-9, d2=0.95 * gap)
    trajectory = straight_line(singular, plan=0.0, elevation=-math.pi / 2, speed=0.5, duration=0.05)
    theta = inverse_kinematics(singular, trajectory.position)
    omega = arm_rates(singular, trajectory.position, theta, trajectory.velocity)
    result = run_pipeline("mujoco", singular, trajectory)
    assert _errors(result, theta, omega)[1] > 1e-3  # wrong indeed (measured 0.5 of the peak rate)
    assert result.status == "inaccurate" and "\n" not in result.message


def test_status_ok_keeps_its_promise_on_paths_ending_near_the_boundary(robot):
    """Property: straight lines from home in random directions ending 1e-7 to 1e-2 of the way
    short of the boundary: whenever the errors against the closed form exceed the promise (1e-5 rad,
    1e-3 of the chain's peak rate), the status is not ok; the paper-like paths of the other tests stay ok."""
    rng = np.random.default_rng(16)
    missed = []
    for _ in range(8):
        plan, elevation = rng.uniform(0.0, 2 * math.pi), math.radians(rng.uniform(-80.0, 80.0))
        u = direction(plan, elevation)
        reach = _boundary_distance(robot, u, robot.home) * (1.0 - 10 ** rng.uniform(-7.0, -2.0))
        trajectory = straight_line(robot, plan=plan, elevation=elevation, speed=reach / 0.1, duration=0.1)
        theta = inverse_kinematics(robot, trajectory.position)
        omega = arm_rates(robot, trajectory.position, theta, trajectory.velocity)
        result = md.run(robot, trajectory, NATIVE)
        d_theta, d_omega = _errors(result, theta, omega)
        if (d_theta > 1e-5 or d_omega > 1e-3) and result.status == "ok":
            missed.append((plan, elevation, d_theta, d_omega))
    assert not missed


# ---- MJCF validity ----

def test_generated_mjcf_compiles_for_random_valid_geometries(robot):
    """Regression: MuJoCo refused 7 of 20 such geometries ("inertia must satisfy A + B >= C": the thin
    platform disc sat on the bound and 4-digit rounding broke it). Every length of the default robot
    scaled by 0.6-1.6; geometries whose home is unreachable are refused by ``Robot`` and skipped."""
    rng = np.random.default_rng(20)
    compiled = 0
    for _ in range(40):
        lengths = {key: getattr(robot, key) * rng.uniform(0.6, 1.6) for key in LENGTH_KEYS}
        try:
            candidate = dataclasses.replace(robot, **lengths)
        except ParameterError:
            continue
        for rods in (True, False):
            for model in (rig.build(candidate, rods=rods).model,
                          arms.build_arms(candidate, rods=rods, feedforward=False).model):
                # Every moving body's principal inertias satisfy the triangle inequality strictly.
                A, B, C = np.sort(model.body_inertia[1:], axis=1).T
                assert np.all(A + B > C)
        compiled += 1
    # 18 of these 40 draws are valid robots; the generator before the fix had 4 of them refused.
    assert compiled == 18


def test_an_engine_refusal_is_a_one_line_solver_error(robot):
    settings = dataclasses.replace(mjcf.ModelSettings(), arm_mass=-1.0)
    with pytest.raises(SolverError, match="MuJoCo refused the generated MJCF") as info:
        rig.build(robot, options=md.Options(model=settings))
    assert "\n" not in str(info.value)


# ---- drive=arms: the robot with its masses, torques from MuJoCo's own dynamics ----

from study.pipelines.loop_closure import run as loop_closure_run  # noqa: E402

ARMS = {"method": "projected", "rods": "true", "drive": "arms"}


def _tau_errors(result, reference):
    """Per chain max |d tau| / peak |tau| of the reference."""
    return np.max(np.abs(result.tau - reference.tau), axis=0) / np.max(np.abs(reference.tau), axis=0)


@pytest.mark.parametrize("spec", [
    PathSpec(law="cycloidal", distance=0.2, duration=0.25, plan=200, elevation=-20, dt=2e-3),
    PathSpec(kind="cycle", law="cycloidal", plan=160, duration=0.5, dt=2e-3),
], ids=["line", "cycle"])
def test_inverse_dynamics_at_consistent_states_is_the_reference_torque(robot, spec):
    """MuJoCo's own M, bias and efc_J (mj_inverse with constraints off, reactions by least squares) against
    the closed form of study.delta.dynamics (virtual power, an independent derivation), on paths no other test
    uses. The stated figure is 1e-3 of the chain's peak; measured ~1e-11 (roundoff of the least squares;
    the forearms' 1e-12 kg m^2 axial inertia adds 1e-13), so 1e-9 still fails on any modelling error (a
    missing rod mass is 1e-3, a wrong arm inertia more)."""
    trajectory = spec.trajectory(robot)
    reference = loop_closure_run(robot, trajectory, {})
    result = md.run(robot, trajectory, ARMS)
    assert result.status == "ok" and "mj_inverse" in result.message
    assert np.all(_tau_errors(result, reference) < 1e-9)
    # The kinematic claim with the arms driven: MuJoCo's own assembly puts the free platform on the path
    # (Gauss-Newton to 1e-12 m) and the parallelograms keep it from turning (roundoff, measured 1e-13 rad).
    assert np.max(np.linalg.norm(result.platform - trajectory.position, axis=1)) < 1e-10
    assert np.max(result.extra["platform_rotation"]) < 1e-10


def test_inverse_dynamics_without_rods_is_the_reference_without_rods(robot):
    """Without rods the forearm spins are idle (a null space of efc_J): the minimum-norm accelerations and
    the least-squares reactions still give the torques of the mass model without the rods' mass."""
    from study.delta.dynamics import reference_torques
    trajectory = PathSpec(law="cycloidal", distance=0.15, duration=0.2, plan=300, elevation=10,
                          dt=4e-3).trajectory(robot)
    ref = loop_closure_run(robot, trajectory, {})
    without = reference_torques(robot, trajectory.position, trajectory.velocity, trajectory.acceleration,
                                ref.theta, ref.omega, ref.alpha, rods=False)
    result = md.run(robot, trajectory, dict(ARMS, rods="false"))
    error = np.max(np.abs(result.tau - without.tau), axis=0) / np.max(np.abs(without.tau), axis=0)
    assert np.all(error < 1e-9) and result.status == "ok"  # as above
    # and the rods' mass matters at that level (guards against comparing two rodless answers)
    assert np.max(np.abs(without.tau - ref.tau)) > 1e3 * np.max(np.abs(result.tau - without.tau))


def test_constraint_bias_is_the_derivative_of_the_constraint_velocity(robot):
    """d(efc_J)/dt qvel from mj_jacDot against a central difference of efc_J(q(s)) qvel along
    q(s) = q + s qvel (h = 1e-6 s: truncation h^2 ~ 1e-12, roundoff 1e-16 / h ~ 1e-10 of the values)."""
    delta = arms.build_arms(robot, feedforward=False)
    m, d = delta.model, delta.data
    rng = np.random.default_rng(12)
    state = arms.assemble_arms(delta, np.array([0.3, -0.2, 0.1]), rng.normal(size=3), np.zeros(3), md.Options())
    qpos, qvel = d.qpos.copy(), d.qvel.copy()
    bias = arms.constraint_bias(delta)
    h = 1e-6
    rates = []
    for sign in (1.0, -1.0):
        d.qpos[:] = qpos
        mujoco.mj_integratePos(m, d.qpos, qvel, sign * h)
        _, C_q = arms._arm_residual(delta)
        rates.append(C_q @ qvel)
    assert np.allclose(bias, (rates[0] - rates[1]) / (2 * h), rtol=0, atol=1e-7 * np.max(np.abs(bias)))
    assert state.rank == 30


def test_tracking_simulation_follows_the_line_and_its_torques(robot):
    """The forward simulation with the arms driven by torques: feed-forward from MuJoCo's inverse dynamics,
    a weak servo. On a rest-to-rest line at 1 ms the measured errors are theta 7.5e-6 rad, tau 2.3e-5 of the
    peak, platform 2.8e-6 m off the path and turned by 1.8e-6 rad (the soft connects' compliance); the
    bounds are 2-5 times those, and the stated 1e-3 for tau."""
    trajectory = PathSpec(law="cycloidal", distance=0.2, duration=0.25, plan=45, elevation=45).trajectory(robot)
    reference = loop_closure_run(robot, trajectory, {})
    result = md.run(robot, trajectory, dict(ARMS, method="native"))
    assert result.status == "ok" and "forward simulation" in result.message
    assert np.max(np.abs(result.theta - reference.theta)) < 1e-5
    assert np.all(_tau_errors(result, reference) < 1e-4)
    assert np.max(np.linalg.norm(result.platform - trajectory.position, axis=1)) < 1e-5
    assert 0.0 < np.max(result.extra["platform_rotation"]) < 1e-5
    assert np.max(np.abs(result.extra["tau_servo"])) < 1e-3 * np.max(np.abs(reference.tau))


def test_tracking_status_is_honest_on_the_fast_cycle(robot):
    """The cycle's 46 ms segments at 1 ms samples: the feed-forward, linear between samples, misses the
    torque's curvature and the simulation drifts (measured 2.9e-4 rad, second order in the sample
    interval: 8.8e-6 rad at 0.25 ms). The status must say so, and the error must really be there."""
    trajectory = PathSpec(kind="cycle", law="cycloidal", plan=45, duration=0.5).trajectory(robot)
    reference = loop_closure_run(robot, trajectory, {})
    result = md.run(robot, trajectory, dict(ARMS, method="native"))
    assert np.max(np.abs(result.theta - reference.theta)) > 1e-5
    assert result.status == "inaccurate" and "\n" not in result.message and "tracking" in result.message


def test_forearm_axial_inertia_changes_the_torques_in_proportion(robot):
    """The mass model has no forearm inertia about the forearm's own axis; MuJoCo needs one. Its effect on
    the torques is linear in it (kinetic energy of the forearm spins that the rods impose): ten times the
    inertia gives ten times the deviation from the closed form (to 1 %: the roundoff floor, ~4e-12 of the
    peak, is 1e-4 of the deviation at 1e-6 kg m^2), and the default keeps it far below the stated 1e-3."""
    trajectory = PathSpec(kind="cycle", law="cycloidal", plan=45, duration=0.5, dt=1e-2).trajectory(robot)
    reference = loop_closure_run(robot, trajectory, {})
    deviation = {}
    for axial in (1e-6, 1e-5):
        options = md.Options(model=dataclasses.replace(mjcf.ModelSettings(), forearm_axial_inertia=axial))
        deviation[axial] = np.max(_tau_errors(md.run(robot, trajectory, ARMS, options), reference))
    assert deviation[1e-5] == pytest.approx(10 * deviation[1e-6], rel=1e-2)
    assert deviation[1e-5] > 1e-7  # the effect is real ...
    assert deviation[1e-5] * mjcf.ModelSettings().forearm_axial_inertia / 1e-5 < 1e-9  # ... and negligible


def test_inverse_dynamics_with_a_payload(robot):
    """A 2 kg payload (``with_payload``) goes into the platform's point mass of the MJCF: the torques follow
    the closed form with the payload to the same 1e-9 of the peak, and differ from those without it."""
    from study.delta.robot import with_payload
    loaded = with_payload(robot, 2.0)
    trajectory = PathSpec(kind="cycle", law="cycloidal", plan=100, duration=0.5, dt=1e-2).trajectory(robot)
    reference = loop_closure_run(loaded, trajectory, {})
    result = md.run(loaded, trajectory, ARMS)
    assert np.all(_tau_errors(result, reference) < 1e-9)
    empty = loop_closure_run(robot, trajectory, {})
    assert np.max(np.abs(empty.tau - result.tau)) > 1.0  # N m: the payload is 3.3 times the platform


def test_arms_need_the_mass_model(robot):
    kinematic = dataclasses.replace(robot, inertia=None)
    trajectory = straight_line(robot, duration=0.01)
    with pytest.raises(ParameterError, match="inertia") as info:
        md.run(kinematic, trajectory, ARMS)
    assert "\n" not in str(info.value)
    with pytest.raises(ParameterError, match="inertia"):
        mjcf.robot_xml(kinematic, drive="arms")


def test_arm_model_compiles_for_the_mass_model_at_its_bounds(robot):
    """The validation allows zero masses and arm_inertia = arm_mass arm_com^2 (no inertia about the arm's
    centre of mass); MuJoCo needs positive masses and inertias (mjMINVAL) and the triangle inequality:
    the generator floors them (MIN_MASS, MIN_INERTIA) and the home keyframe still closes the loops."""
    inertia = dataclasses.replace(robot.inertia, arm_inertia=robot.inertia.arm_mass * robot.inertia.arm_com**2,
                                  forearm_mass=0.0, rod_mass=0.0, platform_mass=0.0)
    model = mujoco.MjModel.from_xml_string(mjcf.robot_xml(dataclasses.replace(robot, inertia=inertia),
                                                          drive="arms"))
    A, B, C = np.sort(model.body_inertia[1:], axis=1).T
    assert np.all(A + B >= C) and np.all(model.body_mass[1:] >= mjcf.MIN_MASS)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    assert np.max(np.abs(data.efc_pos)) < 1e-12
