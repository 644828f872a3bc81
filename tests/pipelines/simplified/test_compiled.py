"""solver=block: the compiled block-structured solver of the simplified model, checked against a
second implementation (model.py's C and C_q, dense LAPACK LU, the lu solver) and against closed forms
(loop-closure theta, omega and alpha), with central finite differences for gamma."""

import math

import numpy as np
import pytest
from scipy.linalg import lapack

from study.errors import SolverError, VariantError
from study.delta.kinematics import arm_rates, check_reachable, forearm_vectors, inverse_kinematics
from study.pipelines.simplified import compiled
from study.pipelines.simplified import model as mbs
from study.pipelines.simplified.solver import Options, solve_trajectory
from study.delta.robot import E_Z
from study.pipelines import run_pipeline
from study.delta.trajectory import Trajectory, direction, straight_line

# The stated accuracy figures against the closed form (theta, omega and alpha).
THETA_TOL = 1e-9    # rad
OMEGA_TOL = 1e-8    # rad/s
ALPHA_TOL = 1e-7    # rad/s^2
# block against lu: both run the same Newton with the same decisions (asserted: the same iterations and
# factorizations at every sample) on the same matrices; only the order of the floating-point operations
# differs (block against dense LU, rounding ~ cond(C_qd) eps ~ 150 x 2.2e-16 = 3e-14 relative per solve,
# carried through the Newton corrections and the predictor). Measured on these paths: q within 4e-15,
# qdot within 7e-15. 1e-12 leaves room for the machine, and is 1000 x below the closed-form figures.
MATCH_LU_TOL = 1e-12


def cycloidal_line(robot, plan_deg, elevation_deg, distance=0.2, duration=0.3, dt=1e-3, start=None):
    """A rest-to-rest line under the cycloidal law s = D (tau - sin(2 pi tau) / (2 pi)), tau = t / T."""
    t = dt * np.arange(int(round(duration / dt)) + 1)
    tau = t / duration
    s = distance * (tau - np.sin(2 * math.pi * tau) / (2 * math.pi))
    s_dot = distance / duration * (1 - np.cos(2 * math.pi * tau))
    s_ddot = distance / duration**2 * 2 * math.pi * np.sin(2 * math.pi * tau)
    u = direction(math.radians(plan_deg), math.radians(elevation_deg))
    p0 = robot.home if start is None else np.asarray(start, dtype=float)
    return Trajectory(t, p0 + s[:, None] * u, s_dot[:, None] * u, s_ddot[:, None] * u,
                      {"kind": "test-cycloidal", "plan": plan_deg, "elevation": elevation_deg})


def closed_form_alpha(robot, P, v, a):
    """d omega / dt of the loop closure: differentiating d . (db/dtheta omega - v) = 0 once more,
    alpha = (d . a - |db omega - v|^2 - omega^2 d . d2b) / (d . db), with d the forearm vector,
    db = L (-sin theta e_r - cos theta e_z) and d2b = L (-cos theta e_r + sin theta e_z)."""
    theta = inverse_kinematics(robot, P)
    omega = arm_rates(robot, P, theta, v)
    d = forearm_vectors(robot, P, theta)
    c, s = np.cos(theta)[..., None], np.sin(theta)[..., None]
    db = robot.L * (-s * robot.e_r - c * E_Z)
    d2b = robot.L * (-c * robot.e_r + s * E_Z)
    rel = db * omega[..., None] - v[..., None, :]
    numerator = (np.einsum("nij,nj->ni", d, a) - np.sum(rel**2, axis=-1)
                 - omega**2 * np.sum(d * d2b, axis=-1))
    return theta, omega, numerator / np.sum(d * db, axis=-1)


def random_configuration(model, seed, scale=0.05):
    return model.q0 + np.random.default_rng(seed).normal(scale=scale, size=mbs.N_COORDINATES)


@pytest.fixture(scope="module")
def model(robot):
    return mbs.build_model(robot, P0=robot.home + np.array([0.03, -0.02, 0.08]))


@pytest.fixture(scope="module")
def layout(model):
    return compiled.block_layout(model)


# ---- the second implementation of C, C_q and gamma ----
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_constraints_and_jacobian_match_model(model, layout, seed):
    """Every entry of C and C_q against model.py at random configurations (not satisfying C = 0).
    Entries are sums of a few products of O(1) numbers (m, unit vectors): two summation orders agree to a
    few ulp, 1e-14; a wrong term would be off by O(0.1)."""
    q = random_configuration(model, seed)
    C, C_q = compiled.evaluate(layout, q)
    assert np.max(np.abs(C - mbs.constraints(model, q))) < 1e-14
    assert np.max(np.abs(C_q - mbs.full_jacobian(model, q)[: mbs.N_CONSTRAINTS])) < 1e-14


