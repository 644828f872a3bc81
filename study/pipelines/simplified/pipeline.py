"""Pipeline ``simplified``: the paper's simplified absolute-coordinate MBS model (sections 4-8), solved by
our own kinematic solver (``study.pipelines.simplified.solver``). Model and variants: ``study/pipelines/simplified/README.md``."""

from __future__ import annotations

import time

import numpy as np

from study.errors import VariantError
from study.pipelines.simplified import dynamics as mbs_dynamics
from study.pipelines.simplified import model as mbs
from study.pipelines.simplified.solver import POSITIONS, SOLVERS, Options, solve_trajectory, svd_rank
from study.delta.robot import Robot
from study.pipelines.result import PipelineResult, variant_label
from study.pipelines.spec import (MODES, QUANTITY_METRICS, Accuracy, PipelineSpec, Style, Tolerance, absolute,
                                  chaotic, mode_quantities, relative)
from study.delta.trajectory import Trajectory

NAME = "simplified"

VARIANTS: dict[str, tuple[str, ...]] = {
    "orientation": mbs.ORIENTATIONS,
    "flarm": mbs.FLARMS,
    "position": POSITIONS,
    "solver": SOLVERS,
    "jacobian": mbs.JACOBIANS,
    "rod_mass": mbs_dynamics.ROD_MASS,
    # inverse first: the motion in, torques out; forward: driven by torques, the arm angles integrated
    # (study/pipelines/simplified/forward.py)
    "mode": MODES,
}

#: Unit roundoff of IEEE double: the relative error of a backward-stable solve is ~ EPS cond (Higham,
#: *Accuracy and Stability of Numerical Algorithms*, sec. 7.1), the roundoff part of the error estimate.
EPS = float(np.finfo(float).eps)

PLATFORM_ANGLES = slice(6 * mbs.PLATFORM + 3, 6 * mbs.PLATFORM + 6)


#: What the compiled block solver is written for (study.pipelines.simplified.compiled.SUPPORTED): the exact model.
BLOCK_SOLVES = {"orientation": "hybrid", "flarm": "spin", "position": "newton", "jacobian": "exact"}
#: What mode=forward integrates (study.pipelines.simplified.forward): the exact model with the block
#: solver's kernels and the reference's mass model (the rods lumped).
FORWARD_SOLVES = {**BLOCK_SOLVES, "solver": "block", "rod_mass": "lumped"}


def check_combination(variant: dict) -> None:
    """Refuse, in one line, a resolved variant the model does not define (the spec calls it on every
    resolve, so a sweep refuses before any work)."""
    if variant.get("mode") == "forward":
        other = {k: variant[k] for k, v in FORWARD_SOLVES.items() if variant[k] != v}
        if other:
            raise VariantError(f"pipeline {NAME!r}: mode=forward integrates the exact model only "
                               f"({variant_label(FORWARD_SOLVES)}), not {variant_label(other)}")
    if variant["jacobian"] == "heading-sign" and variant["orientation"] == "bryant123":
        raise VariantError(f"pipeline {NAME!r}: variant jacobian=heading-sign needs 3-1-3 forearms "
                           "(orientation hybrid or euler313), got orientation=bryant123")
    if variant["solver"] == "block":
        other = {k: variant[k] for k, v in BLOCK_SOLVES.items() if variant[k] != v}
        if other:
            given = variant_label(other)
            raise VariantError(f"pipeline {NAME!r}: solver=block (the default) solves only the exact model, not "
                               f"{given}; give solver=lu, lstsq or linsolve with it")


def _resolve(variant: dict | None) -> dict:
    """``variant`` with every key filled in (``SPEC.resolve``: defaults, unknown keys or values, and
    combinations the model does not define are a VariantError)."""
    return SPEC.resolve(variant)


def _model(robot: Robot, variant: dict, P0: np.ndarray | None = None) -> mbs.Model:
    """The model of ``variant`` (missing keys take their defaults; unknown keys or values: VariantError)."""
    variant = _resolve(variant)
    return mbs.build_model(robot, variant["orientation"], variant["flarm"], P0, variant["jacobian"])


