"""Pipeline ``exudyn``: the paper's *typical* Delta model (Table 1, left column) built in Exudyn.

The model (options, bodies, joints, driving, masses) is built in ``model.py``; the step monitor (projections,
torques, the indicators of the honest status) is ``monitor.py``; this module is the face: ``run``,
``describe``, the stated accuracy and ``SPEC``.

Read-out (by body, from Exudyn sensors): theta_i from the arm body's rotation matrix (its local x axis
is the arm, its local y axis the joint axis e_t, so theta_i = atan2(-x.e_z, x.e_r)), omega_i = the arm
body's angular velocity . e_t, the platform = the platform body's position. ``residual`` per sample =
the larger of the loop-closure gap max_ij | |b_ij - c_ij| - Lf | (b_ij taken on the arm body, c_ij on
the platform body) and the platform's distance from the prescribed path (m).

"""

from __future__ import annotations

import time
from dataclasses import asdict

import exudyn as exu
import numpy as np

from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.errors import SolverError, VariantError
from study.pipelines.exudyn.forward import run_forward
from study.pipelines.exudyn.model import Options, build_model, equation_counts, quiet, simulation_settings
from study.pipelines.exudyn.monitor import StepMonitor, honest_status
from study.pipelines.result import PipelineResult
from study.pipelines.spec import MODES, SOLVER, Accuracy, PipelineSpec, Style, Tolerance, absolute, mode_quantities

VARIANTS: dict[str, tuple[str, ...]] = {
    # true first: the typical model of the paper's Table 1 (left column), the one Adams solved.
    "rods": ("true", "false"),
    # projected first: Exudyn's index-3 velocities projected onto its own velocity-level constraints after
    # every step (exact rates of the realised pose); raw: the generalized-alpha velocities as integrated.
    "velocity": ("projected", "raw"),
    # platform first: the platform centre prescribed along the path, the arms follow (theta, omega, alpha
    # are Exudyn's; torques by virtual power from the platform drive's reactions); arms: the arm angles
    # prescribed by the closed form, the platform free (its position is Exudyn's; torques from the arm
    # drives' reactions).
    "drive": ("platform", "arms"),
    # inverse first: the motion in, torques out; forward: the arms torque-driven, platform free (forward.py)
    "mode": MODES,
}

def _stored(mbs, sensor, n: int, t: np.ndarray) -> np.ndarray:
    """Values of a stored sensor, shape (n, m); SolverError unless it has exactly one row per sample."""
    data = np.asarray(mbs.GetSensorStoredData(sensor))
    if data.ndim != 2 or data.shape[0] != n or not np.allclose(data[:, 0], t, rtol=0.0, atol=1e-9):
        raise SolverError(f"exudyn: sensor {sensor} stored {data.shape[0] if data.ndim == 2 else 0} rows for "
                          f"{n} samples")
    return data[:, 1:]


