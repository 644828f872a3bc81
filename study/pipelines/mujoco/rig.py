"""The slide-driven rig of pipeline ``mujoco`` (``drive=platform``): build, assemble, indicator, run.

Two models (variant ``drive``), both from ``study.pipelines.mujoco.mjcf``:

- ``drive=platform`` (default): the slide-driven kinematic rig (committed as
  ``models/mujoco/d3s800_rig.xml``): gravity off, nominal inertias, the platform on three slides, driven
  along the path. It is the default because it is the pipeline's kinematic check and needs no masses (a
  robot file without ``[inertia]`` runs), and the committed baseline is its. It computes no torques.
- ``drive=arms``: the robot with its masses (committed as ``models/mujoco/d3s800.xml``): the
  mass model of ``robot.inertia`` as explicit inertials, gravity on, a free platform, the arms actuated
  at their hinges. It computes ``tau`` (below, "drive=arms").

The rig (``drive=platform``) is a kinematic tree -- arm hinges, forearm ball joints, connecting-rod
hinges, a platform on three slides -- whose loops are closed by ``<equality><connect>``. MuJoCo knows no
kinematic driving, so the platform is made heavy (``ModelSettings.platform_mass``) and pushed along the
path by a feed-forward force on its slides, starting from the path's own position and velocity; the
passive chains follow through the connects.

Feed-forward: each slide has an actuator with integrator dynamics (force = act, d act/dt = ctrl), so
over the sample interval [t_k, t_k+1] of length h the force is linear in time, m (a_k + c_k (t - t_k)),
integrated by MuJoCo's own integrator. With act = m a_k and c_k = 2 (dv_k / h - a_k) / h
(dv_k = v_k+1 - v_k), the platform's free motion has the path's velocity at every sample exactly and
its acceleration a_k at the sample (where ``alpha`` is read); the position error of one interval is
O(h^4 a''), so O(h^3) over the path. (The feed-forward held constant over the interval, m a(t_k), was
off by 0.5 mm and 1.3e-3 rad on rest-to-rest lines.) The chains' reactions change the platform's
acceleration by (chain inertia / platform mass); ``platform`` in the result is the motion as realised.

Methods (variant ``method``):

- ``native`` (the pipeline proper): MuJoCo's own stepping (RK4 by default) in equal steps of at most
  ``Options.max_timestep`` per trajectory sample, soft constraints as set by ``solref``/``solimp``.
  Only the initial state is assembled (below), as any simulation of a closed chain must start
  consistent. ``alpha`` = MuJoCo's ``qacc`` of the arm hinges at each sample (``mj_forward`` at the
  sample's state and drive force; the integrator step then starts from that evaluation).
- ``projected``: *an exact kinematic solution, not a simulation*. At every sample the slides are set to
  the path and the other coordinates are solved by Gauss-Newton on MuJoCo's own constraint residuals
  ``efc_pos`` with its Jacobian ``efc_J`` (least squares: the rods make some rows redundant, and without
  rods the forearm spins are a null space), then the velocities from ``efc_J qvel = 0`` and the
  accelerations from ``efc_J qacc = -d(efc_J)/dt qvel`` (``connect_bias``, MuJoCo's ``mj_jacDot``):
  ``alpha`` is exact, not a difference of the rates (central differences at the sample interval were
  6-33 % of the peak off on short rest-to-rest lines). It shares only the model with ``native`` and shows
  what the MJCF's geometry gives with the softness taken out.

Assembly at the start (both methods): by continuation from the home pose (``approach``), the platform
moved from home to P(0) in steps of at most ``Options.approach_step``, so the pose keeps the branch and
the assembly mode of home (Gauss-Newton straight from home to a start far from it could land an arm on
its other branch, with every loop closed). MuJoCo's own pose is then checked at every sample against the
elbow-out rule (``kinematics.branch_indicator`` of its theta and platform, ``wrong_branch``).

Read-out: theta_i = qpos of hinge ``arm{i}`` (its axis is +e_t, so the angle is positive down, see
``study.pipelines.mujoco.mjcf``), omega_i = its qvel, the platform = qpos of ``platform_x/y/z`` + home. Per-sample
``residual`` = the largest anchor distance |p1 - p2| over all connects (m), from ``efc_pos``. Any MuJoCo
warning (``data.warning``) or NaN is a SolverError; a model MuJoCo refuses is a one-line SolverError.

Honest status: ``status == "ok"`` promises |d theta| < ``Options.abs_theta``, |d omega| <
``Options.rel_omega`` x the chain's peak |omega| and |d alpha| < ``Options.rel_alpha`` x
the chain's peak |alpha| against the exact kinematics of the path, with every arm on the path's branch.
At each sample the pipeline computes, from MuJoCo's own data, what its state implies:

- the violation it leaves: with J = ``efc_J`` split into the dependent (non-slide) and slide columns,
  the exact kinematics of the path P(t) satisfy J_dep dq_dep = efc_pos - J_slide dP (positions) and
  J_dep dqdot_dep = efc_vel - J_slide dv (rates), to first order, dP and dv the realised platform's
  deviation from the path, and J_dep dqacc_dep = efc_J qacc + d(efc_J)/dt qvel - J_slide da
  (accelerations; da the slides' acceleration against the path's). The minimum-norm solution (SVD of J_dep, the same rank cut as
  ``assemble``) gives the implied error of every arm angle and rate; its 1/sigma_min is the
  amplification near a singular pose (``cond`` per sample);
- the predicted lag of the soft constraint: the impedance d leaves the regularizer R = (1 - d)/d A
  (MuJoCo documentation, "Computation: soft constraints"), so the connects deliver all but a fraction
  eps = (1 - d)/d of the constraint acceleration they must supply, and the reference dynamics
  (stiffness 1/timeconst^2 at dampratio 1) hold the resulting gap at eps timeconst^2 alpha: a lag of
  eps timeconst^2 |alpha| in the angles, eps timeconst^2 |d alpha/dt| in the rates and
  eps timeconst^2 |d^2 alpha/dt^2| in the accelerations (alpha from ``qacc``). Measured on the paper's
  path: predicted gap 3e-9 m for a measured 2.6e-9 m; predicted alpha error 1.47e-4 of the peak for a
  true 1.47e-4 (cycloidal lines: 5.4-7.7e-5 for 5.3-7.6e-5).

The status is ``inaccurate`` (message: the worst chain, sample, and the predicted error) when the sum of
the two exceeds the promise at any sample, or when an arm is on its other branch. The peaks are the
pipeline's own.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from study.delta.kinematics import branch_indicator
from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.errors import SolverError
from study.pipelines.mujoco.mjcf import ModelSettings, robot_xml
from study.pipelines.mujoco.options import Options
from study.pipelines.result import PipelineResult

PROJECTED_MESSAGE = "projected: exact kinematics from MuJoCo's residuals and Jacobian, not a simulation"
ACCELERATION_MESSAGE = "the exact acceleration from efc_J and its time derivative (mj_jacDot)"
ARM_JOINTS = ("arm1", "arm2", "arm3")
SLIDE_JOINTS = ("platform_x", "platform_y", "platform_z")
DRIVES = ("drive_x", "drive_y", "drive_z")

#: Samples whose indicator systems are solved together (one stacked SVD): bounds the memory of a long
#: path to CHUNK x 36 x 30 doubles (~4 MB at 512).
INDICATOR_CHUNK = 512

#: The first step of each sample interval starts from the ``mj_forward`` that read the sample, as
#: ``mj_step`` does internally (checks, mj_forward, then the integrator); later substeps are ``mj_step``.
_INTEGRATOR_STEP = {"RK4": lambda m, d: mujoco.mj_RungeKutta(m, d, 4), "Euler": mujoco.mj_Euler,
                    "implicit": mujoco.mj_implicit, "implicitfast": mujoco.mj_implicit}



@dataclass
class _Delta:
    """One compiled model and its data, with the addresses the pipeline reads by joint name."""

    model: mujoco.MjModel
    data: mujoco.MjData
    settings: ModelSettings
    home: np.ndarray
    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    slide_qpos: np.ndarray
    slide_dof: np.ndarray
    dependent_dof: np.ndarray
    axial_dof: np.ndarray
    platform_eq: np.ndarray
    rod_eq: np.ndarray
    drive_act: np.ndarray
    drive_ctrl: np.ndarray


def substeps_per_sample(dt: float, options: Options) -> int:
    """Number of equal MuJoCo steps that split a sample interval ``dt`` (s) into steps <= max_timestep."""
    return max(1, math.ceil(dt / options.max_timestep * (1.0 - 1e-12)))


def build(robot: Robot, rods: bool = True, options: Options | None = None, dt: float | None = None) -> _Delta:
    """Compile the MJCF of ``robot`` and look its joints up by name.

    Parameters
    ----------
    dt : float, optional
        Trajectory sample interval (s); the timestep becomes dt / ``substeps_per_sample(dt)``
        (default: ``options.max_timestep``).

    Raises
    ------
    SolverError
        MuJoCo refused the generated MJCF (one line: MuJoCo's first line).
    """
    options = options or Options()
    timestep = options.max_timestep if dt is None else dt / substeps_per_sample(dt, options)
    settings = replace(options.model, timestep=timestep,
                       solref=(options.timeconst_steps * timestep, options.model.solref[1]))
    try:
        model = mujoco.MjModel.from_xml_string(robot_xml(robot, rods=rods, settings=settings))
    except ValueError as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise SolverError(f"MuJoCo refused the generated MJCF: {first}") from None
    data = mujoco.MjData(model)

    def qpos(name):
        return int(model.joint(name).qposadr[0])

    def dof(name):
        return int(model.joint(name).dofadr[0])

    slide_dof = np.array([dof(n) for n in SLIDE_JOINTS])
    pairs = [f"{i}{j}" for i in (1, 2, 3) for j in (1, 2)]
    # A forearm's rate about its own axis relative to its arm: the ball joint's qvel is the relative
    # angular velocity in the child (forearm) frame, whose z axis is the forearm (study.pipelines.mujoco.mjcf).
    axial_dof = np.array([dof(f"forearm{p}") + 2 for p in pairs])
    platform_eq = np.array([model.equality(f"loop{p}").id for p in pairs])
    rod_names = [f"{level}_rod{i}" for i in (1, 2, 3) for level in ("upper", "lower")] if rods else []
    rod_eq = np.array([model.equality(name).id for name in rod_names], dtype=int)
    drives = [model.actuator(name) for name in DRIVES]
    return _Delta(model, data, settings, robot.home.copy(),
                  np.array([qpos(n) for n in ARM_JOINTS]), np.array([dof(n) for n in ARM_JOINTS]),
                  np.array([qpos(n) for n in SLIDE_JOINTS]), slide_dof,
                  np.setdiff1d(np.arange(model.nv), slide_dof), axial_dof, platform_eq, rod_eq,
                  np.array([int(model.actuator_actadr[a.id]) for a in drives]),
                  np.array([a.id for a in drives]))


def _equality_rows(delta: _Delta) -> int:
    """Number of constraint rows (3 per connect); SolverError if MuJoCo made any other kind."""
    m, d = delta.model, delta.data
    n = 3 * m.neq
    if d.nefc != n or np.any(d.efc_type[:n] != mujoco.mjtConstraint.mjCNSTR_EQUALITY):
        raise SolverError(f"expected {n} equality rows only, MuJoCo made {d.nefc} constraint rows")
    return n


def constraint_residual(delta: _Delta) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's equality residuals and Jacobian at the current qpos.

    Returns
    -------
    C : ndarray, shape (3 neq,)
        ``efc_pos`` of the connects: p1 - p2 per connect (m).
    C_q : ndarray, shape (3 neq, nv)
        ``efc_J``: dC per unit qvel (mixed units: m/rad for rotations, 1 for slides).
    """
    m, d = delta.model, delta.data
    mujoco.mj_fwdPosition(m, d)
    n = _equality_rows(delta)
    return d.efc_pos[:n].copy(), d.efc_J[: n * m.nv].reshape(n, m.nv).copy()


def _lstsq(A: np.ndarray, b: np.ndarray, rank_tolerance: float):
    """Minimum-norm least squares A x = b by SVD; also the rank and cond = s_max / s_rank."""
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    keep = s > rank_tolerance * s[0]
    x = Vt[keep].T @ ((U[:, keep].T @ b) / s[keep])
    return x, int(keep.sum()), float(s[0] / s[keep][-1])


def assemble(delta: _Delta, position: np.ndarray, velocity: np.ndarray, options: Options):
    """Put the platform at ``position`` (3,) m moving at ``velocity`` (3,) m/s and close every loop.

    Gauss-Newton on the connect residuals over the non-slide coordinates (qpos updated with
    ``mj_integratePos``, so ball quaternions stay unit), then the non-slide velocities from
    C_q qvel = 0. Starts from the current qpos.

    Returns
    -------
    iterations : int
    rank : int
        Numerical rank of the dependent Jacobian C_q[:, dependent dofs].
    cond : float
        Its condition number over the retained singular values.
    """
    m, d = delta.model, delta.data
    d.qpos[delta.slide_qpos] = position - delta.home
    step = np.zeros(m.nv)
    for iteration in range(options.assembly_max_iterations + 1):
        C, C_q = constraint_residual(delta)
        J = C_q[:, delta.dependent_dof]
        if np.max(np.abs(C)) < options.assembly_tolerance:
            break
        if iteration == options.assembly_max_iterations:
            raise SolverError(f"loop closure did not converge in {options.assembly_max_iterations} "
                              f"Gauss-Newton iterations (gap {np.max(np.abs(C)):.3e} m)")
        dq, _, _ = _lstsq(J, -C, options.rank_tolerance)
        step[:] = 0.0
        step[delta.dependent_dof] = dq
        mujoco.mj_integratePos(m, d.qpos, step, 1.0)
    d.qvel[:] = 0.0
    d.qvel[delta.slide_dof] = velocity
    qd, rank, cond = _lstsq(J, -C_q[:, delta.slide_dof] @ velocity, options.rank_tolerance)
    d.qvel[delta.dependent_dof] = qd
    return iteration, rank, cond


def connect_bias(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """d(efc_J)/dt qvel (m/s^2), shape (3 neq,): the connects' velocity-product term, so that a consistent
    acceleration satisfies efc_J qacc = -connect_bias.

    A connect's residual is p1 - p2, the anchor points on its two bodies (``eq_data[0:3]`` in body1's frame,
    ``eq_data[3:6]`` in body2's), so its Jacobian is the difference of the two points' translational
    Jacobians and its bias the difference of their time derivatives, ``mj_jacDot`` (which reads the
    body velocities ``cvel``: call after ``mj_forward``).
    """
    m, d = model, data
    out = np.empty(3 * m.neq)
    jac1, jac2, unused = (np.zeros((3, m.nv)) for _ in range(3))
    for e in range(m.neq):
        b1, b2 = m.eq_obj1id[e], m.eq_obj2id[e]
        p1 = d.xpos[b1] + d.xmat[b1].reshape(3, 3) @ m.eq_data[e, 0:3]
        p2 = d.xpos[b2] + d.xmat[b2].reshape(3, 3) @ m.eq_data[e, 3:6]
        mujoco.mj_jacDot(m, d, jac1, unused, p1, b1)
        mujoco.mj_jacDot(m, d, jac2, unused, p2, b2)
        out[3 * e:3 * e + 3] = (jac1 - jac2) @ d.qvel
    return out


def consistent_acceleration(delta: _Delta, acceleration: np.ndarray, options: Options) -> np.ndarray:
    """qacc (nv,) of the exact kinematics at the current consistent state (``assemble`` and ``mj_forward``
    done): the slides at the path's ``acceleration`` (3,) m/s^2, the rest from
    C_q,dep qacc_dep = -C_q,slide a - d(C_q)/dt qvel (MuJoCo's Jacobian and its time derivative,
    ``connect_bias``), minimum-norm least squares."""
    m, d = delta.model, delta.data
    rows = 3 * m.neq
    J = d.efc_J[: rows * m.nv].reshape(rows, m.nv)
    qacc = np.zeros(m.nv)
    qacc[delta.slide_dof] = acceleration
    rhs = -J[:, delta.slide_dof] @ acceleration - connect_bias(m, d)
    qacc[delta.dependent_dof], _, _ = _lstsq(J[:, delta.dependent_dof], rhs, options.rank_tolerance)
    return qacc


def approach(delta: _Delta, position: np.ndarray, options: Options) -> None:
    """Assemble the rig at ``position`` (3,) m by continuation from its home pose (qpos0, assembled at
    theta = 0): the platform is moved there along the straight line in steps of at most
    ``options.approach_step`` (m), each Gauss-Newton solve warm-started from the last, so that the pose
    stays on the branch and in the assembly mode of home. (Gauss-Newton from home straight to a far start
    can converge to another solution of the same residuals: an arm on its other branch.)"""
    m, d = delta.model, delta.data
    d.qpos[:] = m.qpos0
    distance = float(np.linalg.norm(position - delta.home))
    steps = max(1, math.ceil(distance / options.approach_step))
    for s in range(1, steps + 1):
        assemble(delta, delta.home + (position - delta.home) * (s / steps), np.zeros(3), options)
    # A hinge angle is periodic: the same pose, read in (-pi, pi] as the closed form reads it (on the way
    # an arm may have turned by whole turns: 16 pi was seen far off axis); the path continues from there.
    theta = d.qpos[delta.arm_qpos]
    d.qpos[delta.arm_qpos] = np.angle(np.exp(1j * theta))


def wrong_branch(robot: Robot, t: np.ndarray, P: np.ndarray, theta: np.ndarray) -> str:
    """One line if MuJoCo's own pose (arm angles ``theta`` and platform ``P``, (n, 3)) has an arm on the
    other branch than the elbow-out one of the path (``kinematics.branch_indicator`` <= 0), else ""."""
    sigma = branch_indicator(robot, P, theta)
    bad = ~(sigma > 0.0)
    if not bad.any():
        return ""
    k, i = np.argwhere(bad)[0]
    return (f"mujoco: chain {i + 1} is on the other arm branch at t = {t[k]:.4f} s (branch indicator "
            f"{sigma[k, i]:.3g}, theta {theta[k, i]:.4f} rad): the pose is not the path's")


def _check_warnings(delta: _Delta) -> None:
    for index, warning in enumerate(delta.data.warning):
        if warning.number:
            name = mujoco.mjtWarning(index).name
            raise SolverError(f"MuJoCo warning {name} ({warning.number} times, last info {warning.lastinfo})")


class _Indicator:
    """The per-sample accuracy indicator: first-order errors of the arm angles and rates implied by
    MuJoCo's constraint violation at the sample (see the module docstring).

    ``record`` copies what one sample needs after ``mj_forward``; every ``INDICATOR_CHUNK`` samples (and
    at ``finish``) the systems are solved by one stacked SVD.
    """

    def __init__(self, delta: _Delta, n: int, rank_tolerance: float):
        self.delta = delta
        self.rank_tolerance = rank_tolerance
        self.rows = 3 * delta.model.neq
        n_dep = len(delta.dependent_dof)
        self.arm_in_dep = np.searchsorted(delta.dependent_dof, delta.arm_dof)
        self.J = np.empty((INDICATOR_CHUNK, self.rows, n_dep))
        self.b = np.empty((INDICATOR_CHUNK, self.rows, 3))
        self.filled = 0
        self.done = 0
        self.dtheta = np.empty((n, 3))
        self.domega = np.empty((n, 3))
        self.dalpha = np.empty((n, 3))
        self.cond = np.empty(n)
        self.rank = np.empty(n, dtype=int)
        self.seconds = 0.0

    def record(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
               qacc: np.ndarray) -> None:
        """Sample the current ``data`` (after mj_forward) and its accelerations ``qacc`` (nv,) against the
        path's P, v, a (3,) at this sample.

        The third system is the acceleration's: the exact kinematics satisfy
        J_dep qacc_dep = -J_slide a - d(J)/dt qvel, so J_dep dqacc_dep = J qacc + d(J)/dt qvel
        - J_slide (qacc_slide - a) for the state's own qacc (``connect_bias``)."""
        start = time.perf_counter()
        delta, d, rows = self.delta, self.delta.data, self.rows
        J = d.efc_J[: rows * delta.model.nv].reshape(rows, delta.model.nv)
        J_slide = J[:, delta.slide_dof]
        dP = d.qpos[delta.slide_qpos] + delta.home - position
        dv = d.qvel[delta.slide_dof] - velocity
        i = self.filled
        self.J[i] = J[:, delta.dependent_dof]
        self.b[i, :, 0] = d.efc_pos[:rows] - J_slide @ dP
        self.b[i, :, 1] = d.efc_vel[:rows] - J_slide @ dv
        self.b[i, :, 2] = J @ qacc + connect_bias(delta.model, d) - J_slide @ (qacc[delta.slide_dof] - acceleration)
        self.filled += 1
        if self.filled == INDICATOR_CHUNK:
            self._solve()
        self.seconds += time.perf_counter() - start

    def _solve(self) -> None:
        k, n = self.done, self.filled
        J, b = self.J[:n], self.b[:n]
        dtheta, domega, dalpha = (np.full((n, 3), np.nan) for _ in range(3))
        cond, rank = np.full(n, np.nan), np.zeros(n, dtype=int)
        # A state gone unstable (NaN) is reported by run() through MuJoCo's warning; skip it here.
        finite = np.all(np.isfinite(J), axis=(1, 2)) & np.all(np.isfinite(b), axis=(1, 2))
        if finite.any():
            U, s, Vt = np.linalg.svd(J[finite], full_matrices=False)
            keep = s > self.rank_tolerance * s[:, :1]
            inverse = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
            # x = V diag(1/s) U^T b per sample, shape (samples, dependent dofs, 2)
            x = np.einsum("kji,kjm->kim", Vt, np.einsum("klj,klm->kjm", U, b[finite]) * inverse[:, :, None])
            dtheta[finite] = np.abs(x[:, self.arm_in_dep, 0])
            domega[finite] = np.abs(x[:, self.arm_in_dep, 1])
            dalpha[finite] = np.abs(x[:, self.arm_in_dep, 2])
            rank[finite] = keep.sum(axis=1)
            cond[finite] = s[:, 0] / np.min(np.where(keep, s, np.inf), axis=1)
        self.dtheta[k:k + n], self.domega[k:k + n], self.dalpha[k:k + n] = dtheta, domega, dalpha
        self.cond[k:k + n], self.rank[k:k + n] = cond, rank
        self.done += n
        self.filled = 0

    def finish(self) -> None:
        start = time.perf_counter()
        if self.filled:
            self._solve()
        self.seconds += time.perf_counter() - start


def soft_lag(settings: ModelSettings, t: np.ndarray, alpha: np.ndarray):
    """Predicted lag of the soft connects (module docstring): eps tc^2 |alpha| (rad), eps tc^2 |d alpha/dt|
    (rad/s) and eps tc^2 |d^2 alpha/dt^2| (rad/s^2), each shape (n, 3), with eps = (1 - d)/d for the
    smaller impedance of ``solimp`` and tc the solref timeconst (MuJoCo clamps it to >= 2 timestep)."""
    impedance = min(settings.solimp[0], settings.solimp[1])
    eps = (1.0 - impedance) / impedance
    timeconst = max(settings.solref[0], 2.0 * settings.timestep)
    jerk = np.gradient(alpha, t, axis=0) if len(t) > 2 else np.zeros_like(alpha)
    snap = np.gradient(jerk, t, axis=0) if len(t) > 2 else np.zeros_like(alpha)
    return tuple(eps * timeconst**2 * np.abs(x) for x in (alpha, jerk, snap))


def _honest_status(t: np.ndarray, omega: np.ndarray, alpha: np.ndarray, indicator: _Indicator, lag,
                   options: Options):
    """``("ok", "")`` or ``("inaccurate", one line)`` from the predicted errors against the promise: theta
    absolute, omega and alpha relative to the chain's peak (the pipeline's own peaks)."""
    tiny = np.finfo(float).tiny
    checks = []
    for name, error, scale, unit, what in (
            ("angle", indicator.dtheta + lag[0], options.abs_theta, "rad", f"{options.abs_theta:g} rad"),
            ("rate", indicator.domega + lag[1], options.rel_omega * np.max(np.abs(omega), axis=0), "rad/s",
             f"{options.rel_omega:g} x the chain's peak |omega|"),
            ("acceleration", indicator.dalpha + lag[2], options.rel_alpha * np.max(np.abs(alpha), axis=0),
             "rad/s^2", f"{options.rel_alpha:g} x the chain's peak |alpha|")):
        ratio = error / np.maximum(scale, tiny)
        # NaN (an indicator that could not be solved) counts as beyond the promise
        ratio = np.where(np.isfinite(ratio), ratio, np.inf)
        checks.append((float(np.max(ratio)), name, error, ratio, unit, what))
    worst, name, error, ratio, unit, what = max(checks, key=lambda c: c[0])
    if worst <= 1.0:
        return "ok", ""
    k, i = np.unravel_index(np.argmax(ratio), ratio.shape)
    return "inaccurate", (f"mujoco: predicted {name} error {error[k, i]:.3g} {unit} on chain {i + 1} at "
                          f"t = {t[k]:.4f} s > {what} (constraint violation x 1/sigma_min, cond "
                          f"{indicator.cond[k]:.3g}, + soft lag)")


def _warm_start(m, d, h: float) -> None:
    """The next sample's starting pose for the assembly: the previous solution advanced by its own velocity
    over the sample interval ``h`` (s)."""
    predictor = np.array(d.qpos)
    mujoco.mj_integratePos(m, predictor, d.qvel, h)
    d.qpos[:] = predictor


def run_platform(robot: Robot, trajectory: Trajectory, variant: dict, options: Options) -> PipelineResult:
    """drive=platform: push the rig's platform along ``trajectory`` (``method`` native or projected; see the
    module docstring).

    ``solve_seconds`` times the per-sample loop (stepping, or projecting, and copying the state out),
    without the accuracy indicator (``options["indicator_seconds"]`` in the result).
    """
    start = time.perf_counter()
    rods = variant["rods"] == "true"
    method = variant["method"]
    dt = trajectory.dt
    substeps = substeps_per_sample(dt, options)
    delta = build(robot, rods=rods, options=options, dt=dt)
    m, d = delta.model, delta.data
    n = trajectory.n
    t, position, velocity = trajectory.t, trajectory.position, trajectory.velocity
    acceleration = trajectory.acceleration
    qpos = np.empty((n, m.nq))
    qvel = np.empty((n, m.nv))
    alpha = np.empty((n, 3))
    gaps = np.empty((n, m.neq))
    indicator = _Indicator(delta, n, options.rank_tolerance)
    approach(delta, position[0], options)
    _, rank0, cond0 = assemble(delta, position[0], velocity[0], options)
    setup = time.perf_counter() - start

    start = time.perf_counter()
    rows = 3 * m.neq
    if method == "native":
        try:
            first_step = _INTEGRATOR_STEP[delta.settings.integrator]
        except KeyError:
            raise SolverError(f"mujoco: unknown integrator {delta.settings.integrator!r}; known: "
                              f"{', '.join(_INTEGRATOR_STEP)}") from None
        # Drive force per unit acceleration: the slides' inertia is the platform body's mass; the actuators'
        # gain carries it (act and ctrl are an acceleration and its rate, in MuJoCo's range of values).
        mass = float(m.body("platform").mass[0]) / float(m.actuator_gainprm[delta.drive_ctrl[0], 0])
        slope = np.zeros((n, 3))
        h = np.diff(t)[:, None]
        slope[:-1] = 2.0 * ((velocity[1:] - velocity[:-1]) / h - acceleration[:-1]) / h
        for k in range(n):
            d.act[delta.drive_act] = mass * acceleration[k]
            d.ctrl[delta.drive_ctrl] = mass * slope[k]
            # mj_step's own sequence, split so that the sample is read between the evaluation and the
            # integrator: the checks (a bad state raises MuJoCo's warning), forward, the integrator.
            mujoco.mj_checkPos(m, d)
            mujoco.mj_checkVel(m, d)
            mujoco.mj_forward(m, d)
            mujoco.mj_checkAcc(m, d)
            if k == 0 or d.nefc != rows:  # the rows never change (no contacts, no limits): checked once
                _equality_rows(delta)
            qpos[k] = d.qpos
            qvel[k] = d.qvel
            alpha[k] = d.qacc[delta.arm_dof]
            gaps[k] = np.linalg.norm(d.efc_pos[:rows].reshape(-1, 3), axis=1)
            indicator.record(position[k], velocity[k], acceleration[k], d.qacc)
            if k == n - 1:
                break
            first_step(m, d)
            for _ in range(substeps - 1):
                mujoco.mj_step(m, d)
    else:
        for k in range(n):
            if k > 0:
                _warm_start(m, d, t[k] - t[k - 1])
            assemble(delta, position[k], velocity[k], options)
            if k > 0:
                # A hinge angle is periodic: of the same pose, take the angle within pi of the last sample's
                # (the closed form's continuity rule; a warm start on a fast path can land whole turns away)
                last = qpos[k - 1, delta.arm_qpos]
                d.qpos[delta.arm_qpos] += 2.0 * np.pi * np.round((last - d.qpos[delta.arm_qpos]) / (2.0 * np.pi))
            mujoco.mj_forward(m, d)
            # The exact acceleration from MuJoCo's Jacobian and its time derivative (not a difference of
            # the rates: central differences at the sample interval were 6-33 % of the peak off on short
            # rest-to-rest lines, and undefined across a jump of the law's acceleration).
            qacc = consistent_acceleration(delta, acceleration[k], options)
            qpos[k] = d.qpos
            qvel[k] = d.qvel
            alpha[k] = qacc[delta.arm_dof]
            gaps[k] = np.linalg.norm(d.efc_pos[:rows].reshape(-1, 3), axis=1)
            indicator.record(position[k], velocity[k], acceleration[k], qacc)
    solve = time.perf_counter() - start - indicator.seconds
    indicator.finish()
    _check_warnings(delta)
    if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)) and np.all(np.isfinite(alpha))):
        raise SolverError("MuJoCo produced NaN in the state")

    omega = qvel[:, delta.arm_dof]
    lag = soft_lag(delta.settings, t, alpha) if method == "native" else (0.0, 0.0, 0.0)
    status, message = _honest_status(t, omega, alpha, indicator, lag, options)
    theta = qpos[:, delta.arm_qpos]
    platform = qpos[:, delta.slide_qpos] + delta.home
    branch = wrong_branch(robot, t, platform, theta)
    if branch:
        status, message = "inaccurate", branch
    if method == "native":
        label = "alpha = MuJoCo's qacc of the arm hinges"
    else:
        label = f"{PROJECTED_MESSAGE}; alpha = {ACCELERATION_MESSAGE}"
    extra = {"platform_gap": gaps[:, delta.platform_eq].max(axis=1),
             "forearm_axial_rate": qvel[:, delta.axial_dof],
             "predicted_angle_error": indicator.dtheta + lag[0],
             "predicted_rate_error": indicator.domega + lag[1],
             "predicted_acceleration_error": indicator.dalpha + lag[2]}
    if rods:
        extra["rod_gap"] = gaps[:, delta.rod_eq].max(axis=1)
    return PipelineResult(
        "mujoco", dict(variant), t.copy(), theta, omega, platform, gaps.max(axis=1), cond=indicator.cond, rank=indicator.rank,
        alpha=alpha, status=status, message=message if message else label,
        setup_seconds=setup, solve_seconds=solve,
        options=dict(options.to_dict(), model=delta.settings.to_dict(), method=method,
                     timestep=float(m.opt.timestep), substeps=substeps, initial_rank=rank0,
                     initial_cond=cond0, indicator_seconds=indicator.seconds),
        extra=extra)