@pytest.mark.parametrize("seed", [3, 4])
def test_gamma_matches_finite_differences_of_the_jacobian(model, layout, seed):
    """gamma = -(C_q qdot)_q qdot against central differences of model.py's C_q(q + h qdot) qdot.
    With |qdot| ~ 1 and h = 1e-5 the truncation error is ~h^2 |d3C| ~ 1e-10 and the roundoff ~eps/h
    = 2e-11: 1e-8 is a 100-fold margin; a missing factor 2 on the cross terms would be off by ~0.1."""
    q = random_configuration(model, seed)
    qdot = np.random.default_rng(seed + 10).normal(size=mbs.N_COORDINATES)
    h = 1e-5
    plus = mbs.full_jacobian(model, q + h * qdot)[: mbs.N_CONSTRAINTS] @ qdot
    minus = mbs.full_jacobian(model, q - h * qdot)[: mbs.N_CONSTRAINTS] @ qdot
    reference = -(plus - minus) / (2 * h)
    g = compiled.gamma(layout, q, qdot)
    assert np.max(np.abs(g - reference)) < 1e-8
    assert np.max(np.abs(reference)) > 0.1  # the check is not vacuous
    # the rows linear in q (C_f, FLARM) have none
    linear = [r for r, cat in enumerate(model.row_categories[: mbs.N_CONSTRAINTS]) if cat in ("fixed", "flarm")]
    assert np.all(g[linear] == 0.0)


# ---- the block factorization ----
@pytest.mark.parametrize("seed", [None, 5, 6])
def test_block_solves_and_condition_estimate_match_dense_lu(model, layout, seed):
    """At the assembly and at random configurations: C_qd^-1 B and C_qd^-T B against dense LAPACK solves
    (relative 1e-12: both backward stable, cond ~1e2, so both are within ~cond eps = 3e-14 of the exact
    solution), and the 1-norm condition estimate against the exact ||C_qd||_1 ||C_qd^-1||_1: Higham's
    estimator gives a lower bound (up to rounding), here within a factor 3 (in practice within a few %)."""
    q = model.q0 if seed is None else random_configuration(model, seed, scale=0.02)
    _, C_q = compiled.evaluate(layout, q)
    C_qd = C_q[:, mbs.DEPENDENT]
    B = np.random.default_rng(7).normal(size=(mbs.N_CONSTRAINTS, 4))
    check = compiled.factor_check(layout, q, B)
    scale = np.max(np.abs(np.linalg.solve(C_qd, B)))
    assert np.max(np.abs(check.X - np.linalg.solve(C_qd, B))) < 1e-12 * scale
    assert np.max(np.abs(check.XT - np.linalg.solve(C_qd.T, B))) < 1e-12 * scale
    exact = np.linalg.cond(C_qd, 1)
    assert exact / 3 <= check.cond <= exact * (1 + 1e-12) and check.accepted
    lu, piv, _ = lapack.dgetrf(C_qd)
    dgecon = 1.0 / lapack.dgecon(lu, lapack.dlange("1", C_qd), norm="1")[0]
    assert exact / 3 <= dgecon <= exact * (1 + 1e-12)  # the lu solver's estimate, the same kind of bound


def test_block_factorization_refuses_above_max_cond(model, layout):
    check = compiled.factor_check(layout, model.q0, np.ones((mbs.N_CONSTRAINTS, 1)), max_cond=10.0)
    assert not check.accepted and check.cond > 10.0


# ---- the solver against lu and against the closed form ----
def _compare_with_lu(model, path):
    block = compiled.solve_trajectory(model, path)
    lu = solve_trajectory(model, path)
    assert np.array_equal(block.iterations, lu.iterations)
    assert np.array_equal(block.factorizations, lu.factorizations)
    assert np.max(np.abs(block.q - lu.q)) < MATCH_LU_TOL
    assert np.max(np.abs(block.qdot - lu.qdot)) < MATCH_LU_TOL
    theta_b, omega_b = mbs.arm_angles(model, block.q, block.qdot)
    theta_l, omega_l = mbs.arm_angles(model, lu.q, lu.qdot)
    assert np.max(np.abs(theta_b - theta_l)) < MATCH_LU_TOL and np.max(np.abs(omega_b - omega_l)) < MATCH_LU_TOL
    # the same estimator on the same matrices: dgecon runs it on C_qd^-1 with columns permuted by its
    # pivots and could pick other columns where the estimate is not exact (module doc); on these paths
    # it picks the same ones and the estimates agree to rounding (measured 1.3e-15 relative)
    assert np.allclose(block.cond, lu.cond, rtol=1e-9)
    assert np.all(block.rank == 63) and np.all(block.converged)
    assert block.residual.max() <= Options().tol_residual
    return block


