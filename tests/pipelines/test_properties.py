"""Property tests: on random valid geometries and random reachable paths, every exact pipeline agrees
with the loop closure within its stated accuracy, refuses with a one-line StudyError, or reports a non-ok
status. Never status ``ok`` with a wrong number.

Geometries: each length of the D3S-800 scaled by an independent factor in [0.6, 1.6], kept where ``Robot``
accepts it (home reachable, Lr < 2 r, d1 < d2 < Lf). Paths: from home, a random direction (plan 0-360 deg,
elevation -85-85 deg), a constant-speed line or a cycloidal rest-to-rest line, 3-25 samples at 1 ms; paths the
loop closure refuses are filtered out (they are not the question here).

Profiles (registered in ``tests/conftest.py``): ``default`` (few examples, derandomized, for ``make test``)
and ``long`` (``pytest tests/pipelines/test_properties.py --hypothesis-profile=long``). Failing examples found by a
long run are kept below as explicit ``@example`` regression cases.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, assume, event, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from study.errors import ParameterError, StudyError, UnreachableError  # noqa: E402
from study.delta.kinematics import (arm_accelerations, arm_rates, check_reachable, discriminant,  # noqa: E402
                                inverse_kinematics)
from study.delta.robot import LENGTH_KEYS, load_robot  # noqa: E402
from study.pipelines import get_spec, pipeline_names, run_pipeline  # noqa: E402
from study.delta.trajectory import LAWS, Trajectory, direction  # noqa: E402
from study.delta.trajectory import line as trajectory_line  # noqa: E402

BASE = load_robot()
#: The pipelines that state an accuracy for their default variant (the exact ones).
DT = 1e-3
SCALE = st.floats(min_value=0.6, max_value=1.6, allow_nan=False)


def scaled_robot(scales: tuple[float, ...]):
    """The D3S-800 with length k scaled by ``scales[k]`` (LENGTH_KEYS order); None when Robot refuses it."""
    try:
        return replace(BASE, name="scaled", **{k: getattr(BASE, k) * s for k, s in zip(LENGTH_KEYS, scales)})
    except ParameterError:
        return None


def line(robot, law: str, plan_deg: float, elevation_deg: float, speed: float, samples: int) -> Trajectory:
    """A straight line from home (``study.delta.trajectory.line``): constant speed, or cycloidal rest-to-rest over
    the same distance, ``samples`` samples at DT."""
    duration = DT * (samples - 1)
    return trajectory_line(robot, law, math.radians(plan_deg), math.radians(elevation_deg), speed=speed,
                           distance=speed * duration, duration=duration, dt=DT)


def violations(name: str, result, theta_ref: np.ndarray, omega_ref: np.ndarray,
               alpha_ref: np.ndarray | None = None) -> list[str]:
    """What an ``ok`` result breaks of its pipeline's stated accuracy (empty: it keeps its word)."""
    accuracy = get_spec(name).stated_accuracy(result.variant)
    assert accuracy is not None, f"{name}'s default variant states no accuracy"
    out = []
    d_theta = float(np.max(np.abs(result.theta - theta_ref)))
    d_omega = np.max(np.abs(result.omega - omega_ref), axis=0)
    if not np.all(np.isfinite(result.theta)) or not np.all(np.isfinite(result.omega)):
        out.append("non-finite theta or omega")
    if accuracy.abs_theta is not None and not d_theta <= accuracy.abs_theta:
        out.append(f"|dtheta| = {d_theta:.3g} rad > {accuracy.abs_theta:g}")
    if accuracy.abs_omega is not None and not d_omega.max() <= accuracy.abs_omega:
        out.append(f"|domega| = {d_omega.max():.3g} rad/s > {accuracy.abs_omega:g}")
    if accuracy.rel_omega is not None:
        peak = np.max(np.abs(omega_ref), axis=0)
        rel = np.max(d_omega / np.maximum(peak, np.finfo(float).tiny))
        if not rel <= accuracy.rel_omega:
            out.append(f"|domega| / peak = {rel:.3g} > {accuracy.rel_omega:g}")
    if alpha_ref is not None and result.alpha is not None:
        d_alpha = np.max(np.abs(result.alpha - alpha_ref), axis=0)
        if accuracy.abs_alpha is not None and not d_alpha.max() <= accuracy.abs_alpha:
            out.append(f"|dalpha| = {d_alpha.max():.3g} rad/s^2 > {accuracy.abs_alpha:g}")
        if accuracy.rel_alpha is not None:
            peak = np.max(np.abs(alpha_ref), axis=0)
            rel = np.max(d_alpha / np.maximum(peak, np.finfo(float).tiny))
            if not rel <= accuracy.rel_alpha:
                out.append(f"|dalpha| / peak = {rel:.3g} > {accuracy.rel_alpha:g}")
    return out


