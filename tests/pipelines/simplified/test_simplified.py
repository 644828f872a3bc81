"""The simplified MBS pipeline: rotations, the analytic Jacobian, the counts of the paper's
Table 1, exact arm rates against the loop closure, the 3-1-3 singularity, and every study variant."""

import math

import numpy as np
import pytest

from study.cli import main
from study.errors import SolverError, VariantError
from study.delta.kinematics import inverse_kinematics
from study.pipelines.simplified import model as mbs
from study.pipelines.simplified.pipeline import VARIANTS, describe, run
from study.pipelines.simplified.rotations import (SEQUENCES, RotationBatch, RotationKernel, angles_from_matrix, elementary,
                                 matrix_from_angles)
from study.pipelines import REFERENCE, resolve_variant, run_pipeline
from study.delta.trajectory import straight_line
from paper_values import OMEGA_0

# The stated accuracy thresholds for the default variant against the closed form.
THETA_TOL = 1e-9  # rad
OMEGA_TOL = 1e-8  # rad/s

DEFAULT = {key: values[0] for key, values in VARIANTS.items()}
ALL_MODELS = [(o, f) for o in mbs.ORIENTATIONS for f in mbs.FLARMS]


def variant(**overrides):
    return {**DEFAULT, **overrides}


def deviations(robot, trajectory, overrides=None):
    """max |d theta| and max |d omega| per chain against the loop closure, and the result."""
    reference = run_pipeline(REFERENCE, robot, trajectory)
    result = run_pipeline("simplified", robot, trajectory, overrides)
    return (np.max(np.abs(result.theta - reference.theta), axis=0),
            np.max(np.abs(result.omega - reference.omega), axis=0), result)


# ---- rotations ----
@pytest.mark.parametrize("sequence", list(SEQUENCES))
def test_angles_round_trip_and_derivatives(sequence):
    rng = np.random.default_rng(3)
    batch = RotationBatch([sequence])
    for _ in range(20):
        angles = rng.uniform(-3.0, 3.0, 3)
        angles[1] = rng.uniform(0.1, 3.0) if sequence == "euler313" else rng.uniform(-1.4, 1.4)
        A = matrix_from_angles(sequence, angles)
        assert np.allclose(A @ A.T, np.eye(3), atol=1e-14) and np.isclose(np.linalg.det(A), 1.0)
        assert np.allclose(angles_from_matrix(sequence, A), angles, atol=1e-12)  # all in canonical range
        A4 = batch.matrices_and_derivatives(angles[None])[0]
        h = 1e-6  # central differences: truncation ~h^2 = 1e-12, roundoff ~1e-16/h = 1e-10
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            fd = (matrix_from_angles(sequence, angles + e) - matrix_from_angles(sequence, angles - e)) / (2 * h)
            assert np.allclose(A4[k + 1], fd, atol=1e-9)


@pytest.mark.parametrize("sequence, scipy_axes", [("euler313", "ZXZ"), ("bryant123", "XYZ")])
def test_rotation_matrices_match_scipy(sequence, scipy_axes):
    # an independent implementation: upper-case axes are intrinsic (body-fixed) rotations in SciPy
    from scipy.spatial.transform import Rotation

    angles = np.random.default_rng(7).uniform(-3, 3, (10, 3))
    expected = Rotation.from_euler(scipy_axes, angles).as_matrix()
    ours = RotationBatch([sequence] * 10).matrices(angles)
    assert np.allclose(ours, expected, atol=1e-14)