def predicted_errors(model: mbs.Model, solution) -> dict:
    """First-order predicted errors of theta, omega and alpha per sample and chain, shape (n, 3) each
    (rad, rad/s, rad/s^2), from the solver's error estimates (``study.pipelines.simplified.solver``, module doc).

    The arm readout maps coordinate errors to arm errors linearly: |d theta| from dq, |d omega| from
    dqdot, |d alpha| from dqddot (the readout's own dependence on dq, dq x qdot, has no C_qd^-1 factor
    and is dominated where the estimate matters): keys ``theta``, ``omega``, ``alpha``. The accelerations
    also inherit the angle and rate errors through the quadratic velocity terms of the acceleration relation
    (|b_theta omega - v|^2 and omega^2 d.b_theta_theta over d.b_theta): first order, d alpha ~ omega^2
    d theta + 2 |omega| d omega per chain (measured at most 0.2 of that on fast paths near the boundary,
    where it dominates: a property test found the estimate without it 5 x short). Separately, the
    roundoff of the solves, EPS cond max |x| over the dependent rates (or accelerations) of the sample:
    ``omega_roundoff``, ``alpha_roundoff`` (n, 1). Under ``position=integrate`` dq is the drift.
    """
    from study.pipelines.simplified.compiled import arm_readout  # compiled, imported on use

    cond = np.where(np.isfinite(solution.cond), solution.cond, np.nan)[:, None]
    rates = np.max(np.abs(solution.qdot[:, mbs.DEPENDENT]), axis=1)[:, None]
    accelerations = np.max(np.abs(solution.qddot[:, mbs.DEPENDENT]), axis=1)[:, None]
    # the arm-rate readout (linear in its increment) of the three error estimates and of qdot itself, in one
    # compiled pass (the rotation of each arm evaluated once per sample for all four)
    increments = np.stack([solution.q_error, solution.qdot_error, solution.qddot_error, solution.qdot])
    theta_error, omega_error, qddot_readout, omega = np.abs(arm_readout(model, solution.q, increments))
    alpha_error = qddot_readout + omega**2 * theta_error + 2.0 * omega * omega_error
    return {"theta": theta_error, "omega": omega_error, "alpha": alpha_error,
            "omega_roundoff": EPS * cond * rates, "alpha_roundoff": EPS * cond * accelerations}