def run(robot: Robot, trajectory: Trajectory, variant: dict,
        options: Options | None = None) -> PipelineResult:
    """Pipeline ``exudyn``: the typical model driven along ``trajectory``; theta, omega and alpha per sample.

    Parameters
    ----------
    variant : dict
        Resolved: ``rods`` (``true`` | ``false``), ``velocity`` (``projected`` | ``raw``) and ``drive``
        (``platform`` | ``arms``).

    Returns
    -------
    PipelineResult
        theta, omega, alpha (n, 3); ``platform`` (n, 3) the platform body's centre; with a mass model
        ``tau`` (n, 3) N m (projected: at the consistent states; raw: from Exudyn's multipliers) and
        ``extra['tau_integrator']``; without one ``tau`` is None.
    options : Options, optional
        None: the defaults.

    Raises
    ------
    SolverError
        Exudyn refused the model or a step did not converge (one line, Exudyn's own message).
    """
    options = options or Options()
    if variant.get("mode") == "forward":
        return run_forward(robot, trajectory, variant, options, options.forward, _accuracy(variant))
    rods = variant["rods"] == "true"
    projected = variant["velocity"] == "projected"
    n = trajectory.n
    if n < 2:
        raise SolverError("exudyn: the trajectory needs at least two samples (one time step)")
    with quiet():
        start = time.perf_counter()
        model = build_model(robot, trajectory, rods, options, drive=variant["drive"])
        settings = simulation_settings(options, trajectory)
        mbs = model.mbs
        monitor = StepMonitor(model, settings, trajectory, robot, options, projected)
        mbs.SetPreStepUserFunction(monitor.first_sample)
        mbs.SetPostStepUserFunction(monitor)
        solver = exu.MainSolverImplicitSecondOrder()
        setup_seconds = time.perf_counter() - start

        start = time.perf_counter()
        try:
            success = solver.SolveSystem(mbs, settings)
        except Exception as exc:  # Exudyn raises its own types (exudyn.SolverError, InternalError, ...)
            if monitor.error:
                raise SolverError(f"exudyn: {monitor.error}") from None
            text = str(exc).strip().splitlines()
            raise SolverError(f"exudyn: {text[0] if text else type(exc).__name__}") from None
        finally:
            # The user function holds the monitor, which holds the system: without this every case
            # kept its whole Exudyn system alive (~2.2 MiB per case).
            mbs.SetPostStepUserFunction(0)
            mbs.SetPreStepUserFunction(0)
        solve_seconds = time.perf_counter() - start
        if monitor.error:
            raise SolverError(f"exudyn: {monitor.error}")
        if not success:
            message = (solver.GetErrorString() or "time integration failed").splitlines()[0]
            raise SolverError(f"exudyn: {message} (t = {mbs.systemData.GetTime():.4f} s)")

    t = trajectory.t
    theta = np.empty((n, 3))
    omega = np.empty((n, 3))
    for i in range(3):
        x_arm = _stored(mbs, model.sensors["rotation", i], n, t).reshape(n, 3, 3)[:, :, 0]
        theta[:, i] = np.arctan2(-x_arm[:, 2], x_arm @ robot.e_r[i])
        omega[:, i] = _stored(mbs, model.sensors["angular_velocity", i], n, t) @ robot.e_t[i]
    platform = _stored(mbs, model.sensors["platform"], n, t)
    gap = np.zeros(n)
    for i in range(3):
        for j in range(2):
            b = _stored(mbs, model.sensors["tip", i, j], n, t)
            c = _stored(mbs, model.sensors["lower", i, j], n, t)
            gap = np.maximum(gap, np.abs(np.linalg.norm(b - c, axis=1) - robot.Lf))
    residual = np.maximum(gap, np.max(np.abs(platform - trajectory.position), axis=1))

    if projected:
        monitor.velocity_residual[0] = 0.0  # the loop-closure velocities of t_0 satisfy C_q qdot + C_t = 0
        worst = float(np.max(monitor.velocity_residual))
        if not worst <= options.projection_tolerance:
            raise SolverError(f"exudyn: velocity projection left |C_q qdot + C_t| = {worst:.3g} "
                              f"(tolerance {options.projection_tolerance:g}): constraint Jacobian rank-deficient "
                              "beyond the model's redundancy")
        alpha = monitor.alpha
        label = (f"velocities projected onto Exudyn's velocity-level constraints after each step (largest "
                 f"correction {np.max(monitor.correction[1:]):.3g}, left {worst:.3g}); alpha projected onto its "
                 "acceleration-level constraints (read-out)" + ("; torques from Exudyn's M, f and C_q at that "
                 "state (drive reactions by virtual power)" if monitor.torques else "") + "; raw in "
                 "extra['omega_integrator'], extra['alpha_integrator']" + (", extra['tau_integrator']"
                                                                          if monitor.torques else ""))
    else:
        alpha = monitor.alpha_integrator
        label = ("generalized-alpha (index 3) velocities and accelerations as integrated, no projection"
                 + ("; torques from Exudyn's drive multipliers" if monitor.torques else ""))
    status, message = honest_status(t, monitor, robot, options, projected)
    extra = {"omega_integrator": monitor.omega_integrator, "alpha_integrator": monitor.alpha_integrator,
             "velocity_correction": monitor.correction,
             "velocity_residual": monitor.velocity_residual,
             "acceleration_residual": monitor.acceleration_residual,
             "rate_amplification": monitor.amplification}
    tau = None
    if monitor.torques:
        tau = monitor.tau if projected else monitor.tau_integrator
        extra["tau_integrator"] = monitor.tau_integrator
        if not np.all(np.isfinite(tau)):
            raise SolverError("exudyn: non-finite actuator torques in the solution")
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(omega)) and np.all(np.isfinite(alpha))):
        raise SolverError("exudyn: non-finite arm angles, rates or accelerations in the solution")
    return PipelineResult("exudyn", dict(variant), t.copy(), theta, omega, platform, residual, alpha=alpha,
                          tau=tau, status=status, message=message or label, setup_seconds=setup_seconds,
                          solve_seconds=solve_seconds, options=asdict(options), extra=extra)


