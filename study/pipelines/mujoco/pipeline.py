"""Pipeline ``mujoco``: the Delta robot as MJCF, loops closed by MuJoCo's soft equality constraints.

Two models (variant ``drive``), both from ``study.pipelines.mujoco.mjcf``:

- ``drive=platform`` (default): the slide-driven kinematic rig (committed as
  ``models/mujoco/d3s800_rig.xml``): gravity off, nominal inertias, the platform on three slides, driven
  along the path. It is the default because it is the pipeline's kinematic check and needs no masses (a
  robot file without ``[inertia]`` runs), and the committed baseline is its. It computes no torques.
- ``drive=arms``: the robot with its masses (committed as ``models/mujoco/d3s800.xml``; issue 12): the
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
  rods the forearm spins are a null space), then the velocities from ``efc_J qvel = 0``. ``alpha`` =
  central differences of its rates (labelled in ``message``). It shares only the model with ``native``
  and shows what the MJCF's geometry gives with the softness taken out.

Read-out: theta_i = qpos of hinge ``arm{i}`` (its axis is +e_t, so the angle is positive down, see
``study.pipelines.mujoco.mjcf``), omega_i = its qvel, the platform = qpos of ``platform_x/y/z`` + home. Per-sample
``residual`` = the largest anchor distance |p1 - p2| over all connects (m), from ``efc_pos``. Any MuJoCo
warning (``data.warning``) or NaN is a SolverError; a model MuJoCo refuses is a one-line SolverError.

Honest status (issue 16): ``status == "ok"`` promises |d theta| < ``Options.angle_accuracy`` and
|d omega| < ``Options.rate_accuracy`` x the chain's peak |omega| against the exact kinematics of the
path. At each sample the pipeline computes, from MuJoCo's own data, what its state implies:

- the violation it leaves: with J = ``efc_J`` split into the dependent (non-slide) and slide columns,
  the exact kinematics of the path P(t) satisfy J_dep dq_dep = efc_pos - J_slide dP (positions) and
  J_dep dqdot_dep = efc_vel - J_slide dv (rates), to first order, dP and dv the realised platform's
  deviation from the path. The minimum-norm solution (SVD of J_dep, the same rank cut as
  ``assemble``) gives the implied error of every arm angle and rate; its 1/sigma_min is the
  amplification near a singular pose (``cond`` per sample);
- the predicted lag of the soft constraint: the impedance d leaves the regularizer R = (1 - d)/d A
  (MuJoCo documentation, "Computation: soft constraints"), so the connects deliver all but a fraction
  eps = (1 - d)/d of the constraint acceleration they must supply, and the reference dynamics
  (stiffness 1/timeconst^2 at dampratio 1) hold the resulting gap at eps timeconst^2 alpha: a lag of
  eps timeconst^2 |alpha| in the angles and eps timeconst^2 |d alpha/dt| in the rates (alpha from
  ``qacc``). Measured on the paper's path: predicted gap 3e-9 m for a measured 2.6e-9 m.

The status is ``inaccurate`` (message: the worst chain, sample, and the predicted error) when the sum of
the two exceeds the promise at any sample. The peak |omega| is the pipeline's own.

drive=arms (issue 12). The arms are driven along the closed-form angles of the path
(``study.delta.kinematics``: the drive's command, as a controller would compute it); the rest of the
mechanism, free platform included, is MuJoCo's. At every sample a **consistent state** is assembled:
qpos by Gauss-Newton on ``efc_pos`` over every non-arm coordinate, qvel from efc_J qvel = 0 and qacc from
efc_J qacc = -d(efc_J)/dt qvel (``constraint_bias``, from ``mj_jacDot``). The torques come from MuJoCo's
own dynamics at that state: ``mj_inverse`` with the constraint solver disabled gives
Q = M qacc + qfrc_bias - qfrc_passive, and Q = B tau + efc_J^T lambda is solved for tau (``inverse_torques``).
With the constraints enabled, ``mj_inverse`` inverts MuJoCo's *soft* constraint model instead, and at a
consistent state that is far from the rigid reactions (measured on the pick-and-place cycle: 42-54 % of
the peak torque off, 51 N m left on the other coordinates); its inverse dynamics is also documented not
to match the RK4 integrator (google-deepmind/mujoco#1818), which is why the state is the assembled one,
not the integrator's.

- ``method=projected``: theta, omega, alpha are the command; tau the inverse torques; ``platform`` and
  ``extra["platform_angles"]`` (the rotation vector of the free joint's quaternion, rad) are where
  MuJoCo's assembly puts the platform: the kinematic claim with the arms driven.
- ``method=native``: a tracking forward simulation (RK4) from the consistent initial state, each arm
  driven by the inverse torques as feed-forward plus a weak servo on the command (``Options.tracking_kp``,
  ``tracking_kv``), both linear in time over each sample (activations with integrator dynamics, as the
  platform drive above); theta, omega, alpha = qpos, qvel, qacc of the hinges, tau = their
  ``qfrc_actuator``. The status compares the motion with the command and the servo's torque with the
  feed-forward (``_tracking_status``); ``extra["tau_servo"]`` is the servo's share.

Measured (``models/mujoco/README.md``): ``projected`` within 4e-12 of the chain's peak |tau| on
cycloidal lines and the pick-and-place cycle (roundoff), platform on the path to 2e-12 m, rotation 1e-13 rad;
``native`` within 2.4e-5 (lines) and 3.2e-4 (cycle) of the peak, platform rotation 1.8e-6 / 8.5e-6 rad.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace

import mujoco
import numpy as np

from study.pipelines.mujoco.mjcf import ModelSettings, robot_xml
from study.errors import SolverError
from study.delta.robot import Robot
from study.pipelines.result import PipelineResult
from study.pipelines.spec import Accuracy, PipelineSpec, Style, relative
from study.delta.trajectory import Trajectory

VARIANTS: dict[str, tuple[str, ...]] = {
    # native first: it is the pipeline proper; projected is the labelled exact-kinematics check.
    "method": ("native", "projected"),
    # rods first: the paper's typical model (section 2), and it locks the forearm spins that are
    # otherwise idle degrees of freedom.
    "rods": ("true", "false"),
    # platform first: the slide-driven kinematic rig is the pipeline's kinematic check (gravity off, no
    # masses needed, the committed baseline); arms is the robot with its masses (torques, issue 12).
    "drive": ("platform", "arms"),
}

PROJECTED_MESSAGE = "projected: exact kinematics from MuJoCo's residuals and Jacobian, not a simulation"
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


@dataclass(frozen=True)
class Options:
    """Every setting of the pipeline (written into ``PipelineResult.options``).

    Attributes
    ----------
    max_timestep : float
        Longest MuJoCo step (s): each trajectory sample interval dt is split into
        substeps = ceil(dt / max_timestep) equal steps (native method).
    timeconst_steps : float
        Connect softness: solref timeconst = timeconst_steps * timestep (MuJoCo's floor is 2; 4 is the
        measured best, see ``ModelSettings.solref``); the dampratio is kept from ``model.solref``.
    model : ModelSettings
        Solver, softness and inertia written into the MJCF (``timestep`` and the solref timeconst there
        are replaced from the two settings above).
    assembly_tolerance : float
        Gauss-Newton stops when the largest |efc_pos| is below this (m): the initial state of
        ``native`` and every sample of ``projected``.
    assembly_max_iterations : int
        SolverError beyond this many Gauss-Newton iterations.
    rank_tolerance : float
        Singular values of the dependent Jacobian below rank_tolerance * s_max count as zero (rank, and
        the least-squares cut-off; also in the accuracy indicator).
    angle_accuracy : float
        The promise of ``status == "ok"`` for theta (rad): the issue's acceptance threshold 1e-5 rad.
    rate_accuracy : float
        The promise for omega, as a fraction of the chain's peak |omega| (issue 16: 1e-3).
    torque_accuracy : float
        drive=arms: the promise for tau, as a fraction of the chain's peak |tau| (issue 12: 1e-3).
    tracking_kp, tracking_kv : float
        drive=arms, method=native: the servo correcting the tracking simulation (N m/rad, N m s/rad). The
        feed-forward carries the motion; the servo only holds the soft-constraint drift, so it is weak:
        its torque is part of tau (measured: stiffer servos fight the linearly interpolated setpoint and
        add to the torque error, models/mujoco/README.md).
    inverse_residual_tolerance : float
        drive=arms: largest share of the motion's generalized force the reactions may leave unexplained
        (``inverse_torques``; measured 5e-14 with rods, 5e-12 without) before the status is ``inaccurate``.
    """

    max_timestep: float = 1e-3
    timeconst_steps: float = 4.0
    model: ModelSettings = field(default_factory=ModelSettings)
    assembly_tolerance: float = 1e-12
    assembly_max_iterations: int = 20
    rank_tolerance: float = 1e-9
    angle_accuracy: float = 1e-5
    rate_accuracy: float = 1e-3
    torque_accuracy: float = 1e-3
    tracking_kp: float = 50.0
    tracking_kv: float = 1.0
    inverse_residual_tolerance: float = 1e-9

    def to_dict(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if k != "model"}
        out["model"] = self.model.to_dict()
        return out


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
        self.b = np.empty((INDICATOR_CHUNK, self.rows, 2))
        self.filled = 0
        self.done = 0
        self.dtheta = np.empty((n, 3))
        self.domega = np.empty((n, 3))
        self.cond = np.empty(n)
        self.rank = np.empty(n, dtype=int)
        self.seconds = 0.0

    def record(self, position: np.ndarray, velocity: np.ndarray) -> None:
        """Sample the current ``data`` (after mj_forward) against the path's P, v (3,) at this sample."""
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
        self.filled += 1
        if self.filled == INDICATOR_CHUNK:
            self._solve()
        self.seconds += time.perf_counter() - start

    def _solve(self) -> None:
        k, n = self.done, self.filled
        J, b = self.J[:n], self.b[:n]
        dtheta, domega = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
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
            rank[finite] = keep.sum(axis=1)
            cond[finite] = s[:, 0] / np.min(np.where(keep, s, np.inf), axis=1)
        self.dtheta[k:k + n], self.domega[k:k + n] = dtheta, domega
        self.cond[k:k + n], self.rank[k:k + n] = cond, rank
        self.done += n
        self.filled = 0

    def finish(self) -> None:
        start = time.perf_counter()
        if self.filled:
            self._solve()
        self.seconds += time.perf_counter() - start