def run(robot: Robot, trajectory: Trajectory, variant: dict, options: Options | None = None) -> PipelineResult:
    """Positions, velocities and accelerations of the 66 coordinates along ``trajectory``; theta, omega and
    alpha (n, 3) from the arms.

    Extra series: ``platform_angles`` and ``platform_angle_rates`` (n, 3) (rad, rad/s: the platform's three
    orientation coordinates, the paper's Figure 5), ``iterations`` (n,) Newton iterations per sample,
    ``predicted_theta_error``, ``predicted_omega_error``, ``predicted_alpha_error`` (n, 3) (rad, rad/s,
    rad/s^2: the first-order error estimate of ``predicted_errors``, roundoff included, drift included
    under integrate), and under lstsq and linsolve ``linear_residual`` (n,) max |C_qd qdot_d + C_qi v|.

    Torques (a robot with a mass model, ``study.pipelines.simplified.dynamics``): ``tau`` (n, 3) N m from the driving
    multipliers mapped to the arms by virtual power, variant ``rod_mass`` (``lumped``: exact; ``ignored``: the
    rods' mass lost); extra ``predicted_tau_error`` (n, 3) N m and ``driving_force`` (n, 3) N.

    Status (the first that applies, README "Statuses"): ``non-finite`` (linsolve: an exact zero pivot
    divided by zero; the NaN / inf samples are kept as they are); ``inconsistent`` (lstsq or linsolve, a
    residual above ``inconsistent_tol``); ``not-converged`` (a sample missed tol_residual);
    ``singular-unguarded`` (linsolve, pivot rank < 63 or cond estimate above ``max_cond`` somewhere,
    solved anyway); ``rank-deficient`` (lstsq, C_qd rank < 63 somewhere, the system consistent);
    ``ill-conditioned`` (the predicted error times ``estimate_safety`` exceeds one of ``options``'
    abs_theta, _omega, _alpha, 1e-9 rad, 1e-8 rad/s, 1e-7 rad/s^2, or the predicted torque error
    exceeds rel_tau = 1e-6 of the chain's peak |tau|: near the workspace boundary or
    a singular geometry, where C_qd amplifies the Newton correction left over and roundoff); ``drift``
    (position=integrate: the constraint violation the explicit integration leaves exceeds tol_residual
    or its predicted effect exceeds the accuracy; drift and predicted arm-rate error in the message);
    ``ok`` otherwise, a promise of that accuracy. Under lu a singular C_qd or a failed Newton raises
    SolverError instead.

    ``mode=forward`` (``study.pipelines.simplified.forward.run_forward``, ``options`` a ``ForwardSettings``):
    driven by torques, theta, omega, alpha integrated from the path's start; tau is its input
    (``extra["tau_input"]``).
    """
    variant = _resolve(variant)
    if variant["mode"] == "forward":  # driven by torques (forward.py); options: its ForwardSettings
        from study.pipelines.simplified.forward import run_forward

        return run_forward(robot, trajectory, variant, options)
    options = Options() if options is None else options
    start = time.perf_counter()
    model = _model(robot, variant, trajectory.position[0])
    setup = time.perf_counter() - start
    label = variant_label(variant)
    remedies = ["solver=lstsq records the rank-deficient system"]
    if variant["orientation"] == "euler313":
        remedies.append("orientation=hybrid removes the platform's 3-1-3 singularity")
    if variant["flarm"] == "azimuth":
        remedies.append("flarm=azimuth leaves the forearm spins free (flarm=spin holds them)")
    # linsolve divides by an exactly zero pivot when it meets one: the non-finite numbers are the result,
    # reported in status and message, so numpy's floating-point warnings are silenced for it alone
    unguarded = variant["solver"] == "linsolve"
    quiet = {"divide": "ignore", "invalid": "ignore", "over": "ignore"} if unguarded else {}
    with np.errstate(**quiet):
        if variant["solver"] == "block":  # compiled block elimination (study.pipelines.simplified.compiled), imported on use;
            from study.pipelines.simplified import compiled  # it reads theta, omega, alpha in its own loop

            solution = compiled.solve_trajectory(model, trajectory, options, position=variant["position"],
                                                 label=label, hint="; ".join(remedies),
                                                 velocity_jacobian=robot.inertia is not None)
            start = time.perf_counter()
            theta, omega, alpha = solution.theta, solution.omega, solution.alpha
        else:
            solution = solve_trajectory(model, trajectory, options, solver=variant["solver"],
                                        position=variant["position"], label=label, hint="; ".join(remedies),
                                        velocity_jacobian=robot.inertia is not None)
            start = time.perf_counter()
            theta, omega = mbs.arm_angles(model, solution.q, solution.qdot)
            alpha = mbs.arm_accelerations(model, solution.q, solution.qdot, solution.qddot)
        torques = _torques(robot, model, variant, solution)
        seconds = solution.seconds + (time.perf_counter() - start)
        predicted = predicted_errors(model, solution)

    full = int(len(mbs.DEPENDENT))
    status, notes = "ok", []
    finite = np.all(np.isfinite(solution.qdot), axis=1) & np.all(np.isfinite(solution.q), axis=1)
    if unguarded and np.any((solution.rank < full) | (solution.cond > options.max_cond)):
        status = "singular-unguarded"
        # rank over the finite samples only (a factorization of NaN has no meaningful pivots)
        rank = solution.rank[finite].min() if np.any(finite) else solution.rank.min()
        notes.append(f"C_qd pivot rank down to {rank} of {full}, cond estimate up to "
                     f"{np.max(solution.cond):.3g}; solved by unguarded LU anyway (MATLAB linsolve)")
    elif np.any(solution.rank < full):
        status = "rank-deficient"
        notes.append(f"C_qd rank {solution.rank.min()} of {full} (cond up to {np.max(solution.cond):.3g}); "
                     "minimum-norm least squares")
    if solution.linear_residual is not None:
        # nanmax: under linsolve a zero pivot makes the later samples NaN (reported below)
        worst_linear = float(np.nanmax(solution.linear_residual))
        # under integrate the position residual is the drift (reported below), not an inconsistency
        worst_position = float(np.nanmax(solution.residual)) if variant["position"] == "newton" else 0.0
        if max(worst_linear, worst_position) > options.inconsistent_tol:
            status = "inconsistent"
            positions = f"{worst_position:.3g} (positions) and " if variant["position"] == "newton" else ""
            kind = "residual" if unguarded else "least-squares residual"
            notes.append(f"{kind} up to {positions}{worst_linear:.3g} (velocities)")
    if not np.all(solution.converged):
        # Precedence: an inconsistent system keeps its status (its samples stop at least-squares points);
        # otherwise a sample that missed tol_residual outranks a rank report.
        unconverged = int(np.sum(~solution.converged))
        if status == "inconsistent":
            notes.append(f"max |C| above tol_residual {options.tol_residual:g} at {unconverged} of "
                         f"{trajectory.n} samples (least-squares stationary points or max_iterations "
                         f"{options.max_iterations})")
        else:
            status = "not-converged"
            notes.append(f"Newton stopped without convergence at {unconverged} of {trajectory.n} samples "
                         f"(max |C| above tol_residual {options.tol_residual:g} after at most "
                         f"{options.max_iterations} iterations)")
    if not np.all(finite):
        first = int(np.argmin(finite))
        status = "non-finite"
        cause = " (exact zero pivot: cond inf)" if np.any(np.isinf(solution.cond[: first + 1])) else ""
        notes.append(f"non-finite coordinates or rates from t = {trajectory.t[first]:.4f} s (sample {first})"
                     f"{cause}: {int(np.sum(~finite))} of {trajectory.n} samples")
    # The status rule (README "Statuses"): ok promises options' accuracy. The roundoff part counts for
    # every variant; the part propagated from dq is the Newton correction left over under newton and the
    # drift under integrate, which has a status of its own.
    integrate = variant["position"] == "integrate"
    roundoff = {"theta": 0.0 * predicted["theta"], "omega": predicted["omega_roundoff"],
                "alpha": predicted["alpha_roundoff"]}
    totals = {"theta": predicted["theta"], "omega": predicted["omega"] + predicted["omega_roundoff"],
              "alpha": predicted["alpha"] + predicted["alpha_roundoff"]}
    if status == "ok":
        status, note = _accuracy_status(roundoff if integrate else totals, trajectory.t, solution.cond, options)
        notes += [note] if note else []
    if status == "ok" and torques is not None:
        # as for the kinematics: under integrate only the roundoff part here, the drift's part below
        status, note = _torque_status(torques.roundoff if integrate else torques.predicted_error, torques.tau,
                                      trajectory.t, solution.cond, options)
        notes += [note] if note else []
    if integrate:
        worst = float(np.nanmax(solution.residual))
        drifted = _accuracy_status(totals, trajectory.t, solution.cond, options)[0] != "ok" or (
            torques is not None and _torque_status(torques.predicted_error, torques.tau, trajectory.t,
                                                   solution.cond, options)[0] != "ok")
        if status == "ok" and (drifted or worst > options.tol_residual):
            status = "drift"
        notes.append(f"explicit integration, no position correction: drift up to {worst:.3g} (max |C|), "
                     f"predicted arm-rate error from it up to {float(np.nanmax(predicted['omega'])):.2g} rad/s")
    extra = {"platform_angles": solution.q[:, PLATFORM_ANGLES].copy(),
             "platform_angle_rates": solution.qdot[:, PLATFORM_ANGLES].copy(),
             "iterations": solution.iterations.copy(),
             "predicted_theta_error": predicted["theta"],
             "predicted_omega_error": predicted["omega"] + predicted["omega_roundoff"],
             "predicted_alpha_error": predicted["alpha"] + predicted["alpha_roundoff"]}
    if solution.linear_residual is not None:
        extra["linear_residual"] = solution.linear_residual
    if torques is not None:
        extra["predicted_tau_error"] = torques.predicted_error
        extra["driving_force"] = torques.driving_force
    return PipelineResult(NAME, dict(variant), trajectory.t, theta, omega,
                          solution.q[:, mbs.INDEPENDENT].copy(), solution.residual, cond=solution.cond,
                          rank=solution.rank, alpha=alpha, tau=None if torques is None else torques.tau,
                          status=status, message="; ".join(notes), setup_seconds=setup,
                          solve_seconds=seconds, options=options.to_dict(), extra=extra)