def test_elementary_rotations_follow_right_hand_rule():
    quarter = 0.5 * math.pi
    assert np.allclose(elementary(0, quarter) @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(elementary(1, quarter) @ [0, 0, 1], [1, 0, 0])
    assert np.allclose(elementary(2, quarter) @ [1, 0, 0], [0, 1, 0])


def test_rotation_kernel_matches_general_evaluator():
    rng = np.random.default_rng(4)
    sequences = ["euler313", "bryant123", "euler313", "bryant123"]
    kernel, batch = RotationKernel(sequences), RotationBatch(sequences)
    angles = rng.uniform(-3, 3, (4, 3))
    assert np.allclose(kernel.matrices(angles), batch.matrices(angles), atol=1e-15)
    assert np.allclose(kernel.matrices_and_derivatives(angles), batch.matrices_and_derivatives(angles),
                       atol=1e-15)


def test_paper_arm_frame_gives_psi_equal_minus_theta(robot):
    # 3-1-3 (alpha, pi/2, psi): body x along the arm, body z = -e_t (the revolute axis), section 5.
    for i, alpha in enumerate(robot.alpha):
        theta = 0.3
        A = matrix_from_angles("euler313", np.array([alpha, 0.5 * math.pi, -theta]))
        assert np.allclose(A[:, 2], -robot.e_t[i], atol=1e-15)
        assert np.allclose(A[:, 0], math.cos(theta) * robot.e_r[i] - math.sin(theta) * mbs.E_Z, atol=1e-15)


# ---- the model ----
@pytest.mark.parametrize("orientation, flarm", ALL_MODELS)
def test_analytic_jacobian_matches_finite_differences(robot, orientation, flarm):
    """At a random configuration away from home (not satisfying C = 0), every orientation and FLARM
    form; central differences with h = 1e-6 are accurate to ~1e-10 here (O(h^2) truncation of
    O(1) second derivatives, O(eps/h) roundoff)."""
    model = mbs.build_model(robot, orientation, flarm, robot.home + [0.05, -0.03, 0.1])
    q = model.q0 + np.random.default_rng(5).normal(scale=0.05, size=mbs.N_COORDINATES)
    C_q = mbs.full_jacobian(model, q)
    h = 1e-6
    fd = np.empty((mbs.N_COORDINATES, mbs.N_COORDINATES))
    P = np.zeros(3)
    for c in range(mbs.N_COORDINATES):
        e = np.zeros(mbs.N_COORDINATES)
        e[c] = h
        fd[:, c] = (mbs.full_constraints(model, q + e, P) - mbs.full_constraints(model, q - e, P)) / (2 * h)
    assert np.max(np.abs(C_q - fd)) < 1e-8
    data = model.create_data()
    assert np.allclose(mbs.evaluate(model, data, q), mbs.constraints(model, q), atol=1e-15)


@pytest.mark.parametrize("orientation, flarm", ALL_MODELS)
def test_loop_closure_assembly_satisfies_constraints(robot, orientation, flarm):
    P0 = robot.home + np.array([-0.1, 0.08, 0.15])
    model = mbs.build_model(robot, orientation, flarm, P0)
    assert np.max(np.abs(mbs.full_constraints(model, model.q0, P0))) < 1e-14
    theta, _ = mbs.arm_angles(model, model.q0[None])
    assert np.allclose(theta[0], inverse_kinematics(robot, P0), atol=1e-14)


def test_body_layout_and_paper_order(robot):
    model = mbs.build_model(robot)
    assert [mbs.arm_body(i) for i in range(3)] == [1, 2, 3]
    assert [mbs.forearm_body(i, j) for i in range(3) for j in range(2)] == [4, 5, 6, 7, 8, 9]
    assert list(mbs.INDEPENDENT) == [60, 61, 62] and len(mbs.DEPENDENT) == 63
    assert model.categories == {"fixed": (0, 6), "revolute": (6, 15), "spherical": (21, 36), "flarm": (57, 6),
                                "driving": (63, 3)}
    # the arms carry the paper's angles (alpha_i, pi/2, -theta_i); at home theta = 0
    for i in range(3):
        assert np.allclose(model.q0[6 * (i + 1) + 3: 6 * (i + 1) + 6], [robot.alpha[i], 0.5 * math.pi, 0.0])


def test_describe_counts_the_paper_table_1(robot):
    info = describe(robot, DEFAULT)
    assert info["bodies"] == 11 and info["coordinates"] == 66
    assert info["joints"] == {"revolute": 3, "spherical": 12}
    assert info["constraints"] == {"fixed": 6, "revolute": 15, "spherical": 36, "flarm": 6, "driving": 3}
    assert info["dof"] == 3 and info["redundant"] == 0 and info["rank_C_qd"] == 63


def test_describe_shows_the_313_singularity(robot):
    # The platform's 3-1-3 columns for phi and psi coincide at home: one spurious null direction.
    info = describe(robot, variant(orientation="euler313", solver="lu"))
    assert info["rank_C_qd"] == 62 and info["dof"] == 4 and info["redundant"] == 1
    assert info["cond_C_qd"] > 1e15
    model = mbs.build_model(robot, "euler313")
    C_q = mbs.full_jacobian(model, model.q0)
    assert np.array_equal(C_q[:, 63], C_q[:, 65])


def test_describe_bryant_everywhere_is_regular(robot):
    info = describe(robot, variant(orientation="bryant123", solver="lu"))
    assert info["dof"] == 3 and info["redundant"] == 0 and info["cond_C_qd"] < 1e3


def test_jacobian_sparsity_pattern(robot):
    structure = describe(robot, DEFAULT)["jacobian_structure"]
    pattern = np.zeros(structure["shape"], dtype=bool)
    pattern[tuple(np.asarray(structure["nonzeros"]).T)] = True
    assert np.array_equal(pattern, mbs.structural_pattern(mbs.build_model(robot, "hybrid", "spin")))
    assert pattern.shape == (66, 66) and pattern.dtype == bool
    model = mbs.build_model(robot, "hybrid", "spin", robot.home + [0.02, 0.03, 0.05])
    q = model.q0 + np.random.default_rng(6).normal(scale=0.1, size=66)
    nonzero = mbs.full_jacobian(model, q) != 0.0
    assert not np.any(nonzero & ~pattern)  # numerically non-zero only where the assembly writes
    assert np.array_equal(pattern[:6, :6], np.eye(6, dtype=bool)) and pattern[:6, 6:].sum() == 0
    assert [list(np.flatnonzero(row)) for row in pattern[63:]] == [[60], [61], [62]]
    # a lower spherical row touches one forearm and the platform only: per body one R column and the
    # three angle columns, 8 entries
    lower = pattern[39:57]
    assert np.all(lower.sum(axis=1) == 8) and np.all(lower[:, :24].sum(axis=1) == 0)
    at_home = mbs.build_model(robot, "hybrid", "spin")
    assert (mbs.full_jacobian(at_home, at_home.q0) != 0.0).sum() <= pattern.sum()


# ---- runs against the loop closure ----
PATHS = [(plan, elevation) for plan in (0, 30, 45, 90, 150, 200, 270, 330) for elevation in (-30, 0, 45, 80)]


@pytest.mark.parametrize("plan, elevation", PATHS)
def test_default_matches_loop_closure_on_many_paths(robot, plan, elevation):
    path = straight_line(robot, plan=math.radians(plan), elevation=math.radians(elevation), duration=0.1)
    d_theta, d_omega, result = deviations(robot, path)
    assert result.status == "ok" and np.all(result.rank == 63)
    assert np.all(d_theta < THETA_TOL) and np.all(d_omega < OMEGA_TOL)
    assert np.all(result.residual <= result.options["tol_residual"])


@pytest.mark.parametrize("start", [(0.1, -0.05, 0.1), (-0.15, 0.1, -0.05), (0.0, 0.15, 0.05)])
@pytest.mark.parametrize("plan, elevation", [(45, 45), (150, -30), (270, 80)])
def test_default_matches_loop_closure_away_from_home(robot, start, plan, elevation):
    # started off the symmetric home pose, at a higher speed (1.5 m/s) and a coarser step (2 ms)
    path = straight_line(robot, plan=math.radians(plan), elevation=math.radians(elevation), speed=1.5,
                         duration=0.06, dt=2e-3, start=robot.home + np.array(start))
    d_theta, d_omega, result = deviations(robot, path)
    assert result.status == "ok"
    assert np.all(d_theta < THETA_TOL) and np.all(d_omega < OMEGA_TOL)


def test_default_on_the_paper_path(robot, paper_path):
    d_theta, d_omega, result = deviations(robot, paper_path)
    assert np.all(d_theta < THETA_TOL) and np.all(d_omega < OMEGA_TOL)
    # the check values of the common brief (closed form, 4 decimals in degrees)
    assert np.allclose(np.degrees(result.theta[-1]), [-37.3024, -19.1356, -12.3278], atol=1e-4)
    assert np.allclose(result.omega[0], OMEGA_0, atol=1e-6)
    assert np.all(np.isfinite(result.cond)) and np.max(result.cond) < 1e3
    assert result.extra["platform_angles"].shape == (251, 3)
    # the platform does not rotate: its Bryant angles and rates stay at roundoff
    assert np.max(np.abs(result.extra["platform_angles"])) < 1e-12
    assert np.max(np.abs(result.extra["platform_angle_rates"])) < 1e-10
    assert np.allclose(result.platform, paper_path.position, atol=1e-15)
    assert result.solve_seconds > 0 and result.setup_seconds > 0
    assert result.options["max_cond"] == 1e12


@pytest.mark.parametrize("overrides", [{"orientation": "bryant123", "solver": "lu"}, {"solver": "lstsq"},
                                       {"orientation": "bryant123", "solver": "lstsq"}])
def test_other_regular_variants_are_exact_too(robot, overrides):
    path = straight_line(robot, plan=math.radians(200), elevation=math.radians(-20), duration=0.05)
    d_theta, d_omega, result = deviations(robot, path, overrides)
    assert result.status == "ok"
    assert np.all(d_theta < THETA_TOL) and np.all(d_omega < OMEGA_TOL)


# ---- the 3-1-3 trap ----
def test_euler313_lu_refuses_as_singular(robot, paper_path):
    with pytest.raises(SolverError, match="singular") as info:
        run_pipeline("simplified", robot, paper_path.head(5), {"orientation": "euler313", "solver": "lu"})
    assert "rank 62 of 63" in str(info.value) and "\n" not in str(info.value)


def test_cli_refuses_euler313_lu_in_one_line_without_file(tmp_path, capsys):
    out = tmp_path / "x.csv"
    code = main(["run", "--pipeline", "simplified", "--variant", "orientation=euler313", "--variant", "solver=lu", "--duration", "0.01",
                 "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code != 0 and err.startswith("error: ") and "singular" in err and "\n" not in err
    assert list(tmp_path.iterdir()) == []


def test_euler313_lstsq_records_the_rank_deficiency(robot, paper_path):
    path = paper_path.head(40)
    d_theta, d_omega, result = deviations(robot, path, {"orientation": "euler313", "solver": "lstsq"})
    assert result.status == "rank-deficient" and "rank 62" in result.message
    assert np.all(result.rank == 62) and np.all(result.cond > 1e12)
    # A finding, measured: the minimum-norm solution splits the spurious phi/psi motion evenly, i.e. not at
    # all, so the arm rates stay exact and the platform rates stay zero (not the paper's Figure 5).
    assert np.all(d_theta < THETA_TOL) and np.all(d_omega < OMEGA_TOL)
    assert np.max(np.abs(result.extra["platform_angle_rates"])) < 1e-10
    assert np.max(result.extra["linear_residual"]) < 1e-10


# ---- the study's other variants: they run, deviations finite and recorded ----
def test_azimuth_lstsq_is_recorded_inconsistent(robot):
    path = straight_line(robot, duration=0.02)
    d_theta, d_omega, result = deviations(robot, path, {"flarm": "azimuth", "solver": "lstsq"})
    assert result.status == "inconsistent"
    assert np.all(result.rank < 63) and np.all(np.isfinite(result.theta)) and np.all(np.isfinite(result.omega))
    # spins of the six forearms are left free: rank 57
    assert np.all(result.rank[1:] == 57)
    assert np.max(result.extra["linear_residual"]) > 1e-6 and np.all(np.isfinite(result.residual))
    assert np.all(np.isfinite(d_omega)) and np.max(d_omega) > 1e-6


def test_lstsq_stops_at_the_least_squares_point_not_a_frozen_fixed_point(robot):
    """Regression: with a frozen pseudo-inverse the Gauss-Newton iteration stopped at J_old^+ C = 0,
    3e-6 away from the least-squares point of the inconsistent azimuth system. A fresh Gauss-Newton
    step at each returned configuration must be negligible (here < 1e-9; measured ~3e-12)."""
    from study.pipelines.simplified.solver import solve_trajectory

    path = straight_line(robot, duration=0.03)
    model = mbs.build_model(robot, "hybrid", "azimuth", path.position[0])
    solution = solve_trajectory(model, path, solver="lstsq")
    data = model.create_data()
    for q in solution.q[::5]:
        C = mbs.evaluate(model, data, q)
        # the Gauss-Newton step by an independent minimum-norm solver (numpy's SVD least squares)
        step = np.linalg.lstsq(data.C_qd, C, rcond=1e-12)[0]
        assert np.max(np.abs(step)) < 1e-9


@pytest.mark.parametrize("orientation, flarm", [("hybrid", "azimuth"), ("euler313", "spin")])
def test_complete_orthogonal_decomposition_is_the_svd_minimum_norm_solution(robot, orientation, flarm):
    """lstsq's two-QR factorization against the SVD pseudo-inverse on the study's rank-deficient C_qd
    (rank 57 and 62 of 63) at seeded configurations: same rank, same minimum-norm solution to roundoff
    times the condition of the retained part (measured up to 5e-12 of max |x|, whose retained singular
    values reach 1e-4 of s_max off the exact pose: a bound of 1e-10 relative)."""
    from study.pipelines.simplified.solver import CODFactor, Options
    model = mbs.build_model(robot, orientation, flarm)
    data = model.create_data()
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = model.q0 + rng.normal(scale=1e-3, size=66)
        mbs.evaluate(model, data, q)
        b = rng.normal(size=(63, 2))
        factor = CODFactor(data.C_qd, Options(), (0.0, "", ""))
        U, s, Vt = np.linalg.svd(data.C_qd)
        r = int(np.sum(s > Options().rank_rtol * s[0]))
        expected = Vt[:r].T @ ((U[:, :r].T @ b) / s[:r, None])
        assert factor.qr_rank == factor.rank == r
        assert np.max(np.abs(factor.solve(b) - expected)) < 1e-10 * np.max(np.abs(expected))


def test_azimuth_lu_refuses(robot):
    with pytest.raises(SolverError, match="singular"):
        run_pipeline("simplified", robot, straight_line(robot, duration=0.01), {"flarm": "azimuth", "solver": "lu"})


def test_integrate_drifts_and_records_it(robot, paper_path):
    path = paper_path.head(60)
    d_theta, d_omega, result = deviations(robot, path, {"position": "integrate", "solver": "lu"})
    assert result.status == "drift" and "drift" in result.message
    # explicit Euler: the constraint residual grows from roundoff at t = 0 (no position correction)
    assert result.residual[0] < 1e-14 and result.residual[-1] > 1e-6
    assert np.all(np.diff(result.residual[1:]) > 0)
    assert np.all(np.isfinite(d_theta)) and 1e-7 < np.max(d_theta) < 1e-2


def test_cli_describe_json(capsys):
    import json

    assert main(["describe", "--pipeline", "simplified", "--variant", "orientation=bryant123", "--variant", "solver=lu", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["dof"] == 3 and info["constraints"]["flarm"] == 6 and info["sequences"]["arms"] == "bryant123"


@pytest.mark.parametrize("orientation", ["hybrid", "bryant123"])
def test_integrate_with_lstsq_reports_drift_not_inconsistency(robot, orientation):
    # regression: the drift of the explicit integration was reported as an inconsistent system
    path = straight_line(robot, duration=0.03)
    result = run_pipeline("simplified", robot, path, {"position": "integrate", "solver": "lstsq",
                                                      "orientation": orientation})
    assert result.status == "drift" and "drift" in result.message
    assert np.max(result.extra["linear_residual"]) < 1e-12 and result.residual[-1] > 1e-7


def test_unknown_variant_is_an_error():
    with pytest.raises(VariantError):
        resolve_variant("simplified", {"orientation": "quaternion"})
    with pytest.raises(VariantError):
        resolve_variant("simplified", {"spin": "on"})
    with pytest.raises(VariantError, match="3-1-3 forearms"):
        run(None, None, {"orientation": "bryant123", "jacobian": "heading-sign", "solver": "lu"})
    assert list(VARIANTS) == ["orientation", "flarm", "position", "solver", "jacobian", "rod_mass"]
    assert DEFAULT == {"orientation": "hybrid", "flarm": "spin", "position": "newton", "solver": "block",
                       "jacobian": "exact", "rod_mass": "lumped"}


# ---- solver=linsolve: the paper's MATLAB linsolve (unguarded LU) ----
def test_linsolve_factor_records_an_exact_zero_pivot_as_non_finite():
    from study.pipelines.simplified.solver import LinsolveFactor, Options

    # two identical columns: dgetrf meets an exactly zero pivot; the solve must divide by zero, not invent
    singular = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 1.0], [0.0, 0.0, 3.0]])
    factor = LinsolveFactor(singular, Options(), (0.0, "", ""))
    assert factor.zero_pivot and factor.cond == math.inf and factor.rank == 2
    with np.errstate(divide="ignore", invalid="ignore"):
        assert not np.all(np.isfinite(factor.solve(np.array([1.0, 2.0, 3.0]))))
    regular = LinsolveFactor(np.eye(3) + 0.1, Options(), (0.0, "", ""))
    assert not regular.zero_pivot and regular.rank == 3 and 1.0 <= regular.cond < 10.0


def test_linsolve_on_a_regular_system_is_the_lu_solution(robot):
    path = straight_line(robot, plan=math.radians(150), elevation=math.radians(10), duration=0.03)
    d_theta, d_omega, result = deviations(robot, path, {"solver": "linsolve"})
    assert result.status == "ok" and np.all(result.rank == 63)
    assert np.all(d_theta < THETA_TOL) and np.all(d_omega < OMEGA_TOL)
    # the linear residual of a regular solve is roundoff (C_qd entries are O(1))
    assert np.max(result.extra["linear_residual"]) < 1e-13


def test_euler313_linsolve_shows_figure_5_and_exact_arms(robot, paper_path):
    """The unguarded LU on the rank-62 system returns a non-minimum-norm solution: the null direction of the
    platform's 3-1-3 angles (phi_dot = -psi_dot, theta_dot = 0) gets roundoff divided by a ~1e-16 pivot.
    How large it is, and where an exact zero pivot ends the run, depends on roundoff: assert the pattern."""
    path = paper_path.head(60)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_theta, d_omega, result = deviations(robot, path, {"orientation": "euler313", "solver": "linsolve"})
    assert result.status in ("singular-unguarded", "non-finite")
    rates_all = result.extra["platform_angle_rates"]
    finite = np.all(np.isfinite(result.omega), axis=1) & np.all(np.isfinite(rates_all), axis=1)
    assert finite[0] and np.all(result.rank[finite] == 62) and np.all(result.cond > 1e12)
    rates = rates_all[finite]
    reference = run_pipeline(REFERENCE, robot, path)
    # arms exact where the numbers are finite (the null direction does not move them)
    assert np.max(np.abs(result.omega[finite] - reference.omega[finite])) < OMEGA_TOL
    # Figure 5: large equal-and-opposite first/third rates (> 1e-3 rad/s somewhere; measured 27 rad/s),
    # their sum and the middle rate at roundoff relative to them
    assert np.max(np.abs(rates[:, 0])) > 1e-3
    assert np.max(np.abs(rates[:, 0] + rates[:, 2])) < 1e-12 * max(1.0, np.max(np.abs(rates[:, 0])))
    assert np.max(np.abs(rates[:, 1])) < 1e-12
    if not np.all(finite):
        # an exact zero pivot: reported, and the numbers after it are the non-finite ones LU produced
        first = int(np.argmin(finite))
        assert result.status == "non-finite" and "zero pivot" in result.message
        assert np.all(finite[:first]) and np.isinf(result.cond[first])


def test_azimuth_linsolve_runs_and_records(robot):
    path = straight_line(robot, duration=0.004)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        result = run_pipeline("simplified", robot, path, {"flarm": "azimuth", "solver": "linsolve"})
    assert result.status in ("inconsistent", "non-finite")
    assert np.all(result.rank[np.isfinite(result.cond)] <= 57) and np.all(result.cond > 1e12)


def test_regression_non_convergence_is_never_ok(robot):
    """Guards a reviewed gap: under lstsq a sample that missed tol_residual was marked converged, and a
    not-converged run could keep the status of a rank report. One Newton iteration per sample cannot
    reach 1e-11 here: lu raises, lstsq and linsolve record 'not-converged'."""
    import dataclasses

    from study.errors import SolverError
    from study.pipelines.simplified.pipeline import run
    from study.pipelines.simplified.solver import Options
    path = straight_line(robot, duration=0.01)
    starved = dataclasses.replace(Options(), max_iterations=1, tol_residual=1e-15, tol_estimate=1e-18)
    with pytest.raises(SolverError, match="did not converge"):
        run(robot, path, resolve_variant("simplified"), starved)
    for variant in ({"solver": "lstsq"}, {"solver": "lstsq", "orientation": "euler313"}, {"solver": "linsolve"}):
        result = run(robot, path, resolve_variant("simplified", variant), starved)
        assert result.status == "not-converged", (variant, result.status, result.message)
        assert "without convergence" in result.message



def test_integrate_drift_is_first_order_in_dt(robot):
    """The direct approach updates positions with the velocities only (the paper's text implies no
    acceleration term, study/pipelines/simplified/README.md): halving dt halves the drift and the arm-rate error
    (measured slope 1.00 on the paper's path; 0.9-1.1 allows for the short path's higher-order terms)."""
    errors = []
    for dt in (2e-3, 1e-3):
        path = straight_line(robot, duration=0.05, dt=dt)
        reference = run_pipeline(REFERENCE, robot, path)
        result = run_pipeline("simplified", robot, path, {"position": "integrate", "solver": "lu"})
        errors.append((result.residual[-1], np.max(np.abs(result.omega - reference.omega))))
    slopes = np.log2(np.array(errors[0]) / np.array(errors[1]))
    assert np.all((slopes > 0.9) & (slopes < 1.1)), slopes