def describe(robot: Robot, variant: dict, options: Options | None = None) -> dict:
    """The Exudyn model's own counts at home, dof and redundancy from ``ComputeSystemDegreeOfFreedom``.

    ``dof``/``redundant`` are those of the driven model (platform or arms prescribed, variant ``drive``, as
    ``run`` solves it); ``mobility``/``mobility_redundant`` those of the free mechanism (nothing prescribed).
    """
    options = options or Options()
    rods = variant.get("rods", VARIANTS["rods"][0]) == "true"
    drive = variant.get("drive", VARIANTS["drive"][0])
    home = robot.home
    at_home = Trajectory(np.array([0.0, 1e-3]), np.stack([home, home]), np.zeros((2, 3)), np.zeros((2, 3)),
                         {"kind": "rest at home"})
    settings = simulation_settings(options, at_home)
    with quiet():
        driven = build_model(robot, at_home, rods, options, prescribe=True, drive=drive)
        free = build_model(robot, at_home, rods, options, prescribe=False)
        dof_driven = driven.mbs.ComputeSystemDegreeOfFreedom(settings, threshold=options.dof_threshold)
        dof_free = free.mbs.ComputeSystemDegreeOfFreedom(settings, threshold=options.dof_threshold)
        joints, constraints = equation_counts(driven)
    return {
        "pipeline": "exudyn",
        "bodies": 1 + len(driven.bodies),
        "coordinates": int(dof_driven["nODE2"]),
        "joints": joints,
        "constraints": constraints,
        "dof": int(dof_driven["degreeOfFreedom"]),
        "redundant": int(dof_driven["redundantConstraints"]),
        "mobility": int(dof_free["degreeOfFreedom"]),
        "mobility_redundant": int(dof_free["redundantConstraints"]),
        "engine": f"exudyn {exu.__version__}",
        "note": ("rigid bodies on Euler-parameter nodes (7 coordinates, 1 norm constraint each); "
                 + ("platform centre prescribed by 3 coordinate constraints" if drive == "platform" else
                    "arm angles prescribed by 3 generic joints (revolute + rotation offset)")
                 + "; dof/redundant by Exudyn's "
                 "ComputeSystemDegreeOfFreedom" + ("; without rods the dof are the 6 idle forearm spins"
                                                     if not rods else "")),
    }


#: What ``ok`` promises in mode=forward at ``ForwardSettings`` defaults (README.md: measured).
FORWARD_ACCURACY = Accuracy(abs_theta=1e-6, rel_omega=1e-5, rel_alpha=1e-3)


def _check(variant) -> None:
    """mode=forward has its own drive (arm torques, platform free) and integrates the velocities as they
    come: drive and velocity stay at their defaults there."""
    if variant.get("mode") == "forward" and (variant.get("drive") != "platform" or variant.get("velocity") != "projected"):
        raise VariantError("exudyn: mode=forward drives the arms by torques and does not project velocities; "
                           "leave drive and velocity at their defaults")


def _accuracy(variant: dict) -> Accuracy:
    if variant.get("mode") == "forward":
        return FORWARD_ACCURACY
    # What its indicator checks (Options.abs_theta, abs_omega, abs_alpha) with velocities and
    # accelerations projected; the raw generalized-alpha rates carry an O(dt^2) error and the raw
    # accelerations an O(dt) one: their status reports it against the same figures.
    # Torques are promised against the study's reference (its mass model with the rods) for the typical
    # model with rods only: without rods it is another mechanism (the difference is the rods' share).
    o = Options()
    rel_tau = o.rel_tau if variant["rods"] == "true" else None
    return Accuracy(abs_theta=o.abs_theta, abs_omega=o.abs_omega, abs_alpha=o.abs_alpha,
                    rel_tau=rel_tau)


def _tolerances(variant: dict):
    # Newton converged to a tolerance, not to roundoff: a decade below the stated accuracy.
    # Torques (N m, and of the chain's peak): measured ~6e-8 N m and ~4e-9 of peak, reproducible to
    # ~1e-11 N m between Newton settings; a decade below the stated 1e-6 of peaks of order 10 N m.
    if variant.get("mode") == "forward":
        # theta, omega: a fixed-step integration, deterministic to the Newton tolerance: a decade below the
        # figures. alpha: the integrator's own unknowns at the step ends, which reproduce only to where
        # Newton stopped (``_forward_alpha_tolerances``)
        return {**absolute(theta=1e-7, omega=1e-6, alpha=1e-4, tau=1e-7, residual=1e-9),
                **_forward_alpha_tolerances(Options())}
    if variant["velocity"] == "projected":
        return absolute(theta=1e-9, omega=1e-7, alpha=1e-6, tau=1e-7, residual=1e-9)
    return _raw_tolerances(Options())