def _torques(robot: Robot, model: mbs.Model, variant: dict, solution) -> mbs_dynamics.TorqueSolution | None:
    """The arm torques of the kinematic solution (``study.pipelines.simplified.dynamics``), None for a robot without a mass
    model. The velocity Jacobians come from the solver's own factorization when it recorded them (a
    solver that does not is served by a fresh LU per sample)."""
    if robot.inertia is None:
        return None
    masses = mbs_dynamics.build_mass_model(model, robot.inertia, variant["rod_mass"])
    return mbs_dynamics.torques(model, masses, solution.q, solution.qdot, solution.qddot,
                                X=getattr(solution, "velocity_jacobian", None), cond=solution.cond,
                                qdot_error=solution.qdot_error, qddot_error=solution.qddot_error)


def _torque_status(predicted: np.ndarray, tau: np.ndarray, t: np.ndarray, cond: np.ndarray,
                   options: Options) -> tuple[str, str]:
    """``("ok", "")``, or ``("ill-conditioned", message)`` where estimate_safety times the predicted torque
    error ``predicted`` (n, 3) exceeds ``rel_tau`` times the chain's peak |tau| on the path (a NaN
    estimate or torque fails: nothing is promised where nothing is known)."""
    peak = np.max(np.abs(tau), axis=0)
    bad = ~(options.estimate_safety * predicted <= options.rel_tau * peak)
    if not bad.any():
        return "ok", ""
    k, i = (int(x) for x in np.argwhere(bad)[0])
    with np.errstate(invalid="ignore", divide="ignore"):
        worst = float(np.nanmax(predicted / np.where(peak > 0, peak, np.nan)))
    return "ill-conditioned", (
        f"predicted tau error up to {worst:.2g} of the chain's peak (first at t = {t[k]:.4f} s, chain {i + 1}, "
        f"cond {cond[k]:.3g}): the stated accuracy {options.rel_tau:g} of peak is not met")