def test_block_matches_lu_on_the_paper_path(robot, paper_path):
    model = mbs.build_model(robot, P0=paper_path.position[0])
    _compare_with_lu(model, paper_path)


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_block_matches_lu_on_seeded_random_paths(robot, seed):
    """Constant-speed lines in random directions from random start points near home (0.1 s)."""
    rng = np.random.default_rng(seed)
    start = robot.home + rng.uniform(-0.1, 0.1, 3)
    path = straight_line(robot, plan=rng.uniform(0, 2 * math.pi), elevation=rng.uniform(-0.6, 0.9),
                         speed=rng.uniform(0.3, 1.2), duration=0.1, start=start)
    check_reachable(robot, path)
    _compare_with_lu(mbs.build_model(robot, P0=path.position[0]), path)


@pytest.mark.parametrize("plan, elevation", [(45.0, 45.0), (117.0, 20.0), (250.0, -30.0), (330.0, 60.0)])
def test_theta_omega_alpha_against_the_closed_form(robot, plan, elevation):
    """Rest-to-rest cycloidal lines of 0.2 m in 0.3 s (peak |alpha| tens of rad/s^2): the stated figures
    1e-9 rad, 1e-8 rad/s, 1e-7 rad/s^2. The closed-form alpha is itself checked against central
    differences of the closed-form omega (dt = 1e-6 s: truncation ~dt^2 |d3 omega| ~ 1e-7, roundoff
    ~eps |omega| / dt ~ 1e-9; 1e-5 rad/s^2 is the margin)."""
    path = cycloidal_line(robot, plan, elevation)
    check_reachable(robot, path)
    theta_ref, omega_ref, alpha_ref = closed_form_alpha(robot, path.position, path.velocity, path.acceleration)
    h = 1e-6
    u = direction(math.radians(plan), math.radians(elevation))

    def omega_at(t):
        tau = t / 0.3
        s = 0.2 * (tau - np.sin(2 * math.pi * tau) / (2 * math.pi))
        s_dot = 0.2 / 0.3 * (1 - np.cos(2 * math.pi * tau))
        P = robot.home + s[:, None] * u
        return arm_rates(robot, P, inverse_kinematics(robot, P), s_dot[:, None] * u)

    fd = (omega_at(path.t + h) - omega_at(path.t - h)) / (2 * h)
    assert np.max(np.abs(fd - alpha_ref)) < 1e-5
    assert np.max(np.abs(alpha_ref)) > 5.0  # the check is not vacuous
    model = mbs.build_model(robot, P0=path.position[0])
    solution = compiled.solve_trajectory(model, path)
    motion = compiled.arm_motion(model, solution.q, solution.qdot, solution.qddot)
    assert np.max(np.abs(motion.theta - theta_ref)) < THETA_TOL
    assert np.max(np.abs(motion.omega - omega_ref)) < OMEGA_TOL
    assert np.max(np.abs(motion.alpha - alpha_ref)) < ALPHA_TOL
    # three readings of the arms from the same q, qdot, qddot agree to rounding: the solver loop's (body
    # angular velocities), arm_motion's (Leibniz products of the rotations) and model.arm_angles' (numpy)
    theta, omega = mbs.arm_angles(model, solution.q, solution.qdot)
    assert np.max(np.abs(motion.theta - theta)) < 1e-14 and np.max(np.abs(motion.omega - omega)) < 1e-13
    assert np.max(np.abs(solution.theta - theta)) < 1e-14 and np.max(np.abs(solution.omega - omega)) < 1e-13
    assert np.max(np.abs(solution.alpha - motion.alpha)) < 1e-11  # |alpha| ~ 50: 1e-13 relative
    # the platform's accelerations are the path's (C_in), its angles do not turn
    assert np.array_equal(solution.qddot[:, mbs.INDEPENDENT], path.acceleration)


