"""The Python API (``study.api``, re-exported by ``study``): each function against the loop closure and
against closed forms computed here from the robot's geometry."""

import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

import study
from study import compare, load_robot, path, pipeline_names, pipeline_spec, run, validate
from study.errors import ParameterError, StudyError, UnreachableError, VariantError
from study.paths import DEFAULT_ROBOT
from study.pipelines import REFERENCE
from study.delta.trajectory import PathSpec, Trajectory

SHORT = dict(duration=0.02)  # 21 samples at 1 ms: enough to exercise every step, cheap to run
TINY = dict(duration=0.005)  # 6 samples, for the least-squares variant (30 Newton steps of a 66 x 66 lstsq each)


def forearm_residuals(robot, result):
    """Independent closed forms of the loop closure, from the geometry alone: each forearm keeps its length
    (|b_ij - c_ij| = Lf, m) and its length's rate is zero, f . (db_i/dtheta_i omega_i - v) = 0 (m^2/s),
    with f = b_ij - c_ij, db/dtheta = L (-sin theta e_r - cos theta e_z) and v the platform velocity."""
    theta, omega, P = result.theta, result.omega, result.platform
    v = np.gradient(P, result.t, axis=0)  # exact for a straight line at constant speed (P linear in t)
    lengths, rates = [], []
    for k in range(len(result.t)):
        b = robot.upper_joints(theta[k])  # (3, 2, 3)
        c = robot.lower_joints(P[k])
        f = b - c
        db = robot.L * (-np.sin(theta[k])[:, None] * robot.e_r - np.cos(theta[k])[:, None] * np.array([0, 0, 1.0]))
        lengths.append(np.linalg.norm(f, axis=-1) - robot.Lf)
        rates.append(np.einsum("ijx,ix->ij", f, db * omega[k][:, None]) - f @ v[k])
    return np.abs(lengths).max(), np.abs(rates).max()


