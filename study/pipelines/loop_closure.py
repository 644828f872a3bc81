"""The reference pipeline ``loop-closure``: the closed form of ``study.delta.kinematics`` (theta, omega,
alpha at every sample) and the reference torques of ``study.delta.dynamics`` (virtual power on those
kinematics), behind the one pipeline face.

Variant ``mode``: ``inverse`` (default) is the above; ``forward`` is the reference forward dynamics
(``study.delta.forward``): M(theta) alpha + h(theta, omega) = tau integrated by RK4 under the reference
torques along the path (its law evaluated at every stage time), from the path's start at its initial
rates. It returns theta, omega, alpha and the platform (forward kinematics) at the samples, to be compared
with the path's motion; tau is its input (kept in ``extra["tau_input"]``), not a result. Its status is
the step-halving estimate against its stated accuracy (``inaccurate`` above it, after at most
``ForwardOptions.max_halvings`` reruns at half the step).
"""

from __future__ import annotations

import time

import numpy as np

from study.delta.dynamics import reference_torques
from study.delta.kinematics import arm_accelerations, arm_rates, conditioning, forearm_vectors, inverse_kinematics
from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.pipelines.result import PipelineResult
from study.pipelines.spec import MODES, Accuracy, PipelineSpec, Style, absolute, mode_quantities

VARIANTS: dict[str, tuple[str, ...]] = {"mode": MODES}
#: What ``ok`` promises in forward mode: the integration error of RK4 at its default step (measured by its
#: own step halving: 2.9e-11 rad, 5.5e-11 of the peak rate, 1e-11 of the peak acceleration on the D3S-800's
#: 0.5 s cycle; 1.6e-14 rad on a 0.3 s cycloidal line).
FORWARD_ACCURACY = Accuracy(abs_theta=1e-10, rel_omega=1e-9, rel_alpha=1e-8)


#: What the reference promises: the fixed roundoff bounds, or, where larger, bounds that grow with the path's
#: cond(dtheta/dP) (``Accuracy.cond_scaled``). Measured against the same closed form evaluated in numpy's
#: 80-bit longdouble (tests/delta/test_loop_closure.py), on 300 seeded random lines from home ending 1e-1 to
#: 1e-9 m short of the boundary (cond 3.6 to 4.4e4), four laws: |dtheta| <= 0.98 eps cond,
#: |domega| <= 0.54 eps cond^2 peak|omega|, |dalpha| <= 0.22 eps cond^3 peak|alpha|, and (the torques of
#: the float64 dynamics on the float64 against the rounded 80-bit kinematics) |dtau| <= 0.15 eps cond^3
#: peak|tau|: each promise is about 4 times the worst measured. At cond 9e4 the fixed bounds were broken
#: (theta 1.5e-12, omega 2.5e-10, alpha 6e-7).
REFERENCE_ACCURACY = Accuracy(abs_theta=1e-12, abs_omega=1e-11, abs_alpha=1e-9, abs_tau=1e-9,
                              cond_scaled=(("theta", 4.0, 1.0), ("omega", 2.0, 2.0), ("alpha", 1.0, 3.0),
                                           ("tau", 1.0, 3.0)))


def run(robot: Robot, trajectory: Trajectory, variant: dict, options=None) -> PipelineResult:
    """Pipeline ``loop-closure``: theta, omega and alpha in closed form at every sample (no options), or
    (``mode=forward``) the reference forward dynamics under the reference torques (options: a
    ``study.delta.forward.ForwardOptions``)."""
    if variant.get("mode") == "forward":
        return run_forward(robot, trajectory, variant, options)
    start = time.perf_counter()
    P, v, a = trajectory.position, trajectory.velocity, trajectory.acceleration
    # Continuous in time: a chain whose arm passes theta = pi (pointing inward, far off axis) would jump
    # by 2 pi in (-pi, pi]; np.unwrap adds nothing anywhere else.
    theta = np.unwrap(inverse_kinematics(robot, P), axis=0)
    omega = arm_rates(robot, P, theta, v)
    alpha = arm_accelerations(robot, P, theta, omega, v, a)
    # Loop-closure gap: forearm length error of the closed-form pose (roundoff only).
    residual = np.max(np.abs(np.linalg.norm(forearm_vectors(robot, P, theta), axis=-1) - robot.Lf), axis=-1)
    tau, extra = None, {}
    if robot.inertia is not None:
        # The reference torques of the mass model (study.delta.dynamics: virtual power on these kinematics),
        # with their gravity, inertia and velocity terms for the report's shares.
        torques = reference_torques(robot, P, v, a, theta, omega, alpha)
        tau = torques.tau
        extra = {f"tau_{term}": getattr(torques, term) for term in ("gravity", "inertia", "velocity")}
    elapsed = time.perf_counter() - start
    # The promise on this path: the bounds of REFERENCE_ACCURACY at the path's largest condition number.
    with np.errstate(all="ignore"):
        cond = float(np.max(conditioning(robot, P, theta)[0])) if len(P) else 1.0
    peaks = {"omega": omega, "alpha": alpha, "tau": tau}
    promise = {q: np.asarray(REFERENCE_ACCURACY.bound(q, cond, None if q == "theta" else
                                                       np.max(np.abs(peaks[q]), axis=0))).tolist()
               for q in ("theta", "omega", "alpha", "tau") if q == "theta" or peaks[q] is not None}
    return PipelineResult("loop-closure", dict(variant), trajectory.t, theta, omega, P.copy(), residual,
                          alpha=alpha, tau=tau, solve_seconds=elapsed, extra=extra,
                          options={"max_cond": cond, "promise": promise})