def _accuracy_status(predicted: dict, t: np.ndarray, cond: np.ndarray, options: Options) -> tuple[str, str]:
    """``("ok", "")``, or ``("ill-conditioned", message)`` when a predicted error (n, 3) times
    ``options.estimate_safety`` exceeds the stated accuracy somewhere; the message names the first
    quantity and sample that fail."""
    limits = {"theta": (options.abs_theta, "rad"), "omega": (options.abs_omega, "rad/s"),
              "alpha": (options.abs_alpha, "rad/s^2")}
    for name, (limit, unit) in limits.items():
        # NaN (a non-finite estimate) counts as failing: nothing is promised where nothing is known
        bad = ~(options.estimate_safety * predicted[name] <= limit)
        if bad.any():
            k = int(np.argmax(bad.any(axis=1)))
            return "ill-conditioned", (
                f"predicted {name} error up to {float(np.nanmax(predicted[name])):.2g} {unit} (first at t = "
                f"{t[k]:.4f} s, cond {cond[k]:.3g}): the stated accuracy {limit:g} {unit} is not met")
    return "ok", ""


def describe(robot: Robot, variant: dict, options: Options | None = None) -> dict:
    """The model's own counts (the paper's Table 1), ranks from the SVD of C_q at home, and the structural
    pattern of C_q (the paper's Figure 8)."""
    options = Options() if options is None else options
    model = _model(robot, variant)
    C_q = mbs.full_jacobian(model, model.q0)
    n_rows = mbs.N_CONSTRAINTS
    rank, _ = svd_rank(C_q[:n_rows], options.rank_rtol)
    rank_qd, cond_qd = svd_rank(C_q[:n_rows][:, mbs.DEPENDENT], options.rank_rtol)
    rank_all, _ = svd_rank(C_q, options.rank_rtol)
    counts = model.constraint_counts
    structure = mbs.structural_pattern(model)
    return {
        "pipeline": NAME,
        "bodies": mbs.N_BODIES,
        "coordinates": mbs.N_COORDINATES,
        "joints": dict(model.joints),
        "constraints": counts,
        "constraint_rows": int(sum(counts.values())),
        "dof": mbs.N_COORDINATES - rank,
        "redundant": n_rows - rank,
        "rank_C_q_without_driving": rank,
        "rank_C_q": rank_all,
        "rank_C_qd": rank_qd,
        "cond_C_qd": cond_qd,
        "sequences": {"ground": model.sequences[0], "arms": model.sequences[1],
                      "forearms": model.sequences[4], "platform": model.sequences[mbs.PLATFORM]},
        "note": "counts from the model; ranks from the SVD of C_q at home "
                f"(singular values below {options.rank_rtol:g} s_max count as zero)",
        # the paper's Figure 8: every entry the assembly writes, as (row, column) pairs
        "jacobian_structure": {"shape": list(structure.shape),
                               "nonzeros": np.argwhere(structure).tolist()},
    }