def keeps_its_word(name, variant, scales, law, plan, elevation, speed, samples):
    """The property for one pipeline and variant on a random line: within its stated accuracy in theta,
    omega and alpha against the closed form, or refused in one line, or a non-ok status in one line."""
    robot = scaled_robot(scales)
    assume(robot is not None)
    trajectory = line(robot, law, plan, elevation, speed, samples)
    try:
        check_reachable(robot, trajectory)
    except UnreachableError:
        assume(False)
    P, V, A = trajectory.position, trajectory.velocity, trajectory.acceleration
    theta = inverse_kinematics(robot, P)
    omega = arm_rates(robot, P, theta, V)
    alpha = arm_accelerations(robot, P, theta, omega, V, A)
    try:
        result = run_pipeline(name, robot, trajectory, variant)
    except StudyError as exc:  # a refusal is allowed, in one line
        assert "\n" not in str(exc)
        event(f"{name} {variant} refused")
        return
    if result.status != "ok":
        assert "\n" not in result.message
        event(f"{name} {variant} status {result.status}")
        return
    broken = violations(name, result, theta, omega, alpha)
    assert not broken, f"{name} {variant} ok outside its stated accuracy: {'; '.join(broken)}"


def check_pipeline(name, scales, law, plan, elevation, speed, samples):
    """The property for one pipeline: agree within the stated accuracy, or refuse in one line, or say so."""
    robot = scaled_robot(scales)
    assume(robot is not None)
    trajectory = line(robot, law, plan, elevation, speed, samples)
    try:
        check_reachable(robot, trajectory)
    except UnreachableError:
        assume(False)
    theta_ref = inverse_kinematics(robot, trajectory.position)
    omega_ref = arm_rates(robot, trajectory.position, theta_ref, trajectory.velocity)
    lengths = {k: getattr(robot, k) for k in LENGTH_KEYS}
    try:
        result = run_pipeline(name, robot, trajectory)
    except StudyError as exc:  # a refusal is allowed, in one line
        event(f"{name} refused ({type(exc).__name__})")
        assert "\n" not in str(exc), f"{name} refused in more than one line: {exc!r}"
        return
    if result.status != "ok":  # a non-ok status is the pipeline's own warning: allowed
        event(f"{name} status {result.status}")
        return
    event(f"{name} ok: compared with the loop closure")
    broken = violations(name, result, theta_ref, omega_ref)
    assert not broken, (f"{name} returned status ok outside its stated accuracy ({'; '.join(broken)}) on "
                        f"lengths {lengths} m, path {trajectory.label}, {samples} samples")


PATHS = dict(scales=st.tuples(*[SCALE] * len(LENGTH_KEYS)), law=st.sampled_from(["constant", "cycloidal"]),
             plan=st.floats(0.0, 360.0), elevation=st.floats(-85.0, 85.0), speed=st.floats(0.01, 2.0),
             samples=st.integers(3, 25))