def test_import_study_is_cheap_and_listing_pipelines_imports_no_engine():
    # In a fresh interpreter: `import study` pulls in neither numpy nor pandas; pipeline_names() no engine.
    code = ("import sys, study; a = {m for m in ('numpy', 'pandas') if m in sys.modules}; names = study.pipeline_names(); "
            "b = {m for m in ('exudyn', 'mujoco') if m in sys.modules}; print(sorted(a), sorted(b), names)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.startswith("[] [] ['loop-closure', ") and "'mujoco'" in out and "'exudyn'" in out


def test_exports_are_the_api():
    import pkgutil

    from study import api
    # A submodule of the same name would shadow an export once imported (``study.pipelines`` shadowed a
    # function ``pipelines`` as soon as any module imported the registry): no export may share a name with one.
    submodules = {m.name for m in pkgutil.iter_modules(study.__path__)}
    assert not submodules & set(study.__all__)
    for name in ("load_robot", "path", "run", "compare", "validate", "control", "size", "pipeline_names",
                 "pipeline_spec"):
        assert getattr(study, name) is getattr(api, name)
        assert getattr(api, name).__doc__  # documented
    with pytest.raises(AttributeError):
        study.no_such_name


def test_load_robot_by_default_name_and_path(robot, tmp_path):
    copy = tmp_path / "my_delta.toml"
    shutil.copy(DEFAULT_ROBOT, copy)
    for loaded in (load_robot(), load_robot("d3s800"), load_robot(DEFAULT_ROBOT), load_robot(str(copy))):
        assert loaded.to_dict() == robot.to_dict()
    with pytest.raises(ParameterError, match="no_such_robot"):
        load_robot("no_such_robot")


def test_path_is_the_path_spec_and_refuses_unknown_fields(robot):
    assert path() == PathSpec()
    spec = path(plan=30.0, elevation=-10.0, speed=0.5, start=[0.0, 0.0, -0.9], **SHORT)
    assert spec.start == (0.0, 0.0, -0.9) and hash(spec) is not None
    traj = spec.trajectory(robot)
    # Closed form of a constant-speed line: P(t) = P0 + t v, v = speed (cos e cos p, cos e sin p, sin e).
    p, e = math.radians(30.0), math.radians(-10.0)
    v = 0.5 * np.array([math.cos(e) * math.cos(p), math.cos(e) * math.sin(p), math.sin(e)])
    assert np.abs(traj.position - (np.array([0, 0, -0.9]) + traj.t[:, None] * v)).max() < 1e-15
    with pytest.raises(ParameterError, match="'angle'"):
        path(angle=30.0)
    with pytest.raises(ParameterError, match="speed must be a number"):
        path(speed=True)
    with pytest.raises(ParameterError, match="start must be a point"):
        path(start=(0.0, -0.9))
    assert path(plan=30).plan == 30  # an int is a number


def test_loop_closure_run_meets_the_closed_forms(robot):
    ref = run("loop-closure", robot, path(plan=100.0, **SHORT))
    assert ref.status == "ok" and ref.theta.shape == ref.omega.shape == (21, 3)
    length, rate = forearm_residuals(robot, ref)
    # Closed-form IK and Jacobian in double precision on lengths of order 1 m: roundoff of a few 1e-16 m,
    # amplified by at most the chain's conditioning on this path; 1e-12 leaves room and still catches any
    # real error (a wrong sign or arm is of order 1e-1).
    assert length < 1e-12 and rate < 1e-12


def test_run_simplified_variants_and_compare_against_the_loop_closure(robot):
    line = path(plan=45.0, **SHORT)
    reference = run("loop-closure", robot, line)
    stated = run("simplified", robot, line)
    table = compare(stated, reference)
    assert list(table.chain) == [1, 2, 3]
    # A second implementation of the metric: max over samples of |omega - omega_ref| per chain.
    np.testing.assert_array_equal(table.max_abs_omega_error, np.abs(stated.omega - reference.omega).max(axis=0))
    accuracy = pipeline_spec("simplified").stated_accuracy(stated.variant)
    assert stated.status == "ok" and table.max_abs_omega_error.max() < accuracy.abs_omega
    # Variant overrides in the name and as keywords combine (keywords win on a shared key).
    heading = run("simplified:flarm=azimuth,solver=lu", robot, path(plan=45.0, **TINY), solver="lstsq")
    assert heading.variant["flarm"] == "azimuth" and heading.variant["solver"] == "lstsq"
    # This reading of FLARM deviates: far beyond the stated model's accuracy (the paper's Figures 6-7).
    assert compare(heading, run("loop-closure", robot, path(plan=45.0, **TINY))).rel_max_omega_error.max() > 1e-3


def test_run_accepts_a_trajectory_and_a_robot_file(robot):
    # A cycloidal rest-to-rest line built here: s(tau) = D (tau - sin(2 pi tau) / (2 pi)), tau = t / T.
    T, D, n = 0.1, 0.05, 101
    t = np.linspace(0.0, T, n)
    tau = t / T
    u = np.array([0.6, 0.0, 0.8])
    s = D * (tau - np.sin(2 * np.pi * tau) / (2 * np.pi))
    ds = D / T * (1 - np.cos(2 * np.pi * tau))
    dds = D / T**2 * 2 * np.pi * np.sin(2 * np.pi * tau)
    traj = Trajectory(t, robot.home + s[:, None] * u, ds[:, None] * u, dds[:, None] * u, {"kind": "test"})
    check = validate(str(DEFAULT_ROBOT), traj)
    assert check.result.status == "ok"
    assert check.max_abs_omega_error < pipeline_spec("simplified").stated_accuracy(check.result.variant).abs_omega
    # the reference itself at rest at both ends (ds = 0 there)
    assert np.abs(check.reference.omega[[0, -1]]).max() < 1e-12


@pytest.mark.parametrize("name", [n for n in pipeline_names() if n != REFERENCE])
def test_every_builtin_pipeline_runs_within_its_stated_accuracy(robot, name):
    line = path(plan=120.0, **TINY)
    result, reference = run(name, robot, line), run("loop-closure", robot, line)
    table = compare(result, reference)
    accuracy = pipeline_spec(name).stated_accuracy(result.variant)
    assert result.status == "ok" and accuracy is not None
    # what 'ok' promises (study.pipelines.spec.Accuracy), each bound the pipeline states
    bounds = {"abs_theta": table.max_abs_theta_error, "abs_omega": table.max_abs_omega_error,
              "rel_omega": table.rel_max_omega_error}
    stated = {key: getattr(accuracy, key) for key in bounds if getattr(accuracy, key) is not None}
    assert stated and all(bounds[key].max() < bound for key, bound in stated.items())
    assert result.to_frame().shape[0] == 3 * result.n  # the tidy frame: one row per sample and chain


def test_validate_is_run_and_compare(robot):
    line = path(plan=200.0, **TINY)
    check = validate(robot, line, "simplified", flarm="azimuth", solver="lstsq")
    direct = compare(run("simplified", robot, line, flarm="azimuth", solver="lstsq"),
                     run("loop-closure", robot, line))
    np.testing.assert_array_equal(check.metrics.max_abs_omega_error, direct.max_abs_omega_error)


def test_pipelines_and_their_specs():
    names = pipeline_names()
    assert names[0] == "loop-closure" and "simplified" in names
    spec = pipeline_spec("simplified")
    # the API hands out the registry's own spec (the one the sweep and the regression read)
    from study.pipelines.simplified.pipeline import SPEC, VARIANTS
    assert spec is SPEC and dict(spec.variants) == VARIANTS
    assert {"orientation", "flarm", "position", "solver"} <= set(spec.variants)


def test_errors_are_study_errors(robot):
    with pytest.raises(VariantError, match="no-such"):
        run("no-such", robot, path(**SHORT))
    with pytest.raises(VariantError, match="flarm"):
        run("simplified", robot, path(**SHORT), flarm="sideways")
    with pytest.raises(ParameterError, match="str"):
        run("loop-closure", robot, "plan=45")
    # 0.8 m/s for 2 s is 1.6 m: far outside the D3S-800's workspace.
    with pytest.raises(UnreachableError):
        run("loop-closure", robot, path(duration=2.0))
    a, b = run("loop-closure", robot, path(**SHORT)), run("loop-closure", robot, path(duration=0.03))
    with pytest.raises(ParameterError, match="same times"):
        compare(a, b)


def test_control_and_size_are_the_experiments(robot):
    # The API's control is the closed loop of study.experiments.control on the same inputs: with the exact
    # model on the reference plant along 0.1 s of the paper's line the loop tracks below 1e-6 m (the
    # exact-model loop's test), and a +20 % forearm mass in the
    # controller makes it measurably worse (more than 10x: the model error dominates the hold's error).
    # The paper's constant-speed line: its smooth torques leave the 1 kHz hold far below 1e-6 m (a cycloidal
    # 0.05 m in 0.1 s, 31 m/s^2, leaves 1.2e-5 m: the hold's own error there, not a bug).
    from study import control, path, size

    line = path(duration=0.1)
    exact = control(robot, line)
    wrong = control(robot, line, model_error={"forearm_mass": 0.2})
    error = lambda r: float(np.max(np.linalg.norm(r.P - r.P_d, axis=1)))  # noqa: E731
    assert exact.status == "ok" and error(exact) < 1e-6
    assert error(wrong) > 10 * error(exact)
    with pytest.raises(StudyError, match="model error key"):
        control(robot, line, model_error={"motor_mass": 0.2})
    # size: the reference's row has no error; the simplified model with its rods lumped is the reference's
    # mass model in another formulation (peak torque within 1e-9 of it)
    demands = size(robot, line)
    assert set(demands.columns) >= {"model", "chain", "peak_tau", "peak_tau_error"}
    reference = demands[demands.model == "reference"]
    assert np.all(reference.peak_tau_error == 0.0)
    lumped = demands[demands.model == "simplified:rod_mass=lumped"]
    assert np.all(np.abs(lumped.peak_tau_error) < 1e-9)