def soft_lag(settings: ModelSettings, t: np.ndarray, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predicted lag of the soft connects (module docstring): eps tc^2 |alpha| (rad) and
    eps tc^2 |d alpha/dt| (rad/s), shape (n, 3), with eps = (1 - d)/d for the smaller impedance of
    ``solimp`` and tc the solref timeconst (MuJoCo clamps it to >= 2 timestep)."""
    impedance = min(settings.solimp[0], settings.solimp[1])
    eps = (1.0 - impedance) / impedance
    timeconst = max(settings.solref[0], 2.0 * settings.timestep)
    jerk = np.gradient(alpha, t, axis=0) if len(t) > 2 else np.zeros_like(alpha)
    return eps * timeconst**2 * np.abs(alpha), eps * timeconst**2 * np.abs(jerk)


def _honest_status(t: np.ndarray, omega: np.ndarray, indicator: _Indicator, lag, options: Options):
    """``("ok", "")`` or ``("inaccurate", one line)`` from the predicted errors against the promise."""
    angle_error = indicator.dtheta + lag[0]
    rate_error = indicator.domega + lag[1]
    peak = np.max(np.abs(omega), axis=0)
    rate_ratio = rate_error / np.maximum(options.rate_accuracy * peak, np.finfo(float).tiny)
    angle_ratio = angle_error / options.angle_accuracy
    if np.max(rate_ratio) <= 1.0 and np.max(angle_ratio) <= 1.0:
        return "ok", ""
    if np.max(rate_ratio) >= np.max(angle_ratio):
        k, i = np.unravel_index(np.argmax(rate_ratio), rate_ratio.shape)
        what = (f"rate error {rate_error[k, i]:.3g} rad/s > {options.rate_accuracy:g} x chain {i + 1}'s peak "
                f"|omega| {peak[i]:.4g} rad/s")
    else:
        k, i = np.unravel_index(np.argmax(angle_ratio), angle_ratio.shape)
        what = f"angle error {angle_error[k, i]:.3g} rad > {options.angle_accuracy:g} rad on chain {i + 1}"
    return "inaccurate", (f"mujoco: predicted {what} at t = {t[k]:.4f} s (soft-constraint violation x "
                          f"1/sigma_min, cond {indicator.cond[k]:.3g}, + soft lag)")


def _warm_start(m, d, h: float) -> None:
    """The next sample's starting pose for the assembly: the previous solution advanced by its own velocity
    over the sample interval ``h`` (s)."""
    predictor = np.array(d.qpos)
    mujoco.mj_integratePos(m, predictor, d.qvel, h)
    d.qpos[:] = predictor


def run(robot: Robot, trajectory: Trajectory, variant: dict, options: Options | None = None) -> PipelineResult:
    """Drive the MJCF Delta along ``trajectory``; see the module docstring for the two methods.

    Parameters
    ----------
    variant : dict
        Resolved: ``method`` (``native`` | ``projected``) and ``rods`` (``true`` | ``false``).
    options : Options, optional
        None: the defaults.

    ``solve_seconds`` times the per-sample loop (stepping, or projecting, and copying the state out),
    without the accuracy indicator (``options["indicator_seconds"]`` in the result).
    """
    options = options or Options()
    if trajectory.n < 2:
        raise SolverError("mujoco: the trajectory needs at least two samples (one time step)")
    if variant.get("drive", "platform") == "arms":
        return _run_arms(robot, trajectory, variant, options)
    start = time.perf_counter()
    rods = variant["rods"] == "true"
    method = variant["method"]
    dt = trajectory.dt
    substeps = substeps_per_sample(dt, options)
    delta = build(robot, rods=rods, options=options, dt=dt)
    m, d = delta.model, delta.data
    n = trajectory.n
    t, position, velocity = trajectory.t, trajectory.position, trajectory.velocity
    qpos = np.empty((n, m.nq))
    qvel = np.empty((n, m.nv))
    alpha = np.empty((n, 3))
    gaps = np.empty((n, m.neq))
    indicator = _Indicator(delta, n, options.rank_tolerance)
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
        acceleration = trajectory.acceleration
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
            indicator.record(position[k], velocity[k])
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
            mujoco.mj_forward(m, d)
            qpos[k] = d.qpos
            qvel[k] = d.qvel
            gaps[k] = np.linalg.norm(d.efc_pos[:rows].reshape(-1, 3), axis=1)
            indicator.record(position[k], velocity[k])
        # Central differences of the exact rates (second order, also one-sided at the ends).
        alpha = np.gradient(qvel[:, delta.arm_dof], t, axis=0, edge_order=2)
    solve = time.perf_counter() - start - indicator.seconds
    indicator.finish()
    _check_warnings(delta)
    if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)) and np.all(np.isfinite(alpha))):
        raise SolverError("MuJoCo produced NaN in the state")

    omega = qvel[:, delta.arm_dof]
    lag = soft_lag(delta.settings, t, alpha) if method == "native" else (0.0, 0.0)
    status, message = _honest_status(t, omega, indicator, lag, options)
    if method == "native":
        label = "alpha = MuJoCo's qacc of the arm hinges"
    else:
        label = f"{PROJECTED_MESSAGE}; alpha = central differences of its rates"
    extra = {"platform_gap": gaps[:, delta.platform_eq].max(axis=1),
             "forearm_axial_rate": qvel[:, delta.axial_dof],
             "predicted_angle_error": indicator.dtheta + lag[0],
             "predicted_rate_error": indicator.domega + lag[1]}
    if rods:
        extra["rod_gap"] = gaps[:, delta.rod_eq].max(axis=1)
    return PipelineResult(
        "mujoco", dict(variant), t.copy(), qpos[:, delta.arm_qpos], omega,
        qpos[:, delta.slide_qpos] + delta.home, gaps.max(axis=1), cond=indicator.cond, rank=indicator.rank,
        alpha=alpha, status=status, message=message if message else label,
        setup_seconds=setup, solve_seconds=solve,
        options=dict(options.to_dict(), model=delta.settings.to_dict(), method=method,
                     timestep=float(m.opt.timestep), substeps=substeps, initial_rank=rank0,
                     initial_cond=cond0, indicator_seconds=indicator.seconds),
        extra=extra)


# ---- drive=arms: the robot with its masses, arms actuated at their hinges (issue 12) ----

#: Label of the torques of method=projected with drive=arms (written into ``message``).
INVERSE_MESSAGE = ("arms driven by the closed-form angles; tau = MuJoCo's mj_inverse (constraints off) at the "
                   "assembled consistent state, multipliers by least squares on efc_J")
TRACKING_MESSAGE = ("arms driven by torques in MuJoCo's forward simulation (RK4): feed-forward = mj_inverse at the "
                    "consistent states, plus the servo's correction; tau = qfrc_actuator")


@dataclass
class _ArmDelta:
    """The arm-actuated model (``mjcf.robot_xml(drive="arms")``) and the addresses read by name."""

    model: mujoco.MjModel
    data: mujoco.MjData
    settings: ModelSettings
    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    dependent_dof: np.ndarray
    platform_qpos: int
    eq_body1: np.ndarray
    eq_body2: np.ndarray
    rows: int
    servo: np.ndarray
    feedforward: np.ndarray


def build_arms(robot: Robot, rods: bool = True, options: Options | None = None, dt: float | None = None,
               feedforward: bool = True) -> _ArmDelta:
    """Compile the arm-actuated MJCF (the pipeline's tracking form: servo setpoints and feed-forward
    torques as activations, ``mjcf.robot_xml(feedforward=True)``) and look it up by name.

    The servo gains are ``options.tracking_kp`` and ``tracking_kv``; timestep and softness as in ``build``.
    """
    options = options or Options()
    timestep = options.max_timestep if dt is None else dt / substeps_per_sample(dt, options)
    settings = replace(options.model, timestep=timestep,
                       solref=(options.timeconst_steps * timestep, options.model.solref[1]),
                       servo_kp=options.tracking_kp, servo_kv=options.tracking_kv)
    try:
        model = mujoco.MjModel.from_xml_string(robot_xml(robot, rods=rods, settings=settings, drive="arms",
                                                         feedforward=feedforward))
    except ValueError as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise SolverError(f"MuJoCo refused the generated MJCF: {first}") from None
    arm_dof = np.array([int(model.joint(n).dofadr[0]) for n in ARM_JOINTS])

    def actuators(prefix):
        return np.array([model.actuator(f"{prefix}{i}").id for i in (1, 2, 3)], dtype=int)

    return _ArmDelta(model, mujoco.MjData(model), settings,
                     np.array([int(model.joint(n).qposadr[0]) for n in ARM_JOINTS]), arm_dof,
                     np.setdiff1d(np.arange(model.nv), arm_dof), int(model.joint("platform").qposadr[0]),
                     model.eq_obj1id.copy(), model.eq_obj2id.copy(), 3 * model.neq, actuators("arm"),
                     actuators("feedforward") if feedforward else np.zeros(0, dtype=int))


def _arm_residual(delta: _ArmDelta) -> tuple[np.ndarray, np.ndarray]:
    """``efc_pos`` (3 neq,) m and ``efc_J`` (3 neq, nv) of the connects at the current qpos."""
    m, d = delta.model, delta.data
    mujoco.mj_fwdPosition(m, d)
    n = delta.rows
    if d.nefc != n:
        raise SolverError(f"expected {n} equality rows only, MuJoCo made {d.nefc} constraint rows")
    return d.efc_pos[:n].copy(), d.efc_J[: n * m.nv].reshape(n, m.nv).copy()


def constraint_bias(delta: _ArmDelta) -> np.ndarray:
    """d(efc_J)/dt qvel (m/s^2), shape (3 neq,): the connects' velocity-product term, so that a consistent
    acceleration satisfies efc_J qacc = -constraint_bias.

    A connect's residual is p1 - p2, the anchor points on its two bodies (``eq_data[0:3]`` in body1's frame,
    ``eq_data[3:6]`` in body2's), so its Jacobian is the difference of the two points' translational
    Jacobians and its bias the difference of their time derivatives, ``mj_jacDot`` (which reads the
    body velocities ``cvel``: call after ``mj_forward``).
    """
    m, d = delta.model, delta.data
    out = np.empty(delta.rows)
    jac1, jac2, unused = (np.zeros((3, m.nv)) for _ in range(3))
    for e in range(m.neq):
        b1, b2 = delta.eq_body1[e], delta.eq_body2[e]
        p1 = d.xpos[b1] + d.xmat[b1].reshape(3, 3) @ m.eq_data[e, 0:3]
        p2 = d.xpos[b2] + d.xmat[b2].reshape(3, 3) @ m.eq_data[e, 3:6]
        mujoco.mj_jacDot(m, d, jac1, unused, p1, b1)
        mujoco.mj_jacDot(m, d, jac2, unused, p2, b2)
        out[3 * e:3 * e + 3] = (jac1 - jac2) @ d.qvel
    return out


@dataclass
class ConsistentState:
    """A state on the constraint manifold with the arms at given theta, omega, alpha.

    Attributes
    ----------
    qacc : ndarray, shape (nv,)
        Accelerations: the arms' alpha, the rest from efc_J qacc = -d(efc_J)/dt qvel.
    C_q : ndarray, shape (3 neq, nv)
        ``efc_J`` at the state.
    iterations, rank : int
        Gauss-Newton iterations; numerical rank of the dependent columns of C_q.
    cond : float
    svd : tuple of ndarray
        The truncated SVD (U, s, Vt) of the dependent columns of C_q.
    """

    qacc: np.ndarray
    C_q: np.ndarray
    iterations: int
    rank: int
    cond: float
    svd: tuple


def assemble_arms(delta: _ArmDelta, theta: np.ndarray, omega: np.ndarray, alpha: np.ndarray,
                  options: Options) -> ConsistentState:
    """Put the arms at ``theta`` (3,) rad moving at ``omega`` (3,) rad/s, accelerating at ``alpha`` (3,)
    rad/s^2, and close every loop: positions by Gauss-Newton on ``efc_pos`` over the other coordinates
    (the free platform included), velocities from efc_J qvel = 0, accelerations from
    efc_J qacc = -d(efc_J)/dt qvel (minimum-norm least squares: without rods the forearm spins are a null
    space). Starts from the current qpos; leaves ``data`` at the state (``mj_forward`` done)."""
    m, d = delta.model, delta.data
    dep, arm = delta.dependent_dof, delta.arm_dof
    d.qpos[delta.arm_qpos] = theta
    step = np.zeros(m.nv)
    for iteration in range(options.assembly_max_iterations + 1):
        C, C_q = _arm_residual(delta)
        if np.max(np.abs(C)) < options.assembly_tolerance:
            break
        if iteration == options.assembly_max_iterations:
            raise SolverError(f"loop closure did not converge in {options.assembly_max_iterations} "
                              f"Gauss-Newton iterations (gap {np.max(np.abs(C)):.3e} m)")
        dq, _, _ = _lstsq(C_q[:, dep], -C, options.rank_tolerance)
        step[:] = 0.0
        step[dep] = dq
        mujoco.mj_integratePos(m, d.qpos, step, 1.0)
    # One SVD of the dependent columns serves the velocities, the accelerations and (transposed) the
    # reactions of inverse_torques: minimum-norm least squares with the rank cut of _lstsq.
    U, sv, Vt = np.linalg.svd(C_q[:, dep], full_matrices=False)
    keep = sv > options.rank_tolerance * sv[0]
    svd = (U[:, keep], sv[keep], Vt[keep])
    d.qvel[:] = 0.0
    d.qvel[arm] = omega
    d.qvel[dep] = _solve_svd(svd, -C_q[:, arm] @ omega)
    mujoco.mj_forward(m, d)
    qacc = np.zeros(m.nv)
    qacc[arm] = alpha
    qacc[dep] = _solve_svd(svd, -C_q[:, arm] @ alpha - constraint_bias(delta))
    return ConsistentState(qacc, C_q, iteration, int(keep.sum()), float(sv[0] / sv[keep][-1]), svd)


def _solve_svd(svd, b: np.ndarray, transpose: bool = False) -> np.ndarray:
    """Minimum-norm least squares A x = b (or A^T x = b) from the truncated SVD (U, s, Vt) of A."""
    U, sv, Vt = svd
    if transpose:
        return U @ ((Vt @ b) / sv)
    return Vt.T @ ((U.T @ b) / sv)


def inverse_torques(delta: _ArmDelta, state: ConsistentState, options: Options) -> tuple[np.ndarray, float]:
    """Arm torques (N m), shape (3,), of the consistent state in ``data``, from MuJoCo's own dynamics.

    ``mj_inverse`` with the constraint solver disabled gives Q = M qacc + qfrc_bias - qfrc_passive (inertia,
    Coriolis, gravity: MuJoCo's own), the generalized force the motion needs. It is the arm torques plus
    the connects' reactions, Q = B tau + C_q^T lambda: the dependent rows give lambda (least squares; the
    rods make rows redundant, which leaves lambda but not tau undetermined), the arm rows tau.
    Constraints are disabled because MuJoCo's inverse of its *soft* constraints would return the
    regularized forces of its own constraint model, not the rigid reactions (MuJoCo documentation,
    "Computation: inverse dynamics"; and its inverse is documented not to match the RK4 integrator,
    google-deepmind/mujoco#1818: the state here is consistent, not the integrator's).

    Returns
    -------
    tau : ndarray, shape (3,)
    residual : float
        |C_q,dep^T lambda - Q_dep| / max(|Q|, 1 N m): the part of the motion's generalized force that no
        reaction explains (roundoff, plus the forearm spins' own inertia without rods).
    """
    m, d = delta.model, delta.data
    flag = int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d.qacc[:] = state.qacc
    m.opt.disableflags |= flag
    try:
        mujoco.mj_inverse(m, d)
    finally:
        m.opt.disableflags &= ~flag
    Q = d.qfrc_inverse.copy()
    dep, arm = delta.dependent_dof, delta.arm_dof
    J = state.C_q
    lam = _solve_svd(state.svd, Q[dep], transpose=True)
    residual = float(np.max(np.abs(J[:, dep].T @ lam - Q[dep])) / max(np.max(np.abs(Q)), 1.0))
    return Q[arm] - J[:, arm].T @ lam, residual


def _rotation_vector(quaternion: np.ndarray) -> np.ndarray:
    """Rotation vectors (rad), shape (n, 3), of unit quaternions (w, x, y, z), shape (n, 4)."""
    q = quaternion * np.where(quaternion[:, :1] < 0.0, -1.0, 1.0)  # the short way round
    sin_half = np.linalg.norm(q[:, 1:], axis=1)
    angle = 2.0 * np.arctan2(sin_half, q[:, 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(sin_half > 0.0, angle / sin_half, 2.0)
    return q[:, 1:] * scale[:, None]


def _run_arms(robot: Robot, trajectory: Trajectory, variant: dict, options: Options) -> PipelineResult:
    """drive=arms: the arms follow the closed-form angles of the path (the drive's command); see the module
    docstring. ``method=projected``: consistent states and mj_inverse torques; ``native``: a tracking
    forward simulation with those torques as feed-forward."""
    from study.delta.dynamics import require_inertia
    from study.delta.kinematics import arm_accelerations, arm_rates, inverse_kinematics

    require_inertia(robot)
    start = time.perf_counter()
    rods = variant["rods"] == "true"
    method = variant["method"]
    t, P, V, A = trajectory.t, trajectory.position, trajectory.velocity, trajectory.acceleration
    n = trajectory.n
    # The drive's command: the arm motion that puts the platform on the path (the reference kinematics).
    theta_cmd = np.unwrap(inverse_kinematics(robot, P), axis=0)
    omega_cmd = arm_rates(robot, P, theta_cmd, V)
    alpha_cmd = arm_accelerations(robot, P, theta_cmd, omega_cmd, V, A)
    dt = trajectory.dt
    substeps = substeps_per_sample(dt, options)
    delta = build_arms(robot, rods=rods, options=options, dt=dt, feedforward=True)
    m, d = delta.model, delta.data
    setup = time.perf_counter() - start

    start = time.perf_counter()
    tau_inverse = np.empty((n, 3))
    qpos = np.empty((n, m.nq))
    cond = np.empty(n)
    rank = np.empty(n, dtype=int)
    residual = np.empty(n)
    gaps = np.empty(n)
    inverse_residual = np.empty(n)
    for k in range(n):
        if k > 0:
            _warm_start(m, d, t[k] - t[k - 1])
        state = assemble_arms(delta, theta_cmd[k], omega_cmd[k], alpha_cmd[k], options)
        if k == 0:
            initial = (d.qpos.copy(), d.qvel.copy())
        gaps[k] = np.max(np.linalg.norm(d.efc_pos[:delta.rows].reshape(-1, 3), axis=1))
        tau_inverse[k], inverse_residual[k] = inverse_torques(delta, state, options)
        qpos[k] = d.qpos
        cond[k], rank[k] = state.cond, state.rank
    inverse_seconds = time.perf_counter() - start
    extra = {"tau_inverse_residual": inverse_residual}
    if method == "projected":
        theta, omega, alpha, tau = theta_cmd.copy(), omega_cmd.copy(), alpha_cmd.copy(), tau_inverse
        label = f"projected: {INVERSE_MESSAGE}"
        bad = inverse_residual > options.inverse_residual_tolerance
        if bad.any():
            k = int(np.argmax(inverse_residual))
            status, message = "inaccurate", (f"mujoco: the reactions leave {inverse_residual[k]:.3g} of the "
                                             f"generalized force unexplained at t = {t[k]:.4f} s")
        else:
            status, message = "ok", label
    else:
        # The tracking simulation: from the consistent initial state, the servo's setpoint (an activation,
        # d act/dt = ctrl) and the feed-forward torque are linear in time over each sample, as the
        # platform drive of drive=platform (module docstring); the servo's velocity term -kv omega is
        # cancelled on the command by adding kv omega_cmd to the feed-forward.
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = initial
        feed = tau_inverse + options.tracking_kv * omega_cmd
        h = np.diff(t)
        servo_act = m.actuator_actadr[delta.servo]
        feed_act = m.actuator_actadr[delta.feedforward]
        theta, omega, alpha, tau = (np.empty((n, 3)) for _ in range(4))
        for k in range(n):
            d.act[servo_act] = theta_cmd[k]
            d.act[feed_act] = feed[k]
            if k < n - 1:
                d.ctrl[delta.servo] = (theta_cmd[k + 1] - theta_cmd[k]) / h[k]
                d.ctrl[delta.feedforward] = (feed[k + 1] - feed[k]) / h[k]
            mujoco.mj_checkPos(m, d)
            mujoco.mj_checkVel(m, d)
            mujoco.mj_forward(m, d)
            mujoco.mj_checkAcc(m, d)
            qpos[k] = d.qpos
            theta[k] = d.qpos[delta.arm_qpos]
            omega[k] = d.qvel[delta.arm_dof]
            alpha[k] = d.qacc[delta.arm_dof]
            tau[k] = d.qfrc_actuator[delta.arm_dof]
            gaps[k] = np.max(np.linalg.norm(d.efc_pos[:delta.rows].reshape(-1, 3), axis=1))
            if k == n - 1:
                break
            mujoco.mj_RungeKutta(m, d, 4)
            for _ in range(substeps - 1):
                mujoco.mj_step(m, d)
        for index, warning in enumerate(d.warning):
            if warning.number:
                raise SolverError(f"MuJoCo warning {mujoco.mjtWarning(index).name} ({warning.number} times)")
        if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(tau))):
            raise SolverError("MuJoCo produced NaN in the state")
        label = TRACKING_MESSAGE
        extra["tau_servo"] = tau - tau_inverse
        status, message = _tracking_status(t, theta - theta_cmd, omega - omega_cmd, tau - tau_inverse,
                                           omega_cmd, tau_inverse, options)
        message = message or label
    solve = time.perf_counter() - start
    rotation = _rotation_vector(qpos[:, delta.platform_qpos + 3:delta.platform_qpos + 7])
    extra.update(platform_angles=rotation, platform_rotation=np.linalg.norm(rotation, axis=1))
    return PipelineResult(
        "mujoco", dict(variant), t.copy(), theta, omega, qpos[:, delta.platform_qpos:delta.platform_qpos + 3],
        gaps, cond=cond, rank=rank, alpha=alpha, tau=tau, status=status, message=message,
        setup_seconds=setup, solve_seconds=solve,
        options=dict(options.to_dict(), model=delta.settings.to_dict(), method=method, drive="arms",
                     timestep=float(m.opt.timestep), substeps=substeps, inverse_seconds=inverse_seconds,
                     label=label),
        extra=extra)


def _tracking_status(t, d_theta, d_omega, d_tau, omega_cmd, tau_cmd, options: Options):
    """``("ok", "")`` or ``("inaccurate", one line)``: the tracking simulation's errors against its own
    command (the angles it is driven to, and the feed-forward torques of MuJoCo's inverse dynamics)."""
    peak_omega = np.maximum(np.max(np.abs(omega_cmd), axis=0), np.finfo(float).tiny)
    peak_tau = np.maximum(np.max(np.abs(tau_cmd), axis=0), np.finfo(float).tiny)
    checks = (("angle", np.abs(d_theta) / options.angle_accuracy, np.abs(d_theta), "rad"),
              ("rate", np.abs(d_omega) / (options.rate_accuracy * peak_omega), np.abs(d_omega), "rad/s"),
              ("servo torque", np.abs(d_tau) / (options.torque_accuracy * peak_tau), np.abs(d_tau), "N m"))
    name, ratio, value, unit = max(checks, key=lambda c: np.max(c[1]))
    if np.max(ratio) <= 1.0:
        return "ok", ""
    k, i = np.unravel_index(np.argmax(ratio), ratio.shape)
    return "inaccurate", (f"mujoco: tracking {name} error {value[k, i]:.3g} {unit} on chain {i + 1} at "
                          f"t = {t[k]:.4f} s exceeds the promise")


def _has_dof_on_path(model: mujoco.MjModel, body: int) -> bool:
    """True if some joint between ``body`` and the world moves it."""
    while body != 0:
        if model.body_dofnum[body]:
            return True
        body = model.body_parentid[body]
    return False


def describe(robot: Robot, variant: dict) -> dict:
    """Counts read from the compiled model: bodies, joints by kind, connects, nq/nv, and the mobility
    nv - rank(C_q) with C_q = efc_J at qpos0."""
    rods = variant.get("rods", VARIANTS["rods"][0]) == "true"
    if variant.get("drive", VARIANTS["drive"][0]) == "arms":
        arms = build_arms(robot, rods=rods, feedforward=False)
        m = arms.model
        _, C_q = _arm_residual(arms)
    else:
        delta = build(robot, rods=rods)
        m = delta.model
        _, C_q = constraint_residual(delta)
    kinds = {mujoco.mjtJoint.mjJNT_FREE: "free", mujoco.mjtJoint.mjJNT_BALL: "ball",
             mujoco.mjtJoint.mjJNT_SLIDE: "slide", mujoco.mjtJoint.mjJNT_HINGE: "hinge"}
    joints: dict[str, int] = {}
    for kind in m.jnt_type:
        joints[kinds[int(kind)]] = joints.get(kinds[int(kind)], 0) + 1
    constraints: dict[str, int] = {}
    for kind in m.eq_type:
        name = mujoco.mjtEq(int(kind)).name.removeprefix("mjEQ_").lower()
        constraints[name] = constraints.get(name, 0) + 1
    rank = int(np.linalg.matrix_rank(C_q))
    mobility = m.nv - rank
    moving = sum(1 for b in range(1, m.nbody) if _has_dof_on_path(m, b))
    return {"pipeline": "mujoco", "bodies": m.nbody - 1, "moving_bodies": moving, "coordinates": m.nq,
            "nq": m.nq, "nv": m.nv,
            "joints": joints, "constraints": constraints, "constraint_rows": 3 * m.neq,
            "dof": mobility, "redundant": 3 * m.neq - rank,
            "idle_dof": mobility - 3,
            "note": ("bodies exclude the world (the static base is one); dof = nv - rank(efc_J) at qpos0 "
                     "(3 platform translations or arm angles + idle forearm spins); rank from "
                     "numpy.linalg.matrix_rank")}


def stated_accuracy(variant) -> Accuracy:
    """What ``status == "ok"`` promises per variant (``Options`` defaults).

    drive=platform: what its indicator checks (issues 5 and 11): soft constraints stepped at 1 ms, qacc
    read out; alpha within 1e-3 of the chain's peak (measured 2e-5 to 8e-5). drive=arms adds tau within
    1e-3 of the chain's peak (issue 12; measured: projected 4e-12, the tracking simulation 2e-5 to 3e-4 at
    1 ms samples, models/mujoco/README.md).
    """
    options = Options()
    accuracy = Accuracy(abs_theta=options.angle_accuracy, rel_omega=options.rate_accuracy, rel_alpha=1e-3)
    # the torque reference is the study's mass model with its rods: without them the model is another
    # mechanism, whose torques are reported (their difference is the rods' share) but not promised
    if variant.get("drive", "platform") == "arms" and variant.get("rods", "true") == "true":
        accuracy = replace(accuracy, rel_tau=options.torque_accuracy)
    return accuracy


SPEC = PipelineSpec(
    name="mujoco", run=run, describe=describe, variants=VARIANTS, label="MuJoCo", colour="tab:green",
    marker="^", styles={"drive=arms": Style("#006d2c", "v"), "drive=arms,method=projected": Style("#98df8a", "o"),
                        "rods=false": Style("#556b2f", "s")},
    # projected with the arms driven: theta, omega, alpha are the command's (the reference's), not computed
    from_reference=lambda variant: (("theta", "omega", "alpha") if variant.get("drive") == "arms"
                                    and variant.get("method") == "projected" else ()),
    summary="an MJCF Delta with equality constraints, in MuJoCo",
    # tau: drive=arms only (drive=platform has no masses: its tau stays None, its torque metrics NaN)
    quantities=("theta", "omega", "alpha", "tau"), packages=("mujoco",),
    sources=("study/pipelines/mujoco/pipeline.py", "study/pipelines/mujoco/mjcf.py"),
    accuracy=stated_accuracy,
    # a soft-constraint time stepper: errors move with the engine's solver details; 5 % with a floor
    tolerances=lambda variant: relative(5e-2, 1e-7),
)