SETTINGS = settings(deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
#: The paper's geometry and direction on the shortest path: the unscaled robot must pass.
PAPER = dict(scales=(1.0,) * 7, law="constant", plan=45.0, elevation=45.0, speed=0.8, samples=3)


@SETTINGS
@given(**PATHS)
@example(**PAPER)
def test_simplified_keeps_its_word(scales, law, plan, elevation, speed, samples):
    check_pipeline("simplified", scales, law, plan, elevation, speed, samples)


@SETTINGS
@given(**PATHS)
@example(**PAPER)
def test_exudyn_keeps_its_word(scales, law, plan, elevation, speed, samples):
    check_pipeline("exudyn", scales, law, plan, elevation, speed, samples)


# Findings of this property, kept as regression examples: each was a silent wrong number or a
# two-line refusal before the MuJoCo pipeline computed its own accuracy indicator (its status now says
# 'inaccurate' where the figure is not met), drove the platform with an exact feed-forward on accelerating
# paths, and wrote valid inertias for every geometry.
MUJOCO_FINDINGS = [
    # 1. status ok, |dtheta| = 2.5e-3 rad (stated 1e-5) and |domega| / peak = 6.9e-2 (stated 1e-3): the
    #    paper's robot and direction on a cycloidal rest-to-rest line (25 samples; 251 samples, 0.25 s at a
    #    peak 14 m/s^2: 2.6e-3 rad and 6.7e-3). Every accelerating path of a long run broke the figure.
    #    Cause: the feed-forward push m a(t) leaves the realised platform 0.57 mm off the path (the chains'
    #    reactions), and theta is exact for the realised platform (2e-7 rad) but not for the path.
    dict(scales=(1.0,) * 7, law="cycloidal", plan=45.0, elevation=45.0, speed=0.8, samples=25),
    # 2. status ok, |domega| / peak = 2.3e-3 on a constant-speed line along +x: chain 3 (alpha 270 deg) barely
    #    moves (peak 6.2e-6 rad/s) and its absolute error 1.4e-8 rad/s is 2.3e-3 of that peak: the relative
    #    figure has no floor for a chain at rest.
    dict(scales=(1.0,) * 7, law="constant", plan=0.0, elevation=0.0, speed=0.03125, samples=3),
    # 3. a refusal in two lines: "MuJoCo refused the generated MJCF: Error: inertia must satisfy A + B >= C;
    #    use 'balanceinertia' to fix\nElement name 'platform', id 17, line 130" (about half of a long run's
    #    scaled geometries are refused so; the desktop robot too, at 'upper_rod1').
    dict(scales=(1.2234897555375004, 1.376683114342298, 1.2130033010530403, 1.5172977047909026,
                 0.6395928766642028, 1.1285892632600216, 1.0593358828854038),
         law="constant", plan=230.878140890175, elevation=59.947582541711654, speed=1.1899526260275253, samples=4),
]


@SETTINGS
@given(**PATHS)
@example(**MUJOCO_FINDINGS[0])
@example(**MUJOCO_FINDINGS[1])
@example(**MUJOCO_FINDINGS[2])
def test_mujoco_keeps_its_word(scales, law, plan, elevation, speed, samples):
    check_pipeline("mujoco", scales, law, plan, elevation, speed, samples)


# ---- the status rule near the workspace boundary ----------------------------------------------------

def boundary_distance(robot, u: np.ndarray) -> float:
    """How far from home along the unit vector ``u`` the first chain loses its loop (bisection on the
    loop-closure discriminant, to 1e-13 m)."""
    lo, hi = 0.0, 4.0 * (robot.L + robot.Lf)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if np.all(discriminant(robot, robot.home + mid * u) > 0.0):
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13:
            break
    return lo


def check_near_boundary(name, plan, elevation, gap_exponent, samples):
    """A constant-speed line from home that ends 10^-gap_exponent m short of the boundary: the pipeline
    keeps its stated accuracy, or says it does not (non-ok status), or refuses in one line."""
    robot = BASE
    u = direction(math.radians(plan), math.radians(elevation))
    length = boundary_distance(robot, u) - 10.0 ** -gap_exponent
    assume(length > 1e-3)
    t = DT * np.arange(samples)
    speed = length / t[-1]
    trajectory = Trajectory(t, robot.home + (speed * t)[:, None] * u, np.broadcast_to(speed * u, (samples, 3)).copy(),
                            np.zeros((samples, 3)), {"kind": "near-boundary", "gap": 10.0 ** -gap_exponent})
    theta_ref = inverse_kinematics(robot, trajectory.position)
    omega_ref = arm_rates(robot, trajectory.position, theta_ref, trajectory.velocity)
    alpha_ref = arm_accelerations(robot, trajectory.position, theta_ref, omega_ref, trajectory.velocity,
                                  trajectory.acceleration)
    try:
        result = run_pipeline(name, robot, trajectory)
    except StudyError as exc:
        event(f"{name} refused ({type(exc).__name__})")
        assert "\n" not in str(exc), f"{name} refused in more than one line: {exc!r}"
        return
    if result.status != "ok":
        event(f"{name} status {result.status}")
        return
    event(f"{name} ok near the boundary")
    broken = violations(name, result, theta_ref, omega_ref, alpha_ref)
    assert not broken, (f"{name} returned status ok outside its stated accuracy ({'; '.join(broken)}) on a line "
                        f"from home at plan {plan} deg, elevation {elevation} deg ending "
                        f"{10.0 ** -gap_exponent:.3g} m short of the boundary, {samples} samples")


NEAR = dict(plan=st.floats(0.0, 360.0), elevation=st.floats(-60.0, 60.0), gap_exponent=st.floats(1.0, 9.0),
            samples=st.integers(4, 12))
#: The regression example's direction, ending 1e-8 m short of the boundary.
NEAR_EXAMPLE = dict(plan=224.24, elevation=41.1, gap_exponent=8.0, samples=6)


@pytest.mark.parametrize("name", ["simplified", "exudyn", "mujoco"])
def test_near_the_boundary_ok_keeps_its_word(name):
    @SETTINGS
    @given(**NEAR)
    @example(**NEAR_EXAMPLE)
    def prop(plan, elevation, gap_exponent, samples):
        check_near_boundary(name, plan, elevation, gap_exponent, samples)
    prop()


# ---- the branch case above the base plane, kept as a regression example ------------------------------

@pytest.mark.parametrize("name", ["simplified", "exudyn", "mujoco"])
def test_the_branch_case_above_the_base_plane(name):
    """Above the base plane, far off axis, an implementation that picks the knee by 'outside the
    cylinder through the base joints' takes the other root (theta jumps to about -theta). The closed form
    keeps the elbow-out branch (study.delta.kinematics.branch_indicator > 0); every exact pipeline, assembled
    from it, must agree with it there within its stated accuracy, or refuse, or say so. The start
    (0, 0.8, 0.01) m is above the base plane with two arms at -154 deg."""
    from study.delta.trajectory import PathSpec
    trajectory = PathSpec(start=(0.0, 0.8, 0.01), plan=0.0, elevation=-30.0, law="cycloidal", distance=0.02,
                          duration=0.05).trajectory(BASE)
    theta_ref = inverse_kinematics(BASE, trajectory.position)
    from study.delta.kinematics import branch_indicator
    assert np.all(branch_indicator(BASE, trajectory.position, theta_ref) > 0)
    omega_ref = arm_rates(BASE, trajectory.position, theta_ref, trajectory.velocity)
    alpha_ref = arm_accelerations(BASE, trajectory.position, theta_ref, omega_ref, trajectory.velocity,
                                  trajectory.acceleration)
    try:
        result = run_pipeline(name, BASE, trajectory)
    except StudyError as exc:
        assert "\n" not in str(exc)
        return
    if result.status == "ok":
        # theta compared modulo 2 pi (an arm beyond -pi is the same pose)
        result.theta = theta_ref + np.angle(np.exp(1j * (result.theta - theta_ref)))
        assert not violations(name, result, theta_ref, omega_ref, alpha_ref)


# ---- every pipeline and variant, random starts, all laws, lines ending near the boundary ------------

def _variants(name: str) -> list[dict]:
    """Every combination of the variant values of pipeline ``name``."""
    import itertools
    spec = get_spec(name)
    keys = list(spec.variants)
    return [dict(zip(keys, values)) for values in itertools.product(*(spec.variants[k] for k in keys))]


#: Every built-in pipeline with every combination of its variant values.
PIPELINES = tuple(pipeline_names())
CHOICES = {name: _variants(name) for name in PIPELINES}


def _reachable_starts(robot, points_per_reach: int = 12) -> np.ndarray:
    """The reachable points of the robot library's workspace grid (about 1e3 for the D3S-800)."""
    from study.delta.library import workspace_grid
    points, mask, _ = workspace_grid(robot, points_per_reach)
    return points[mask]


STARTS = _reachable_starts(BASE)
#: Examples of the all-pipelines property per profile: a few in ``make test`` (seconds), the long
#: profile's own count (300) in ``make property``.
ANYWHERE_DEFAULT_EXAMPLES = 6


def _exit_distance(robot, start: np.ndarray, u: np.ndarray) -> float:
    """Distance from ``start`` along ``u`` to where the robot library first calls the line unreachable:
    a march in 5 mm steps to the first unreachable point, then bisection to 1e-13 m."""
    from study.delta.library import reachable_mask
    step, s = 5e-3, 0.0
    while s < 4.0 and reachable_mask(robot, start + (s + step) * u):
        s += step
    lo, hi = s, s + step
    while hi - lo > 1e-13:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if reachable_mask(robot, start + mid * u) else (lo, mid)
    return lo


def _reference_torques(robot, trajectory, theta, omega, alpha):
    from study.delta.dynamics import reference_torques
    if robot.inertia is None:
        return None
    return reference_torques(robot, trajectory.position, trajectory.velocity, trajectory.acceleration, theta,
                             omega, alpha).tau


def _extended_reference(robot, trajectory):
    """The closed form in numpy's extended longdouble: the reference of the reference."""
    P, v, a = (np.asarray(x, dtype=np.longdouble) for x in (trajectory.position, trajectory.velocity,
                                                           trajectory.acceleration))
    theta = inverse_kinematics(robot, P)
    omega = arm_rates(robot, P, theta, v)
    alpha = arm_accelerations(robot, P, theta, omega, v, a)
    return tuple(np.asarray(x, dtype=float) for x in (theta, omega, alpha)), (theta, omega, alpha)


def promise_violations(name: str, result, reference: dict, cond: float) -> list[str]:
    """What an ``ok`` result breaks of its stated accuracy, quantity by quantity (theta, omega, alpha, tau),
    each against ``reference[q]`` (n, 3); the bound is ``Accuracy.bound`` at the path's ``cond``."""
    accuracy = get_spec(name).stated_accuracy(result.variant)
    out = []
    for quantity in ("theta", "omega", "alpha", "tau"):
        ours, ref = getattr(result, quantity), reference.get(quantity)
        if ours is None or ref is None or accuracy is None:
            continue
        if not np.all(np.isfinite(ours)):
            out.append(f"non-finite {quantity}")
            continue
        error = np.max(np.abs(ours - ref).astype(float), axis=0)
        peak = np.max(np.abs(ref).astype(float), axis=0)
        bound = accuracy.bound(quantity, cond, peak)
        if bound is not None and not np.all(error <= bound):
            i = int(np.argmax(error / np.maximum(bound, np.finfo(float).tiny)))
            out.append(f"|d{quantity}| = {error[i]:.3g} on chain {i + 1} > {np.broadcast_to(bound, (3,))[i]:.3g} "
                       f"(peak {peak[i]:.3g})")
    return out


def check_choice(pipeline, variant_index, start_index, start_offset, plan, elevation, law, gap_exponent, samples):
    """One (pipeline, variant) on a line from a random reachable start that ends 10^-gap_exponent m short
    of the boundary: ok within the promise for every quantity it returns, or a non-ok status, or a one-line
    refusal."""
    name, variant = pipeline, CHOICES[pipeline][variant_index % len(CHOICES[pipeline])]
    robot = BASE
    # a grid point moved by up to a third of the grid spacing (still reachable: checked below)
    start = STARTS[start_index] + (np.asarray(start_offset) - 0.5) * 0.06
    u = direction(math.radians(plan), math.radians(elevation))
    length = _exit_distance(robot, start, u) - 10.0 ** -gap_exponent
    assume(length > 1e-3)
    duration = DT * (samples - 1)
    trajectory = trajectory_line(robot, law, math.radians(plan), math.radians(elevation), speed=length / duration,
                                 distance=length, duration=duration, dt=DT, start=start)
    try:
        conditioning = check_reachable(robot, trajectory)
    except UnreachableError:
        assume(False)
    (theta, omega, alpha), extended = _extended_reference(robot, trajectory)
    if name == "loop-closure":
        # the reference against its own extended-precision evaluation (the torques: the float64 dynamics
        # on the rounded extended kinematics)
        reference = {"theta": extended[0], "omega": extended[1], "alpha": extended[2],
                     "tau": _reference_torques(robot, trajectory, theta, omega, alpha)}
    else:
        reference = {"theta": theta, "omega": omega, "alpha": alpha,
                     "tau": _reference_torques(robot, trajectory, theta, omega, alpha)}
    try:
        result = run_pipeline(name, robot, trajectory, variant)
    except StudyError as exc:
        event(f"{name} refused ({type(exc).__name__})")
        assert "\n" not in str(exc), f"{name} {variant} refused in more than one line: {exc!r}"
        return
    if result.status != "ok":
        event(f"{name} status {result.status}")
        assert "\n" not in result.message
        return
    event(f"{name} ok: compared")
    broken = promise_violations(name, result, reference, conditioning.max_cond)
    assert not broken, (f"{name} {variant} said ok beyond its promise ({'; '.join(broken)}) on a {law} line from "
                        f"{start.tolist()} at plan {plan} deg, elevation {elevation} deg, ending "
                        f"{10.0 ** -gap_exponent:.3g} m short of the boundary, {samples} samples, "
                        f"cond {conditioning.max_cond:.3g}")


ANYWHERE = dict(pipeline=st.sampled_from(PIPELINES), variant_index=st.integers(0, 1000), start_index=st.integers(0, len(STARTS) - 1),
                start_offset=st.tuples(*[st.floats(0.0, 1.0)] * 3), plan=st.floats(0.0, 360.0),
                elevation=st.floats(-85.0, 85.0), law=st.sampled_from(LAWS), gap_exponent=st.floats(1.0, 9.0),
                samples=st.integers(4, 12))


#: A start far from home (the grid point nearest (0.2, 0.2, -0.56) m, where Gauss-Newton straight from home
#: put an arm on its other branch) on a trapezoid line ending 0.1 m short of the boundary (cond < 30).
FAR_FROM_HOME = dict(start_index=int(np.argmin(np.linalg.norm(STARTS - [0.2, 0.2, -0.56], axis=1))),
                     start_offset=(0.5, 0.5, 0.5), plan=225.0, elevation=-45.0, law="trapezoid", gap_exponent=1.0,
                     samples=8)


@settings(SETTINGS, max_examples=300 if settings().max_examples >= 300 else ANYWHERE_DEFAULT_EXAMPLES)
@given(**ANYWHERE)
# Found by the long run: projected's warm start on this fast line (0.16 m in 3 ms) landed arm 2 whole turns
# away (theta 16 pi off the closed form, the same pose) and said ok; the hinge angle is now taken within
# pi of the last sample's.
@example(pipeline="mujoco", variant_index=4, start_index=3, start_offset=(1.0, 0.0, 1.0), plan=285.0,
         elevation=0.0, law="poly4567", gap_exponent=1.75, samples=4)
@example(pipeline="mujoco", variant_index=5, **FAR_FROM_HOME)  # method=projected, drive=arms
@example(pipeline="mujoco", variant_index=4, **FAR_FROM_HOME)  # method=projected, drive=platform
def test_every_pipeline_and_variant_keeps_its_word_anywhere(pipeline, variant_index, start_index, start_offset,
                                                            plan, elevation, law, gap_exponent, samples):
    check_choice(pipeline, variant_index, start_index, start_offset, plan, elevation, law, gap_exponent, samples)