def is_exact(variant: dict) -> bool:
    """The variants that solve the paper's model exactly (Newton at every sample, FLARM on the spin, a
    non-singular platform parameterization, the exact Jacobian); the others are the study's diagnostics."""
    return (variant["flarm"] == "spin" and variant["position"] == "newton"
            and variant["orientation"] != "euler313" and variant["jacobian"] == "exact")


def _accuracy(variant: dict) -> Accuracy | None:
    if variant.get("mode") == "forward":
        from study.pipelines.simplified.forward import FORWARD_ACCURACY

        return FORWARD_ACCURACY
    # what its status checks (Options.abs_* and rel_tau): the Newton tolerance 1e-11 gives ~5e-11
    # the torques within rel_tau of each chain's peak with the rods lumped (exact for this
    # mass model); rod_mass=ignored is the simplification the study measures, it states no torque accuracy
    o = Options()
    rel_tau = o.rel_tau if variant["rod_mass"] == "lumped" else None
    return Accuracy(abs_theta=o.abs_theta, abs_omega=o.abs_omega,
                    abs_alpha=o.abs_alpha, rel_tau=rel_tau) if is_exact(variant) else None


def _tolerances(variant: dict):
    # Exact variants: a decade below the stated accuracy (a real loss fails; a different iteration path
    # on another BLAS, of the order of the Newton tolerance, does not). Diagnostic variants deviate on
    # purpose, deterministically: relative 1e-6 (SVD least squares on a rank-deficient system is stable to
    # that, not to machine precision).
    # Torques (exact variants): 1e-7 N m and 1e-7 relative, a decade below the stated 1e-6 of peak (the
    # measured error is ~3e-11 of peak); under rod_mass=ignored the torque error is the rods' share (a few
    # % of peak, deterministic), compared relatively like the diagnostic variants.
    # flarm=azimuth solver=lstsq: Gauss-Newton on an inconsistent system (the azimuth FLARM contradicts the
    # loop) diverges on the cycle, chaotically: another OpenBLAS kernel moves its theta by 0.33 rad and its
    # tau by 25 N m. Only its status and the order of its errors reproduce (values at or below the
    # Newton's inconsistency threshold count as equal): two decades, as its platform angle (the platform
    # spins freely once it diverges) measured 556 rad on one machine and 15320 rad on another (1.44).
    if variant.get("mode") == "forward":
        # a fixed sequence of 2000 RK4 steps on the cycle (and 1000 of the estimate), compiled loops without
        # BLAS, deterministic but for where Newton stops below 1e-13 on another CPU (its own rounding, FMA):
        # ~1e-13 relative in M_r and h_r per evaluation, ~1e-13 rad and ~1e-12 rad/s at the end. The errors
        # themselves are 4.7e-10 rad, 3e-9 rad/s and 3.3e-8 rad/s^2 on the cycle: each tolerance is ~100 x
        # the roundoff and a fraction of the error it guards (a real change of the numerics moves those);
        # the residual max |C| sits anywhere below the Newton tolerance 1e-13
        return absolute(theta=1e-11, omega=1e-10, alpha=1e-9, residual=1e-12)
    if variant["flarm"] == "azimuth" and variant["solver"] == "lstsq":
        return chaotic(floor=Options().inconsistent_tol, decades=2.0)
    if variant["orientation"] == "euler313" and variant["solver"] == "linsolve":
        # MATLAB-style unguarded LU on the 3-1-3 angles' singular Jacobian (the paper's solver): the
        # solution's component along the null direction is rounding, so the platform-angle rates it
        # prints (20 to 2200 rad/s measured under two OpenBLAS kernels) and the sample where the first
        # exact zero pivot turns it non-finite (t = 0.002, 0.004, 0.005 s on three set-ups) reproduce in
        # order of magnitude only: three decades
        return chaotic(floor=1e-9, decades=3.0)
    if not is_exact(variant):
        return relative(1e-6, 1e-10)
    out = absolute(theta=1e-10, omega=1e-9, alpha=1e-8, tau=1e-7, residual=1e-10)
    if variant["rod_mass"] == "ignored":
        out.update({m: Tolerance(1e-9, 1e-6) for m in QUANTITY_METRICS["tau"]})
    return out



