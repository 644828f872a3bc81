"""The closed form of the Delta: inverse kinematics of the Delta and its velocity Jacobian.

Each chain closes one loop: the forearm vector between the arm tip b_i and the chain's lower-joint
midpoint has constant length Lf (the +/- Lr/2 offsets of the paired forearms cancel, see
``study.delta.robot``). With u = P.e_r + r cos(delta) - R, w = P.e_t, z = P.e_z the loop-closure equation of
chain i is

    (L cos(theta) - u)^2 + w^2 + (L sin(theta) + z)^2 = Lf^2
    <=>  A cos(theta) + B sin(theta) + C = 0,   A = -2 L u,  B = 2 L z,  C = L^2 + u^2 + w^2 + z^2 - Lf^2,

solved by the tangent half-angle s = tan(theta/2): (C - A) s^2 + 2 B s + (C + A) = 0, D = A^2 + B^2 - C^2.

The branch, defined geometrically. The left side f(theta) = A cos + B sin + C is |d|^2 - Lf^2
for the forearm vector d = b_i - c_i (c_i = P + r cos(delta) e_r the lower-joint midpoint), so
f'(theta) = 2 d . db/dtheta. Its two roots have f' = -sqrt(D) and +sqrt(D): they meet only where D = 0,
with arm and forearm aligned in the chain plane (the workspace boundary). The **elbow-out** branch is the
root with

    d . db/dtheta = -sqrt(D) / 2 < 0   <=>   ((b_i - a_i) x (c_i - a_i)) . e_t,i > 0,

the second form because ((b - a) x (c - a)) . e_t = -d . db/dtheta: seen along the arm axis e_t, the
knee b_i lies on the same side of the line from the arm joint a_i to c_i as at home (theta = 0). It is
s = (-B - sqrt(D)) / (C - A), evaluated as s = (C + A) / (sqrt(D) - B) (the product of the roots), which
avoids the cancellation near home where C + A -> 0. Along any path inside the workspace this root is
continuous (the roots never meet there), so no sample can jump branch; a path can change branch only
through D = 0, and ``check_reachable`` refuses that at the samples and between them. The other rule one
might take, "the knee farther from the base axis" (outside the cylinder through the base joints), is not a
branch: at z = 0 the two knees mirror about the horizontal line a_i -> c_i and are equally far from the
axis, so that rule switches root there, inside the workspace, and theta jumps from theta to -theta (by
90 deg for chains 2 and 3 on the vertical line x = 0.7 cos 30 deg, y = 0.7 sin 30 deg m through z = 0,
where this root moves by at most 1.5e-3 rad per 0.5 mm); that is the "inner knee above the base plane"
case.

Velocities follow from differentiating the constant forearm length: with d = b_i - (P + r cos(delta) e_r)
the forearm vector and db/dtheta = L (-sin(theta) e_r - cos(theta) e_z),
    d . (db/dtheta omega - v) = 0   =>   omega = (d . v) / (d . db/dtheta).

Once more for the accelerations (``arm_accelerations``), and the conditioning of the velocity problem
along a path (``conditioning``, ``check_reachable``): see those functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from study.errors import UnreachableError
from study.delta.robot import E_Z, Robot
from study.delta.trajectory import Trajectory

#: Smallest |d . db/dtheta| / (L Lf) accepted: below it the forearm is (nearly) aligned with the arm's
#: motion direction, the velocity Jacobian is singular and the pose is the workspace boundary.
SINGULAR_TOLERANCE = 1e-6
#: Flag (status ``ill-conditioned``) every pipeline result on a path whose velocity problem has a
#: condition number kappa (``PathConditioning``) above this. Measured (D3S-800): the report's paths
#: (constant law, 0.8 m/s, 0.25 s from home, plan 0..355 every 5 deg at elevation 45 and 0..345 every 15
#: at 0/20/45/70; the cycloidal 0.2 m lines; the pick-and-place cycle in 12 directions) have kappa <= 3.3,
#: home 2.6. On lines ending 1e-2 .. 1e-8 m inside the boundary (three directions) kappa rises as ~ 1/sqrt
#: of the gap, from 13 to 2.4e5, and the simplified model's rate error stays below tol_residual * kappa^2
#: relative to the peak rate (tol_residual = 1e-11: a position error of the tolerance is amplified by kappa
#: into the pose, and once more into the rates). At kappa = 30 that bound is 1e-8 of the peak rate (measured
#: below 1e-9 up to kappa 43). MuJoCo's soft constraints met their stated 1e-3 of the peak rate on every
#: measured path below 30 (worst 6.4e-4 at kappa 13), missed it on 2 of the 3 between 40 and 90 and on every
#: one above 90 (3.5e-3 .. 99 %; the near-boundary path at plan 224.24 has kappa 1.5e3, MuJoCo 93 % off).
#: 30 is 9 times the report's worst path, so no report path is flagged.
COND_FLAG = 30.0
#: Refuse (UnreachableError) a path with kappa above this: there tol_residual * kappa^2 = 0.1, so no
#: pipeline but the closed form itself (whose own error is ~ 1e-16 kappa) can be compared to one digit.
#: The near-singular geometry with a forearm 1e-12 m longer than the home's horizontal gap has kappa
#: 3.4e5 at home (refused); with 1e-9 m, 1.1e4 (flagged; the simplified model is 0.35 % off there).
COND_LIMIT = 1e5


def _real(x) -> np.ndarray:
    """``x`` as a float array: float64, or numpy's extended ``longdouble`` when given one (the closed form
    then runs in extended precision, the reference for its own roundoff; tests/delta/test_loop_closure.py)."""
    x = np.asarray(x)
    return x if x.dtype == np.longdouble else np.asarray(x, dtype=float)


def _loop_coefficients(robot: Robot, P: np.ndarray):
    """A, B, C of the loop-closure equation, each shape (..., 3) for P shape (..., 3)."""
    P = _real(P)
    u = P @ robot.e_r.T + robot.r_eff - robot.R
    w = P @ robot.e_t.T
    z = P[..., 2:3]
    A = -2.0 * robot.L * u
    B = 2.0 * robot.L * np.broadcast_to(z, u.shape)
    C = robot.L**2 + u**2 + w**2 + z**2 - robot.Lf**2
    return A, B, C


def discriminant(robot: Robot, P: np.ndarray) -> np.ndarray:
    """D = A^2 + B^2 - C^2 per chain, shape (..., 3): negative where chain i cannot reach P."""
    A, B, C = _loop_coefficients(robot, P)
    return A**2 + B**2 - C**2


def inverse_kinematics(robot: Robot, P: np.ndarray) -> np.ndarray:
    """Arm angles theta (rad), in (-pi, pi], of the elbow-out branch (d . db/dtheta < 0, see the module
    docstring) for platform centre(s) P.

    Parameters
    ----------
    P : array_like, shape (..., 3)
        Platform centre (m).

    Returns
    -------
    theta : ndarray, shape (..., 3)
        NaN for a chain that cannot reach (use ``check_reachable`` first to get an error instead).
    """
    A, B, C = _loop_coefficients(robot, P)
    D = A**2 + B**2 - C**2
    with np.errstate(invalid="ignore"):
        s = (C + A) / (np.sqrt(D) - B)
    return 2.0 * np.arctan(s)


def branch_indicator(robot: Robot, P: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """sigma_i = ((b_i - a_i) x (c_i - a_i)) . e_t,i / (L Lf) = -d_i . db_i/dtheta / (L Lf), shape (..., 3).

    Positive on the elbow-out branch, zero where arm and forearm are aligned (the workspace boundary),
    negative on the other branch; its magnitude is the cosine of the angle between the forearm and the arm
    tip's direction of motion.
    """
    J_theta, _ = arm_rate_jacobian(robot, P, theta)
    return -J_theta / (robot.L * robot.Lf)


def forearm_vectors(robot: Robot, P: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """d_i = b_i - (P + r cos(delta) e_r,i), shape (..., 3, 3) [.., chain, xyz] (m)."""
    P = _real(P)
    theta = _real(theta)
    tip = robot.a + robot.L * (np.cos(theta)[..., None] * robot.e_r - np.sin(theta)[..., None] * E_Z)
    return tip - (P[..., None, :] + robot.r_eff * robot.e_r)


def arm_rate_jacobian(robot: Robot, P: np.ndarray, theta: np.ndarray):
    """The velocity relation J_theta omega = J_P v, per chain.

    Returns
    -------
    J_theta : ndarray, shape (..., 3)
        d . db/dtheta (m^2/rad).
    J_P : ndarray, shape (..., 3, 3)
        Row i is d_i (m), so that omega_i = (d_i . v) / J_theta_i.
    """
    theta = _real(theta)
    d = forearm_vectors(robot, P, theta)
    db = robot.L * (-np.sin(theta)[..., None] * robot.e_r - np.cos(theta)[..., None] * E_Z)
    return np.einsum("...ij,...ij->...i", d, db), d


def arm_rates(robot: Robot, P: np.ndarray, theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """omega = dtheta/dt (rad/s), shape (..., 3), for platform velocity v (..., 3) (m/s)."""
    J_theta, J_P = arm_rate_jacobian(robot, P, theta)
    return np.einsum("...ij,...j->...i", J_P, _real(v)) / J_theta


def arm_accelerations(robot: Robot, P: np.ndarray, theta: np.ndarray, omega: np.ndarray, v: np.ndarray,
                      a: np.ndarray) -> np.ndarray:
    """alpha = d omega / dt (rad/s^2), shape (..., 3), in closed form.

    Derivation. The forearm vector of chain i, d = b(theta) - P - r cos(delta) e_r with
    b(theta) = a_i + L (cos(theta) e_r - sin(theta) e_z), keeps its length: d . d = Lf^2. Once
    differentiated, d . d' = 0 with d' = b_theta omega - v (b_theta = db/dtheta = L (-sin e_r - cos e_z)),
    which is the velocity relation of ``arm_rates``. Differentiated again,

        d' . d' + d . d'' = 0,   d'' = b_thetatheta omega^2 + b_theta alpha - a,
        b_thetatheta = d2b/dtheta2 = -L (cos(theta) e_r - sin(theta) e_z) = -(b - a_i),

    so that, with the same denominator d . b_theta as the rates,

        alpha = (d . a - |b_theta omega - v|^2 - omega^2 d . b_thetatheta) / (d . b_theta).

    The first term is the platform acceleration seen by the chain, the other two the velocity-product
    (centripetal) terms of the loop; all three are exact, no iteration.

    Parameters
    ----------
    P : array_like, shape (..., 3)
        Platform centre (m).
    theta, omega : array_like, shape (..., 3)
        Arm angles (rad) and rates (rad/s) of the same samples (``inverse_kinematics``, ``arm_rates``).
    v, a : array_like, shape (..., 3)
        Platform velocity (m/s) and acceleration (m/s^2).
    """
    theta = _real(theta)
    omega = _real(omega)
    v = _real(v)
    a = _real(a)
    d = forearm_vectors(robot, P, theta)
    cos, sin = np.cos(theta)[..., None], np.sin(theta)[..., None]
    b_theta = robot.L * (-sin * robot.e_r - cos * E_Z)
    b_thetatheta = -robot.L * (cos * robot.e_r - sin * E_Z)
    d_dot = b_theta * omega[..., None] - v[..., None, :]
    dot = lambda x, y: np.einsum("...ij,...ij->...i", x, y)  # noqa: E731 (per-chain dot product)
    numerator = (np.einsum("...ij,...j->...i", d, a) - dot(d_dot, d_dot) - omega**2 * dot(d, b_thetatheta))
    return numerator / dot(d, b_theta)


def forward_kinematics(robot: Robot, theta: np.ndarray) -> np.ndarray:
    """Platform centre P for arm angles theta (3,) rad: the lower intersection of three spheres.

    Each chain puts the point P + r cos(delta) e_r,i on a sphere of radius Lf about its arm tip, so P lies
    on spheres of radius Lf about the centres k_i = b_i - r cos(delta) e_r,i. Subtracting the sphere
    equations pairwise leaves a line; the root with the smaller z is the working (downward) assembly.
    """
    theta = _real(theta)
    k = robot.arm_tips(theta) - robot.r_eff * robot.e_r
    # |P - k_i|^2 = Lf^2 for i = 0, 1, 2  ->  2 (k_i - k_0) . P = |k_i|^2 - |k_0|^2, i = 1, 2
    M = 2.0 * (k[1:] - k[0])
    rhs = np.sum(k[1:] ** 2, axis=1) - np.sum(k[0] ** 2)
    # The line of solutions: P = p0 + s n, with n normal to both rows of M.
    n = np.cross(M[0], M[1])
    n /= np.linalg.norm(n)
    p0 = np.linalg.lstsq(M, rhs, rcond=None)[0]
    # |p0 + s n - k_0|^2 = Lf^2
    g = p0 - k[0]
    b = g @ n
    c = g @ g - robot.Lf**2
    disc = b * b - c
    if disc < 0:
        raise UnreachableError(f"no assembly for theta = {np.degrees(theta).round(4).tolist()} deg")
    roots = (-b - np.sqrt(disc), -b + np.sqrt(disc))
    candidates = [p0 + s * n for s in roots]
    return min(candidates, key=lambda p: p[2])


def format_point(P: np.ndarray) -> str:
    """``x, y, z`` of a point for a one-line message: 4 decimals (0.1 mm), or 4 digits when huge."""
    return ", ".join(f"{x:.4f}" if abs(x) < 1e6 else f"{x:.4g}" for x in P)


@dataclass(frozen=True)
class PathConditioning:
    """How well posed the velocity problem is along a path (``check_reachable``'s result).

    The velocity Jacobian J = dtheta/dP (row i = d_i / (d_i . db_i/dtheta), 1/m) is made dimensionless as
    J* = L J (rad of arm per arm length of platform travel). The 2-norm condition number
    kappa = |J*|_2 |J*^-1|_2 = s_max / s_min of its singular values does not depend on that scale; kappa
    bounds the relative error of omega = J v for a relative error of v or of J, and grows without bound at
    either kind of singularity: the workspace boundary (one chain's forearm normal to its arm tip's motion,
    d_i . db_i/dtheta -> 0, a row of J* blows up) and the direct singularity (the forearms coplanar, J_P
    singular, the platform free to move with the arms held).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times (s).
    cond : ndarray, shape (n,)
        kappa per sample (inf at an exactly singular pose).
    max_cond : float
        Largest kappa on the path; ``at_index``, ``at_t`` (s) and ``at_P`` (3,) (m) say where.
    serial_margin : float
        Smallest |d_i . db_i/dtheta| / (|d_i| L) over samples and chains: the cosine of the angle between a
        forearm and its arm tip's direction of motion (1 far from, 0 at the workspace boundary), reached at
        chain ``serial_chain`` (1..3), time ``serial_t`` (s).
    parallel_margin : float
        Smallest singular value of the matrix of unit forearm directions over the samples (0 when the
        three forearms are coplanar: the direct singularity; at most 1), at time ``parallel_t`` (s).
    cond_flag, cond_limit : float
        The limits applied (``COND_FLAG``, ``COND_LIMIT``).
    """

    t: np.ndarray
    cond: np.ndarray
    max_cond: float
    at_index: int
    at_t: float
    at_P: np.ndarray
    serial_margin: float
    serial_chain: int
    serial_t: float
    parallel_margin: float
    parallel_t: float
    cond_flag: float
    cond_limit: float

    @property
    def flagged(self) -> bool:
        """True when a pipeline result on this path must carry the status ``ill-conditioned``."""
        return not self.max_cond <= self.cond_flag

    @property
    def message(self) -> str:
        """One line for a flagged path (empty otherwise)."""
        if not self.flagged:
            return ""
        point = format_point(self.at_P)
        return (f"ill-conditioned path: cond(dtheta/dP) = {self.max_cond:.3g} > {self.cond_flag:g} at "
                f"t = {self.at_t:.4f} s, P = ({point}) m (chain {self.serial_chain} nearest the workspace "
                f"boundary, margin {self.serial_margin:.2g}); stated accuracies do not hold")

    def to_dict(self) -> dict:
        """The scalars, for manifests and metrics (no per-sample arrays)."""
        return {"max_cond": self.max_cond, "at_t": self.at_t, "at_P": self.at_P.tolist(),
                "serial_margin": self.serial_margin, "serial_chain": self.serial_chain,
                "serial_t": self.serial_t, "parallel_margin": self.parallel_margin,
                "parallel_t": self.parallel_t, "cond_flag": self.cond_flag, "cond_limit": self.cond_limit,
                "flagged": self.flagged}


def velocity_jacobian(robot: Robot, P: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """J = dtheta/dP, shape (..., 3, 3) (rad/m): omega = J v. Row i is d_i / (d_i . db_i/dtheta)."""
    J_theta, J_P = arm_rate_jacobian(robot, P, theta)
    return J_P / J_theta[..., None]


def conditioning(robot: Robot, P: np.ndarray, theta: np.ndarray):
    """Per-sample conditioning of the velocity problem (see ``PathConditioning``).

    Parameters
    ----------
    P, theta : array_like, shape (n, 3)
        Platform centres (m) and their arm angles (rad).

    Returns
    -------
    cond : ndarray, shape (n,)
        2-norm condition number of J* = L dtheta/dP (inf where singular).
    serial : ndarray, shape (n, 3)
        |d_i . db_i/dtheta| / (|d_i| L) per chain.
    parallel : ndarray, shape (n,)
        Smallest singular value of the unit forearm directions d_i / |d_i|.
    """
    J_theta, d = arm_rate_jacobian(robot, P, theta)
    length = np.linalg.norm(d, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        serial = np.abs(J_theta) / (length * robot.L)
        J = robot.L * d / J_theta[..., None]
        finite = np.isfinite(J).all(axis=(-2, -1))
        s = np.linalg.svd(np.where(finite[..., None, None], J, 0.0), compute_uv=False)
        cond = np.where(finite & (s[..., -1] > 0), s[..., 0] / s[..., -1], np.inf)
        parallel = np.linalg.svd(d / length[..., None], compute_uv=False)[..., -1]
    return cond, serial, parallel


#: Reasons a point is unreachable (``reachability``), in the order they are tested.
UNREACHABLE_REASONS = ("", "cannot reach it", "is at a singular pose (forearm along arm motion)",
                       "is above the base plane (z >= 0)",
                       "is in the other assembly mode (det[d_1 d_2 d_3] of the forearms has not its sign at home)")


def _home_mode(robot: Robot) -> float:
    """Sign of det[d_1 d_2 d_3] at home (the working assembly mode)."""
    home = robot.home
    return float(np.sign(np.linalg.det(forearm_vectors(robot, home, inverse_kinematics(robot, home)))))


def reachability(robot: Robot, P: np.ndarray):
    """The one rule of what the platform centre can reach, per point (the robot library's workspace and
    every command's refusal use it).

    Reachable: every chain closes its loop (D > 0, theta finite), no chain is at an inverse singularity
    (|d . db/dtheta| >= ``SINGULAR_TOLERANCE`` L Lf), the point is below the base plane (z < 0, where the
    elbow-out branch is the working one), and the platform is in the working assembly mode: det[d_1 d_2
    d_3] of the three forearm vectors has the sign it has at home (it vanishes where the forearms are
    coplanar, the direct singularity).

    Parameters
    ----------
    P : array_like, shape (..., 3)

    Returns
    -------
    reason : ndarray of int, shape (...)
        0 where reachable, else the index into ``UNREACHABLE_REASONS`` of the first criterion that fails.
    chain : ndarray of int, shape (...)
        The chain (1..3) a per-chain reason names (1 for the others).
    theta : ndarray, shape (..., 3)
        The elbow-out arm angles (NaN where a chain cannot reach).
    J_theta : ndarray, shape (..., 3)
        d . db/dtheta per chain.
    """
    P = _real(P)
    with np.errstate(all="ignore"):
        D = discriminant(robot, P)
        theta = inverse_kinematics(robot, P)
        J_theta, d = arm_rate_jacobian(robot, P, theta)
        far = ~np.isfinite(D) | (D <= 0.0) | ~np.isfinite(theta)
        singular = ~far & ~(np.abs(J_theta) >= SINGULAR_TOLERANCE * robot.L * robot.Lf)
        finite = np.all(np.isfinite(d), axis=(-2, -1))
        det = np.linalg.det(np.where(finite[..., None, None], d, 0.0))
        mode = np.sign(det) == _home_mode(robot)
    chain_bad = far | singular
    reason = np.zeros(P.shape[:-1], dtype=int)
    first = np.argmax(chain_bad, axis=-1)
    reason = np.where(np.take_along_axis(far, first[..., None], -1)[..., 0] & chain_bad.any(axis=-1), 1,
                      np.where(chain_bad.any(axis=-1), 2, 0))
    reason = np.where((reason == 0) & ~(P[..., 2] < 0.0), 3, reason)
    reason = np.where((reason == 0) & ~mode, 4, reason)
    return reason, first + 1, theta, J_theta


def _check_between_samples(robot: Robot, trajectory: Trajectory) -> None:
    """Refuse a path that leaves the workspace between two reachable samples (and would change branch).

    The midpoint of each sample interval is estimated by the cubic Hermite interpolant of the samples'
    positions and velocities, P_mid = (P_k + P_k+1) / 2 + (v_k - v_k+1) h / 8 (exact for cubic motion), and
    must be reachable too. An excursion shorter than about half an interval can still slip through.
    """
    P, v, t = trajectory.position, trajectory.velocity, trajectory.t
    h = np.diff(t)[:, None]
    with np.errstate(all="ignore"):
        mid = 0.5 * (P[1:] + P[:-1]) + (v[:-1] - v[1:]) * h / 8.0
        D = discriminant(robot, mid)
        bad = ~(D > 0.0)
    if bad.any():
        k, i = np.argwhere(bad)[0]
        raise UnreachableError(
            f"path leaves the workspace between t = {t[k]:.4f} and {t[k + 1]:.4f} s, near P = "
            f"({format_point(mid[k])}) m: chain {i + 1} passes its aligned arm-forearm pose (a branch change)")


def check_reachable(robot: Robot, trajectory: Trajectory, cond_limit: float | None = None,
                    cond_flag: float | None = None) -> PathConditioning:
    """Refuse a trajectory that leaves the workspace or is too ill-conditioned; else its conditioning.

    Raises UnreachableError naming the first sample (t, P, chain) that ``reachability`` refuses (a chain
    cannot close its loop, the velocity Jacobian is singular, the point is above the base plane or in the
    other assembly mode: the robot library's workspace rule), between two samples where the
    path's interpolated midpoint is unreachable (a branch change), or where the condition number
    of the velocity problem exceeds ``cond_limit`` (default ``COND_LIMIT``).

    Returns
    -------
    PathConditioning
        Per-sample condition and the margins; ``flagged`` when it exceeds ``cond_flag`` (default
        ``COND_FLAG``): a pipeline result on this path must then carry the status ``ill-conditioned``.
    """
    cond_limit = COND_LIMIT if cond_limit is None else float(cond_limit)
    cond_flag = COND_FLAG if cond_flag is None else float(cond_flag)
    P = trajectory.position
    t = trajectory.t
    # Non-finite or absurdly large positions give a one-line refusal, not RuntimeWarnings (reachability).
    reason, chain, theta, _ = reachability(robot, P)
    if reason.any():
        k = int(np.argmax(reason > 0))
        point = format_point(P[k])
        where = f"chain {chain[k]} " if reason[k] in (1, 2) else "the platform "
        raise UnreachableError(f"path leaves the workspace at t = {t[k]:.4f} s, P = ({point}) m: "
                               f"{where}{UNREACHABLE_REASONS[reason[k]]}")
    if len(t) > 1:
        _check_between_samples(robot, trajectory)
    cond, serial, parallel = conditioning(robot, P, theta)
    over = ~(cond <= cond_limit)
    if over.any():
        k = int(np.argmax(over))
        i = int(np.argmin(serial[k]))
        point = format_point(P[k])
        raise UnreachableError(
            f"path too ill-conditioned at t = {t[k]:.4f} s, P = ({point}) m: cond(dtheta/dP) = {cond[k]:.3g} "
            f"> {cond_limit:g} (chain {i + 1} nearest the workspace boundary, margin {serial[k, i]:.2g}; "
            f"forearm coplanarity margin {parallel[k]:.2g})")
    k = int(np.argmax(cond))
    ks, i = np.unravel_index(int(np.argmin(serial)), serial.shape)
    kp = int(np.argmin(parallel))
    return PathConditioning(t=t, cond=cond, max_cond=float(cond[k]), at_index=k, at_t=float(t[k]),
                            at_P=P[k].copy(), serial_margin=float(serial[ks, i]), serial_chain=int(i) + 1,
                            serial_t=float(t[ks]), parallel_margin=float(parallel[kp]),
                            parallel_t=float(t[kp]), cond_flag=cond_flag, cond_limit=cond_limit)