def run_forward(robot: Robot, trajectory: Trajectory, variant: dict, options=None) -> PipelineResult:
    """``loop-closure:mode=forward``: the reference forward dynamics driven by the reference torques."""
    from dataclasses import replace

    from study.delta.forward import ForwardOptions, estimate_status, forward_along

    start = time.perf_counter()
    options = options if options is not None else ForwardOptions()
    evaluations = 0
    for halving in range(options.max_halvings + 1):
        # a violent path (a 2 ms rest-to-rest move) needs a finer step than the default: halve it while the
        # estimate says the stated accuracy is missed (RK4 only; DOP853 has its tolerances)
        run = forward_along(robot, trajectory, options)
        evaluations += run.n_evaluations
        what = (f"RK4 step halving (step {run.options.get('max_step', options.step):.3g} s)"
                if options.method == "rk4" else f"{options.method} at rtol {options.rtol:g}")
        status, message = estimate_status(run.error_theta, run.error_omega, run.error_alpha, run.omega,
                                          run.alpha, FORWARD_ACCURACY, what)
        if status != "inaccurate" or options.method != "rk4" or not options.estimate:
            break
        if halving < options.max_halvings:
            options = replace(options, step=0.5 * run.options["max_step"])  # half the step it took
    elapsed = time.perf_counter() - start
    # The loop-closure gap of the integrated states (the platform by forward kinematics): roundoff.
    residual = np.max(np.abs(np.linalg.norm(forearm_vectors(robot, run.P, run.theta), axis=-1) - robot.Lf),
                      axis=-1)
    extra = {"tau_input": run.tau, "error_theta": run.error_theta, "error_omega": run.error_omega,
             "error_alpha": run.error_alpha, "energy_error": run.energy_error}
    return PipelineResult("loop-closure", dict(variant), trajectory.t, run.theta, run.omega, run.P, residual,
                          alpha=run.alpha, tau=None, status=status, message=message, solve_seconds=elapsed,
                          options={**run.options, "n_evaluations": evaluations, "halvings": halving},
                          extra=extra)


def describe(robot: Robot, variant: dict) -> dict:
    """Counts of the minimal-coordinate model: three loop-closure equations in three arm angles."""
    return {"pipeline": "loop-closure", "bodies": None, "coordinates": 3,
            "joints": {}, "constraints": {"loop_closure": 3}, "dof": 3, "redundant": 0,
            "note": "closed form: one loop-closure equation per chain, tangent half-angle solution"}



def _forward_options():
    from study.delta.forward import ForwardOptions  # with its compiled kernels: only when asked for
    return ForwardOptions()


SPEC = PipelineSpec(
    name="loop-closure", run=run, describe=describe, variants=VARIANTS, label="loop closure", colour="black",
    # the reference is drawn black and dashed, no marker; its forward dynamics in a colour of its own
    marker="", styles={"mode=forward": Style("#483d8b", "")},
    summary="closed-form inverse kinematics and velocity Jacobian (the reference); mode=forward: the "
            "reference forward dynamics under the reference torques", reference=True,
    quantities=("theta", "omega", "alpha", "tau"),
    variant_quantities=mode_quantities(("theta", "omega", "alpha", "tau")),
    sources=("study/pipelines/loop_closure.py", "study/delta/kinematics.py", "study/delta/dynamics.py",
             "study/delta/forward.py"),
    # inverse: closed forms evaluated in floating point, roundoff that grows with the path's condition
    # (REFERENCE_ACCURACY); forward: FORWARD_ACCURACY
    accuracy=lambda variant: FORWARD_ACCURACY if variant.get("mode") == "forward" else REFERENCE_ACCURACY,
    # inverse: it agrees with itself exactly; the tolerances only absorb roundoff of another BLAS or CPU
    # (alpha of order 10-100 rad/s^2 and tau of order 10 N m carry a few 1e-14 relative). forward: a fixed
    # sequence of RK4 steps, deterministic but ~1e4 steps of roundoff (errors of ~1e-11 rad themselves)
    tolerances=lambda variant: (absolute(theta=1e-12, omega=1e-10, alpha=1e-8, tau=1e-10, residual=1e-12)
                                if variant.get("mode") == "forward" else
                                absolute(theta=1e-12, omega=1e-11, alpha=1e-10, tau=1e-10, residual=1e-12)),
    forward_options=_forward_options,
)