def test_qddot_satisfies_the_acceleration_equation(robot):
    """C_q qddot = gamma at every few samples, with model.py's C_q (the other implementation): the linear
    residual of a backward-stable solve, ~cond eps |rhs| ~ 1e-12 for |rhs| ~ 30 m/s^2."""
    path = cycloidal_line(robot, 200.0, 10.0)
    model = mbs.build_model(robot, P0=path.position[0])
    layout = compiled.block_layout(model)
    solution = compiled.solve_trajectory(model, path)
    for k in range(0, path.n, 50):
        q, qdot, qddot = solution.q[k], solution.qdot[k], solution.qddot[k]
        residual = mbs.full_jacobian(model, q)[: mbs.N_CONSTRAINTS] @ qddot - compiled.gamma(layout, q, qdot)
        assert np.max(np.abs(residual)) < 1e-10


# ---- refusals and failures: the lu solver's rules and messages ----
@pytest.mark.parametrize("overrides", [{"orientation": "euler313"}, {"orientation": "bryant123"},
                                       {"flarm": "azimuth"}, {"position": "integrate"}])
def test_other_variants_are_refused_in_one_line(robot, paper_path, overrides):
    # refused when the variant is resolved, before any work (the spec's combination check)
    with pytest.raises(VariantError, match=r"solver=block \(the default\) solves only the exact model") as info:
        run_pipeline("simplified", robot, paper_path.head(5), {"solver": "block", **overrides})
    assert "\n" not in str(info.value) and "solver=lu" in str(info.value)


def test_singular_refusal_and_newton_failure_as_under_lu(robot, paper_path):
    path = paper_path.head(5)
    model = mbs.build_model(robot, P0=path.position[0])
    for options, pattern in ((Options(max_cond=10.0), "singular dependent Jacobian C_qd at t = 0.0000 s"),
                             (Options(max_iterations=0), "Newton-Raphson did not converge at t = 0.0010 s")):
        with pytest.raises(SolverError, match=pattern):
            solve_trajectory(model, path, options)
        with pytest.raises(SolverError, match=pattern) as info:
            compiled.solve_trajectory(model, path, options, label="x")
        assert "(x)" in str(info.value)


def test_pipeline_solver_block_matches_lu(robot, paper_path):
    block = run_pipeline("simplified", robot, paper_path, {"solver": "block"})
    lu = run_pipeline("simplified", robot, paper_path, {"solver": "lu"})
    assert block.status == "ok" and block.message == ""
    assert np.max(np.abs(block.theta - lu.theta)) < MATCH_LU_TOL
    assert np.max(np.abs(block.omega - lu.omega)) < MATCH_LU_TOL
    assert block.alpha.shape == (paper_path.n, 3) and np.all(np.isfinite(block.alpha))
    assert block.variant["solver"] == "block"


def test_bench_reports_block_apart_with_spread_and_ratios(robot, paper_path):
    """The bench's JSON: the old fields kept (us_per_sample, ratio_to_bare_solve_66), the spread and the
    first run apart, both exact solvers of the simplified model, the compile of the block kernels."""
    from study.experiments.bench import bench, cases_for

    keys = [key for key, _, _ in cases_for(["simplified", "loop-closure"])]
    assert keys == ["simplified", "simplified:solver=lu", "loop-closure"]  # block is the default
    with pytest.raises(VariantError):
        cases_for(["simplified:solver=magic"])
    out = bench(robot, paper_path.head(6), ["simplified:solver=block", "loop-closure"], repeats=3,
                cold_compile=False)
    block = out["simplified:solver=block"]
    assert len(block["runs_us"]) == 3 and block["quartiles_us"][0] <= block["us_per_sample"] <= block["quartiles_us"][1]
    assert block["ratio_to_bare_solve_66"] > 0 and block["first_run_s"] > 0
    assert block["compile"]["source"] in ("disk cache", "compiled", "unknown")
    yardstick = out["numpy.linalg.solve 66x66"]
    assert yardstick["us_per_sample"] > 0 and "1" in yardstick["blas_threads"]


@pytest.mark.parametrize("seed", [20, 21])
def test_second_variation_matches_finite_differences_and_gamma(model, layout, seed):
    """B(a, b) = (C_q a)_q b against central differences of model.py's C_q(q + h b) a (h = 1e-5: error
    ~1e-10, tolerance 1e-8 as for gamma), symmetric in a and b, and B(qdot, qdot) = -gamma to rounding."""
    rng = np.random.default_rng(seed)
    q = random_configuration(model, seed)
    a, b = rng.normal(size=(2, mbs.N_COORDINATES))
    h = 1e-5
    jac = lambda x: mbs.full_jacobian(model, x)[: mbs.N_CONSTRAINTS]  # noqa: E731
    reference = (jac(q + h * b) @ a - jac(q - h * b) @ a) / (2 * h)
    B = compiled.second_variation(layout, q, a, b)
    assert np.max(np.abs(B - reference)) < 1e-8 and np.max(np.abs(reference)) > 0.1
    assert np.max(np.abs(B - compiled.second_variation(layout, q, b, a))) < 1e-14
    assert np.max(np.abs(compiled.second_variation(layout, q, a, a) + compiled.gamma(layout, q, a))) < 1e-14