def _generalized_alpha(o: Options) -> tuple[float, float, float]:
    """(beta, gamma, eps): generalized-alpha's (Chung-Hulbert) beta and gamma at the spectral radius, and
    the Newton's stopping tolerance eps on the position-level equations (m, rad)."""
    rho = o.spectral_radius
    alpha_m, alpha_f = (2.0 * rho - 1.0) / (rho + 1.0), rho / (rho + 1.0)
    gamma = 0.5 - alpha_m + alpha_f
    beta = 0.25 * (1.0 - alpha_m + alpha_f) ** 2
    return beta, gamma, max(o.newton_absolute_tolerance, o.newton_relative_tolerance)


def _forward_alpha_tolerances(o: Options) -> dict[str, Tolerance]:
    """mode=forward: the arm accelerations are the integrator's unknowns at the step ends, so (as the raw
    rates, ``_raw_tolerances``) they reproduce only to Newton's stopping tolerance moved to the
    accelerations, eps / (beta h^2) at the forward step h (``ForwardSettings.step``): ~0.09 rad/s^2 at
    6.25e-5 s. Measured: the cycle's largest alpha error, 0.196 rad/s^2 (at a kink of the torque), moved
    by 7.4e-3 rad/s^2 under another BLAS kernel (OPENBLAS_CORETYPE=Prescott) on one machine and by
    1.3e-4 on another, where theta and omega moved by < 1e-12 rad and 1e-9 rad/s."""
    beta, _, eps = _generalized_alpha(o)
    acceleration = eps / (beta * o.forward.step ** 2)
    return {"max_abs_alpha_error": Tolerance(acceleration, 1e-3, kind=SOLVER),
            "rel_max_alpha_error": Tolerance(acceleration, 1e-3, kind=SOLVER,
                                             of_case=lambda case: acceleration / case["peak_alpha"])}


def _raw_tolerances(o: Options) -> dict[str, Tolerance]:
    """velocity=raw: the rates, accelerations and multipliers are the integrator's own unknowns, where
    Newton stopped, so they reproduce only to its stopping tolerance (another CPU's Eigen kernels take
    another iteration path: measured 5e-5 rad/s^2 and 1.1e-4 N m between two machines). Newton stops at
    eps = max(newton_absolute_tolerance, newton_relative_tolerance) on the position-level equations (m,
    rad); generalized-alpha (Chung-Hulbert, beta and gamma of spectral_radius) moves a position error eps
    to the accelerations by 1/(beta h^2) and to the rates by gamma/(beta h), h the case's dt; a torque
    moves by the acceleration's error times the chain's effective inertia, bounded by peak_tau /
    peak_alpha. The O(h^2) and O(h) errors of the raw rates themselves are deterministic: relative 1e-3."""
    beta, gamma, eps = _generalized_alpha(o)

    def rate(case):
        return gamma * eps / (beta * case["dt"])

    def acceleration(case):
        return eps / (beta * case["dt"] ** 2)

    def torque(case):
        return acceleration(case) * case["peak_tau"] / case["peak_alpha"]

    per_case = {
        "max_abs_theta_error": lambda case: eps, "max_abs_omega_error": rate, "rms_omega_error": rate,
        "rel_max_omega_error": lambda case: rate(case) / case["peak_omega"],
        "max_abs_alpha_error": acceleration,
        "rel_max_alpha_error": lambda case: acceleration(case) / case["peak_alpha"],
        "max_abs_tau_error": torque, "rel_max_tau_error": lambda case: torque(case) / case["peak_tau"],
        "max_platform_error": lambda case: eps, "max_platform_angle": lambda case: eps,
        "max_residual": lambda case: eps,
    }
    return {m: Tolerance(eps, 1e-3, kind=SOLVER, of_case=f) for m, f in per_case.items()}


SPEC = PipelineSpec(
    name="exudyn", run=run, describe=describe, variants=VARIANTS, label="Exudyn (typical model)",
    marker="s", styles={"rods=false": Style("#ff9896", "o"), "velocity=raw": Style("#800000", "v"),
                        "mode=forward": Style("#ff4500", "P")},
    colour="tab:red", summary="the typical model with connecting rods, in Exudyn",
    quantities=("theta", "omega", "alpha", "tau"), packages=("exudyn",),
    variant_quantities=mode_quantities(("theta", "omega", "alpha", "tau")), check=_check,
    sources=("study/pipelines/exudyn", "study/delta/forward.py"),
    accuracy=_accuracy, tolerances=_tolerances,
    forward_options=Options,
)