def _forward_options():
    from study.pipelines.simplified.forward import ForwardSettings  # with its compiled kernels: when asked for
    return ForwardSettings()


SPEC = PipelineSpec(
    name=NAME, run=run, describe=describe, variants=VARIANTS, label="simplified (ours)", colour="tab:blue",
    marker="o", styles={
        "flarm=azimuth,solver=lstsq": Style("tab:orange", "s"),
        "position=integrate,solver=lu": Style("tab:purple", "^"),
        "orientation=euler313,solver=lstsq": Style("tab:brown", "v"),
        "jacobian=heading-sign,position=integrate,solver=lu": Style("tab:pink", "D"),
        "orientation=euler313,solver=linsolve": Style("#000075", "P"),
        "orientation=euler313,position=integrate,solver=linsolve": Style("#9acd32", "*"),
        "jacobian=heading-sign,solver=lu": Style("#f032e6", "X"),
        "rod_mass=ignored": Style("#469990", "<"),
        "solver=lu": Style("#e6ab02", ">"),
        "mode=forward": Style("#4363d8", "h")},
    summary="the paper's simplified absolute-coordinate MBS model, our own solver",
    quantities=("theta", "omega", "alpha", "tau"),
    variant_quantities=mode_quantities(("theta", "omega", "alpha", "tau")), packages=("scipy",),
    sources=("study/pipelines/simplified", "study/delta/forward.py", "study/delta/dynamics.py"),
    accuracy=_accuracy, tolerances=_tolerances, check=check_combination,
    forward_options=_forward_options,
)