def test_error_estimates_are_the_solver_modules_formulas(robot):
    """dq = C_qd^-1 C(q), dqdot = -C_qd^-1 B(qdot, dq), dqddot = -C_qd^-1 [B(qddot, dq) + 2 B(qdot, dqdot)]
    (study.pipelines.simplified.solver's first-order estimates), recomputed with dense solves of model.py's C_qd and this
    module's C (tested against model.py's apart: the two agree to ~1e-17 per row, which is ~1 % of a
    dq of 1e-14 after a converged sample, so the formulas are checked on one C). Relative 1e-9: a dense
    and a block solve agree to ~cond eps = 3e-14."""
    path = cycloidal_line(robot, 30.0, 20.0).head(40)
    model = mbs.build_model(robot, P0=path.position[0])
    layout = compiled.block_layout(model)
    solution = compiled.solve_trajectory(model, path)
    for k in (5, 20, 39):
        q, qdot, qddot = solution.q[k], solution.qdot[k], solution.qddot[k]
        C_qd = mbs.full_jacobian(model, q)[: mbs.N_CONSTRAINTS][:, mbs.DEPENDENT]
        dq = np.zeros(mbs.N_COORDINATES)
        dq[mbs.DEPENDENT] = np.linalg.solve(C_qd, compiled.evaluate(layout, q)[0])
        dqdot = np.zeros(mbs.N_COORDINATES)
        dqdot[mbs.DEPENDENT] = -np.linalg.solve(C_qd, compiled.second_variation(layout, q, qdot, dq))
        dqddot = np.zeros(mbs.N_COORDINATES)
        dqddot[mbs.DEPENDENT] = -np.linalg.solve(C_qd, compiled.second_variation(layout, q, qddot, dq)
                                                 + 2 * compiled.second_variation(layout, q, qdot, dqdot))
        for ours, reference in ((solution.q_error[k], dq), (solution.qdot_error[k], dqdot),
                                (solution.qddot_error[k], dqddot)):
            assert np.max(np.abs(ours - reference)) <= 1e-9 * np.max(np.abs(reference))
    assert np.all(solution.q_error[:, mbs.INDEPENDENT] == 0.0)
    assert 0 < np.max(np.abs(solution.q_error)) < 1e-10  # the leftover Newton correction, below tol


@pytest.mark.parametrize("orientation", mbs.ORIENTATIONS)
def test_the_compiled_arm_readout_is_model_arm_angles_rate_readout(robot, orientation):
    # the error estimates' readout (predicted_errors) against the numpy one it replaced, on random poses and
    # increments: the same formula in another order of operations, so within a few units of roundoff of
    # values of order 1 (1e-14; measured 9e-16)
    model = mbs.build_model(robot, orientation)
    rng = np.random.default_rng(7)
    q = model.q0[None] + 0.2 * rng.standard_normal((40, mbs.N_COORDINATES))
    increments = rng.standard_normal((3, 40, mbs.N_COORDINATES))
    expected = np.stack([mbs.arm_angles(model, q, dx)[1] for dx in increments])
    np.testing.assert_allclose(compiled.arm_readout(model, q, increments), expected, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="increments of shape"):
        compiled.arm_readout(model, q, increments[:, :10])


def test_a_layout_from_the_remembered_structure_is_the_one_built_from_scratch():
    # the block structure is built once per topology and shared by every robot and start point; a layout
    # assembled from it must be field for field the one built anew, and the caller's own copy
    from study.delta.library import load

    layouts, keys = [], []
    for name, shift in (("d3s800", [0.03, -0.02, 0.08]), ("rl5_1450", [0.0, 0.05, 0.1])):
        other = load(name)
        model = mbs.build_model(other, P0=other.home + np.array(shift))
        compiled._STRUCTURES.clear()
        fresh = compiled.block_layout(model)
        again = compiled.block_layout(model)  # from the remembered structure
        for field, value in vars(fresh).items():
            np.testing.assert_array_equal(getattr(again, field), value, err_msg=field)
        again.J0[:] = -1.0
        assert not np.array_equal(compiled.block_layout(model).J0, again.J0)
        layouts.append(fresh)
        keys.append(compiled._structure_key(model))
    assert keys[0] == keys[1]  # the two robots share one topology
    assert not np.array_equal(layouts[0].pt_u, layouts[1].pt_u)  # not their geometry
