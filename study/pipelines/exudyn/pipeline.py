"""Pipeline ``exudyn``: the paper's *typical* Delta model (Table 1, left column) built in Exudyn.

This is the independent engine standing in for the paper's MSC Adams model (section 9). It shares only
the ``Robot`` parameters and the ``Trajectory`` with the rest of the study; bodies, joints, constraint
equations and the time integration are Exudyn's own. The consistent initial state (positions and
velocities at t = 0) comes from the loop-closure reference, as any simulation of a closed chain must
start assembled; every later sample is Exudyn's solution. ``study/pipelines/exudyn/README.md`` documents the
model and the accuracy measured.

Model (variant ``rods=true``, the default): 17 bodies -- ground, 3 arms, 6 forearms, 6 connecting rods
(two per chain, at s_ij and t_ij, d1 and d2 from b_ij along the forearms), the platform -- as
``ObjectRigidBody`` on Euler-parameter nodes (Exudyn's default). Joints: 3 arm-ground revolute (axis
e_t), 12 rod-forearm revolute (axis normal to the plane of the forearm pair), 6 arm-forearm and 6
forearm-platform spherical. ``rods=false`` drops the 6 rods and their 12 revolute joints (11 bodies).

Driving (variant ``drive``): ``platform`` (default) prescribes the platform centre's three node
coordinates by ``CoordinateConstraint`` with offset user functions (position, and its time derivative for
the velocity-level equations), a cubic Hermite interpolant of the trajectory's samples (position and
velocity), exact at every t_k. With the platform prescribed the mechanism has no degree of freedom left
(rods) or only the six idle forearm spins (no rods); the arms follow, and theta, omega, alpha are Exudyn's.
``arms`` prescribes the arm angles instead (prescribed motion, the model control engineers use): each
arm-ground joint is a ``JointGeneric`` with all six axes locked and the rotation about e_t offset by the
same Hermite interpolant of the closed-form theta_i(t) (``arm_motion``); the platform is free and its
position is Exudyn's (the kinematic check of that variant).

Masses (issue 12): with a mass model (``robot.inertia``) the bodies carry it (``study_inertia``: arms with
their centre of mass and inertia about the joint, forearms and rods uniform slender rods with a tiny axial
inertia ``Options.axial_inertia``, the platform a point mass with a tiny rotational inertia) and gravity
is the model's; without one, the ``Options`` densities (they do not change the kinematics).

Torques (with a mass model): tau_i, the actuator torque on arm i about e_t (positive increasing theta_i),
by virtual power from the drive reactions at the consistent state of each sample (``_StepMonitor``):
Exudyn's own mass matrix, forces (gravity, quadratic velocity terms) and constraint Jacobian at the
projected q, qdot, qddot. With ``drive=arms`` they are the arm drives' multipliers; with ``drive=platform``
the platform drives' multipliers (the force on the platform) mapped onto the arms. ``extra['tau_integrator']``
has the same from Exudyn's own multipliers (first order in dt; ``velocity=raw`` reports them).

Redundancy: the rods repeat what the parallelograms of spherical joints already impose; Exudyn's
``ComputeSystemDegreeOfFreedom`` finds 18 redundant equations. They are kept (the model is the typical
one, joint for joint) and handled by the dense solver ``EigenDense`` with ``ignoreSingularJacobian``,
which factorises the singular Newton matrix by full-pivoting LU (Exudyn docs, ``LinearSolverType``) and
returns one particular solution of the consistent system. The motion is unique; the Lagrange
multipliers along the 18 redundant directions are not (for a rigid over-constrained model the split of
those reactions is statically indeterminate), so individual rod-joint reactions are the solver's
choice and must not be read as physical. Without rods the Newton matrix is regular: the idle forearm
spins are free coordinates with their own axial inertia, untouched by any force (spherical joints and
gravity act on the forearm's axis), so the dynamic solver needs no extra device for them.

Solver: Exudyn's generalized-alpha (index 3) with step = the trajectory's dt. Index-3 positions meet
the constraints to the Newton tolerance, its velocities carry an O(dt^2) integration error (measured at
dt = 1 ms: 9.3e-7 rad/s on the paper's path, 5e-5 rad/s on paths at 80 deg elevation), and Exudyn's
index-2 alternative fails on the redundant model (and drifts in position without rods). So with
variant ``velocity=projected`` (default) each accepted step ends with a projection of the velocities
onto Exudyn's own velocity-level constraints C_q(q) qdot + C_t = 0 (``ComputeJacobianAE``,
``ComputeAlgebraicEquations(velocityLevel=True)``), least squares; with the platform prescribed that
fixes qdot uniquely (up to the idle spins), so omega is the exact rate of the realised pose.
``extra['omega_integrator']`` keeps the arm rates of the integrator before each projection and
``extra['velocity_correction']`` the largest |dq| removed (mixed units: m/s and 1/s of Euler-parameter
rates).

Accelerations: ``alpha`` = Exudyn's own accelerations of the arm coordinates (from the arm nodes'
Euler-parameter accelerations). The raw index-3 ones are not consistent with the acceleration-level
constraints (1.4-2.3 rad/s^2 off on rest-to-rest lines, first order in dt), so ``velocity=projected`` projects them
onto C_q qddot = gamma at the projected state (gamma by central differences of Exudyn's velocity-level
equations along qdot, the drive rows from the trajectory's acceleration; same Cholesky factor; read-out
only, the integrator keeps its own); ``velocity=raw`` keeps the raw ones (``extra['alpha_integrator']``).

Honest status: each step also computes the amplification of each arm rate by a constraint residual and
the residuals left; ``_honest_status`` turns them into ``ill-conditioned`` (a near-singular pose) or,
for raw rates, ``inaccurate``, with one line, when the promise (``Options.angle_accuracy``,
``rate_accuracy``, ``acceleration_accuracy``) is not met. ``study/pipelines/exudyn/README.md`` has the numbers.

Read-out (by body, from Exudyn sensors): theta_i from the arm body's rotation matrix (its local x axis
is the arm, its local y axis the joint axis e_t, so theta_i = atan2(-x.e_z, x.e_r)), omega_i = the arm
body's angular velocity . e_t, the platform = the platform body's position. ``residual`` per sample =
the larger of the loop-closure gap max_ij | |b_ij - c_ij| - Lf | (b_ij taken on the arm body, c_ij on
the platform body) and the platform's distance from the prescribed path (m).
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass

import exudyn as exu
import numpy as np
from exudyn.itemInterface import SensorBody
from exudyn.utilities import InertiaCylinder, RigidBodyInertia
from scipy.linalg.lapack import dpotrf, dpotrs

from study.errors import SolverError
from study.delta.kinematics import arm_accelerations, arm_rates, inverse_kinematics
from study.delta.robot import E_Z, Robot
from study.pipelines.result import PipelineResult
from study.pipelines.spec import Accuracy, PipelineSpec, Style, absolute, relative
from study.delta.trajectory import Trajectory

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
}

#: Exudyn object types -> joint kind reported by ``describe``.
JOINT_KINDS = {"JointRevoluteZ": "revolute", "JointSpherical": "spherical"}


@dataclass(frozen=True)
class Options:
    """Every setting of the pipeline (written into ``PipelineResult.options``).

    Solver (Exudyn ``SimulationSettings``; the step size is always the trajectory's dt):

    spectral_radius : float
        rho_inf of generalized-alpha (``timeIntegration.generalizedAlpha.spectralRadius``; Exudyn's
        default 0.9). Below 1 it damps the start-up oscillation of the index-3 velocities.
    newton_relative_tolerance, newton_absolute_tolerance : float
        ``timeIntegration.newton.relativeTolerance`` / ``absoluteTolerance``: 1e-10 keeps theta within
        ~1e-13 rad of loop closure (1e-8 gives ~1e-11 rad, measured).
    newton_max_iterations : int
    modified_newton : bool
        Reuse the factorised Jacobian across iterations and steps (``useModifiedNewton``); the
        factorisation dominates the cost, so this is ~8-10x faster than full Newton at the same accuracy.
    linear_solver : str
        ``LinearSolverType`` name; ``EigenDense`` (pivoting LU) is the one that accepts the singular
        Jacobian of the redundant typical model.
    ignore_singular_jacobian : bool
        ``linearSolver.ignoreSingularJacobian``: solve the redundant Newton system instead of stopping.
    projection_tolerance : float
        After each projection, max |C_q qdot + C_t| must be below this (1/s or m/s by row), else
        SolverError: a rank drop beyond the model's structural redundancy would show here (measured:
        ~1e-14 with and without rods).
    projection_regularization : float
        The projection solves the normal equations (C_q^T C_q + eps I) dq = C_q^T C_dot by Cholesky, with
        eps = this factor x mean diagonal of C_q^T C_q: the redundant rows of the typical model are
        harmless there, and without rods eps makes the forearm-spin null space (6 zero singular values)
        regular and leaves those velocity components untouched. C_q is well conditioned (cond ~ 80 at the
        paper's path), so the regularisation error is ~ eps cond^2 of a correction that is itself ~1e-6.
    dof_threshold : float
        Threshold of ``ComputeSystemDegreeOfFreedom`` (singular values / largest), Exudyn's default.
    angle_accuracy, rate_accuracy, acceleration_accuracy : float
        The promise of ``status == "ok"``: theta within 1e-8 rad, omega within 1e-6 rad/s (issue 4's
        thresholds) and, projected, alpha within 1e-5 rad/s^2 (issue 11) of the exact kinematics, as
        predicted per sample by the step's indicator (``_honest_status``).
    torque_accuracy : float
        With a mass model: tau within this fraction of each chain's peak |tau| on the path (issue 12's
        1e-6). Projected, the torques are evaluated at the consistent state, so their error is that of the
        accelerations (checked above) times the inertia (measured ~4e-9 of peak, EXUDYN.md); raw, the
        integrator's multipliers are compared per sample with the consistent ones (``inaccurate``).

    Physics without a mass model (``robot.inertia`` None: plausible values; they do not change the
    kinematics, the solver needs them; with a mass model ``study_inertia`` replaces them all):

    gravity : float
        m/s^2 along -z.
    arm_density, arm_outer_radius, arm_inner_radius : aluminium tube along the arm (kg/m^3, m).
    forearm_density, forearm_outer_radius, forearm_inner_radius : carbon-fibre tube (kg/m^3, m).
    rod_density, rod_radius : solid aluminium rod (kg/m^3, m).
    platform_density, platform_thickness : aluminium disc of radius r (kg/m^3, m).

    Mass model devices (``study_inertia``; the mass model of issue 12 has none of these inertias):

    axial_inertia : float
        kg m^2 about the own axis of each forearm and connecting rod (uniform slender rods: zero in the
        mass model; Exudyn's rigid body needs a regular tensor). The forearms and rods spin about their
        axes as the plane of a parallelogram turns, so this adds its own torque, linear in the value:
        measured 3.7e-9 of the peak |tau| at 1e-9 (3.7e-7 at 1e-7, ~1e-10 at 1e-11); 5e-8 of the
        forearm's transverse inertia.
    idle_spin_inertia : float
        kg m^2 about the forearms' own axes without rods (the spins are idle): tau changes by less than
        1e-10 of peak between 1e-9 and 1e-5 (measured), but small values slow Exudyn's Newton down and
        loosen theta (1371, 915, 653 us a sample of CPU and theta within 2.9e-9, 1e-11, 9e-11 rad at 1e-9,
        1e-7, 1e-5 on a cycloidal line): 1e-5, about the carbon tube's (1.4e-5).
    platform_rotational_inertia : float
        kg m^2, isotropic, of the point-mass platform: it does not rotate, so this does no work (tau
        unchanged to 1e-11 of peak between 1e-8 and 1e-4, measured).
    """

    spectral_radius: float = 0.9
    newton_relative_tolerance: float = 1e-10
    newton_absolute_tolerance: float = 1e-10
    newton_max_iterations: int = 25
    modified_newton: bool = True
    linear_solver: str = "EigenDense"
    ignore_singular_jacobian: bool = True
    projection_tolerance: float = 1e-9
    projection_regularization: float = 1e-12
    dof_threshold: float = 1e-12
    angle_accuracy: float = 1e-8
    rate_accuracy: float = 1e-6
    acceleration_accuracy: float = 1e-5
    torque_accuracy: float = 1e-6
    gravity: float = 9.81
    arm_density: float = 2700.0
    arm_outer_radius: float = 0.020
    arm_inner_radius: float = 0.016
    forearm_density: float = 1600.0
    forearm_outer_radius: float = 0.010
    forearm_inner_radius: float = 0.008
    rod_density: float = 2700.0
    rod_radius: float = 0.005
    platform_density: float = 2700.0
    platform_thickness: float = 0.010
    axial_inertia: float = 1e-9
    idle_spin_inertia: float = 1e-5
    platform_rotational_inertia: float = 1e-6


@contextmanager
def _quiet():
    """Silence Exudyn's console output (solver warnings, failure reports) so the CLI prints only ours;
    failures still reach the user, as one-line SolverErrors."""
    before = exu.config.printToConsole
    exu.config.printToConsole = False
    try:
        yield
    finally:
        exu.config.printToConsole = before


@dataclass(frozen=True)
class BodyState:
    """Pose and velocity of one rigid body at t = 0 (global frame; the node sits at the centre of mass).

    Attributes
    ----------
    position, velocity : ndarray, shape (3,)
        m, m/s.
    rotation : ndarray, shape (3, 3)
        Columns = the body's local axes in the global frame (local x is the body's long axis).
    angular_velocity : ndarray, shape (3,)
        rad/s, global.
    """

    position: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray
    angular_velocity: np.ndarray


def _unit_and_rate(w: np.ndarray, w_dot: np.ndarray):
    """n = w/|w| and dn/dt for a vector w(t) with rate w_dot."""
    norm = np.linalg.norm(w)
    n = w / norm
    return n, (w_dot - n * (n @ w_dot)) / norm


def initial_states(robot: Robot, P: np.ndarray, v: np.ndarray, rods: bool) -> dict[str, BodyState]:
    """The assembled pose and consistent velocities of every body, from the loop-closure reference.

    Per chain i: theta_i, omega_i by loop closure; arm tip b_i, its velocity omega_i db/dtheta. Both
    forearms of the chain are parallel to x_f = (c_ij - b_ij)/Lf (the +/- Lr/2 offsets cancel, see
    ``study.delta.robot``), and the plane of the pair is spanned by x_f and e_t, with normal
    n = x_f x e_t / |x_f x e_t| -- the axis of the rod joints. The rods lie along e_t; the rod and the
    forearms keep their orientation relative to that plane, so (derivatives of unit vectors above)
    forearm omega = x_f x dx_f/dt + (dn/dt . (x_f x n)) x_f, rod omega = (dn/dt . (e_t x n)) e_t.
    The platform translates (parallelograms keep its orientation): identity, omega = 0.

    Parameters
    ----------
    P, v : ndarray, shape (3,)
        Platform centre (m) and its velocity (m/s) at t = 0.

    Returns
    -------
    dict
        ``"arm{i}"``, ``"forearm{i}{j}"``, ``"rod{i}{k}"`` (k = 1 at s_ij, 2 at t_ij), ``"platform"``;
        i, j, k from 1.
    """
    theta = inverse_kinematics(robot, P)
    omega = arm_rates(robot, P, theta, v)
    tips = robot.arm_tips(theta)
    db_dtheta = robot.L * (-np.sin(theta)[:, None] * robot.e_r - np.cos(theta)[:, None] * E_Z)
    tip_rates = db_dtheta * omega[:, None]
    c_mid = P + robot.r_eff * robot.e_r
    states: dict[str, BodyState] = {}
    for i in range(3):
        e_r, e_t = robot.e_r[i], robot.e_t[i]
        c, s = math.cos(theta[i]), math.sin(theta[i])
        rot_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        states[f"arm{i + 1}"] = BodyState(0.5 * (robot.a[i] + tips[i]), 0.5 * tip_rates[i],
                                          np.column_stack([e_r, e_t, E_Z]) @ rot_y, omega[i] * e_t)
        x_f, x_f_dot = _unit_and_rate(c_mid[i] - tips[i], v - tip_rates[i])
        n, n_dot = _unit_and_rate(np.cross(x_f, e_t), np.cross(x_f_dot, e_t))
        m = np.cross(x_f, n)
        forearm_omega = np.cross(x_f, x_f_dot) + (n_dot @ m) * x_f
        for j, sign in ((1, 1.0), (2, -1.0)):
            b_ij = tips[i] + sign * 0.5 * robot.Lr * e_t
            states[f"forearm{i + 1}{j}"] = BodyState(b_ij + 0.5 * robot.Lf * x_f,
                                                     tip_rates[i] + 0.5 * robot.Lf * x_f_dot,
                                                     np.column_stack([x_f, n, m]), forearm_omega)
        if rods:
            t_n = np.cross(e_t, n)
            for k, d in ((1, robot.d1), (2, robot.d2)):
                states[f"rod{i + 1}{k}"] = BodyState(tips[i] + d * x_f, tip_rates[i] + d * x_f_dot,
                                                     np.column_stack([e_t, n, t_n]), (n_dot @ t_n) * e_t)
    states["platform"] = BodyState(np.asarray(P, dtype=float), np.asarray(v, dtype=float), np.eye(3),
                                   np.zeros(3))
    return states


class _HermitePath:
    """Cubic Hermite interpolant of the sampled path (position and velocity at t_k), exact at the samples.

    Exudyn calls the offset user functions at the step ends t_k (and, in the initial-acceleration
    solve, at t_0), so the prescription there is the trajectory itself; between samples it is C^1.
    On segment k, with s = (t - t_k)/h: p = c0 + c1 s + c2 s^2 + c3 s^3, c0 = p_k, c1 = h v_k,
    c2 = 3 (p_k+1 - p_k) - h (2 v_k + v_k+1), c3 = 2 (p_k - p_k+1) + h (v_k + v_k+1). The coefficients are
    plain floats: the functions run some 60 times per step, in Python.
    """

    def __init__(self, trajectory: Trajectory, reference: np.ndarray):
        h = trajectory.dt
        p = trajectory.position - reference
        v = trajectory.velocity
        c0, c1 = p[:-1], h * v[:-1]
        c2 = 3.0 * (p[1:] - p[:-1]) - h * (2.0 * v[:-1] + v[1:])
        c3 = 2.0 * (p[:-1] - p[1:]) + h * (v[:-1] + v[1:])
        # coefficients[axis][k] = (c0, c1, c2, c3) of segment k
        self.coefficients = [list(zip(*(c[:, axis].tolist() for c in (c0, c1, c2, c3)))) for axis in range(3)]
        self.t0 = float(trajectory.t[0])
        self.h = h
        self.last = trajectory.n - 2

    def _segment(self, t: float):
        k = min(max(int(math.floor((t - self.t0) / self.h)), 0), self.last)
        return k, (t - self.t0) / self.h - k

    def offset(self, t: float, axis: int) -> float:
        """Displacement of the platform from its reference position along ``axis`` (m)."""
        k, s = self._segment(t)
        c0, c1, c2, c3 = self.coefficients[axis][k]
        return c0 + s * (c1 + s * (c2 + s * c3))

    def offset_rate(self, t: float, axis: int) -> float:
        """Time derivative of ``offset`` (m/s)."""
        k, s = self._segment(t)
        _, c1, c2, c3 = self.coefficients[axis][k]
        return (c1 + s * (2.0 * c2 + s * 3.0 * c3)) / self.h


@dataclass
class DeltaModel:
    """One assembled Exudyn system and the handles the pipeline reads (model apart from the solve).

    Attributes
    ----------
    system_container, mbs : Exudyn ``SystemContainer`` and its ``MainSystem``.
    bodies : dict
        Body name (as in ``initial_states``) -> Exudyn object index.
    sensors : dict
        ``("rotation", i)``, ``("angular_velocity", i)`` (arm i = 0..2), ``("tip", i, j)``,
        ``("lower", i, j)`` (upper / lower spherical joint points on arm / platform), ``"platform"``.
    path : _HermitePath or None
        The prescription: of the platform centre (``drive`` platform) or of the arm angles (arms); None when
        nothing is prescribed.
    drives : list
        The three ``CoordinateConstraint`` objects of the platform (x, y, z) or the three arm joints
        (``JointGeneric``); empty when nothing is prescribed.
    drive : str
        ``platform``, ``arms`` or ``none``.
    """

    system_container: exu.SystemContainer
    mbs: exu.MainSystem
    bodies: dict
    sensors: dict
    path: _HermitePath | None
    drives: list
    drive: str = "platform"


def study_inertia(robot: Robot, options: Options, rods: bool = True) -> dict:
    """The study's mass model (``robot.inertia``, issue 12) as one ``RigidBodyInertia`` per body kind.

    Local frames as in ``initial_states`` (node at the body's reference point, local x the long axis):

    - arm: mass ``arm_mass`` with its centre of mass ``arm_com`` from the revolute joint along the arm, i.e.
      at local x = arm_com - L/2 from the node (the arm's middle); about the centre, parallel to the joint
      axis (local y), ``arm_inertia - arm_mass arm_com^2`` (parallel-axis theorem), so ``arm_inertia`` about
      the joint. The arm turns about that fixed axis only, so its two other principal values act on the
      bearing, not on the actuator: they get the same value (or ``Options.axial_inertia`` if it is zero).
    - forearm: a uniform slender rod, ``forearm_mass``, transverse m Lf^2/12 about its middle, and
      ``Options.axial_inertia`` about its own axis where the mass model has none (Exudyn's rigid body needs a
      regular inertia tensor; with rods the forearm's spin is driven by the parallelogram's plane, so this
      does work, measured in EXUDYN.md); without rods (``rods`` False) the spins are idle, no force moves
      them, and ``Options.idle_spin_inertia`` is used instead.
    - connecting rod: a uniform slender rod, ``rod_mass``, transverse m Lr^2/12, ``Options.axial_inertia``
      about its axis (e_t; the rod turns only about that axis).
    - platform: a point mass ``platform_mass`` with ``Options.platform_rotational_inertia`` (isotropic): the
      platform does not rotate, so at a consistent state that value does no work.
    """
    mass = robot.inertia
    tiny = options.axial_inertia
    forearm_axial = tiny if rods else options.idle_spin_inertia
    arm_centre = max(mass.arm_inertia - mass.arm_mass * mass.arm_com**2, 0.0)
    arm_other = arm_centre if arm_centre > 0.0 else tiny
    forearm_t = mass.forearm_mass * robot.Lf**2 / 12.0
    rod_t = mass.rod_mass * robot.Lr**2 / 12.0
    spin = options.platform_rotational_inertia

    def body(m, diagonal, com=(0.0, 0.0, 0.0)):
        return RigidBodyInertia(mass=m, inertiaTensor=np.diag(diagonal), com=np.array(com, dtype=float),
                                inertiaTensorAtCOM=True)

    return {
        "arm": body(mass.arm_mass, [arm_other, arm_centre, arm_other],
                    (mass.arm_com - 0.5 * robot.L, 0.0, 0.0)),
        "forearm": body(mass.forearm_mass, [forearm_axial, forearm_t, forearm_t]),
        "rod": body(mass.rod_mass, [tiny, rod_t, rod_t]),
        "platform": body(mass.platform_mass, [spin, spin, spin]),
    }


def arm_motion(robot: Robot, trajectory: Trajectory) -> Trajectory:
    """The reference arm motion of ``trajectory`` in closed form, as a ``Trajectory`` of the three arm
    angles: ``position`` theta (rad), ``velocity`` omega (rad/s), ``acceleration`` alpha (rad/s^2),
    each (n, 3) (``study.delta.kinematics``; theta unwrapped in time)."""
    P, v, a = trajectory.position, trajectory.velocity, trajectory.acceleration
    theta = np.unwrap(inverse_kinematics(robot, P), axis=0)
    omega = arm_rates(robot, P, theta, v)
    return Trajectory(trajectory.t, theta, omega, arm_accelerations(robot, P, theta, omega, v, a),
                      {"kind": "arm angles of", **trajectory.label})


def build_model(robot: Robot, trajectory: Trajectory, rods: bool, options: Options,
                prescribe: bool = True, drive: str = "platform") -> DeltaModel:
    """Build and assemble the Exudyn model at the trajectory's first sample.

    Parameters
    ----------
    rods : bool
        The typical model (connecting rods) or the same model without them.
    prescribe : bool
        Drive the model along ``trajectory`` (False: the free mechanism, for its mobility only).
    drive : str
        ``platform``: three coordinate constraints on the platform centre (arm-ground joints revolute);
        ``arms``: each arm-ground joint a generic joint with all six axes locked and the rotation about
        e_t offset by theta_i(t) - theta_i(0) (the reference angles, ``arm_motion``), the platform free.
    """
    P0, v0 = trajectory.position[0], trajectory.velocity[0]
    states = initial_states(robot, P0, v0, rods)
    system_container = exu.SystemContainer()
    mbs = system_container.AddSystem()
    ground = mbs.CreateGround(name="ground")
    gravity = [0.0, 0.0, -options.gravity]
    o = options
    inertia = {
        "arm": InertiaCylinder(density=o.arm_density, length=robot.L, outerRadius=o.arm_outer_radius,
                               innerRadius=o.arm_inner_radius, axis=0),
        "forearm": InertiaCylinder(density=o.forearm_density, length=robot.Lf,
                                   outerRadius=o.forearm_outer_radius, innerRadius=o.forearm_inner_radius,
                                   axis=0),
        "rod": InertiaCylinder(density=o.rod_density, length=robot.Lr, outerRadius=o.rod_radius, axis=0),
        "platform": InertiaCylinder(density=o.platform_density, length=o.platform_thickness,
                                    outerRadius=robot.r, axis=2),
    }
    # Plain RigidBodyInertia (same mass, centre, tensor): CreateRigidBody builds graphics from the
    # shaped InertiaCylinder otherwise, which is most of the set-up time and never shown.
    inertia = {kind: RigidBodyInertia(mass=shape.Mass(), inertiaTensor=shape.InertiaCOM(), com=shape.COM(),
                                      inertiaTensorAtCOM=True) for kind, shape in inertia.items()}
    if robot.inertia is not None:
        inertia = study_inertia(robot, options, rods)
        gravity = [0.0, 0.0, -robot.inertia.gravity]
    bodies = {}
    for name, state in states.items():
        kind = name.rstrip("0123456789")
        bodies[name] = mbs.CreateRigidBody(
            name=name, inertia=inertia[kind], referencePosition=state.position,
            referenceRotationMatrix=state.rotation, initialVelocity=state.velocity,
            initialAngularVelocity=state.angular_velocity, gravity=gravity,
            nodeType=exu.NodeType.RotationEulerParameters, show=False)

    theta0 = inverse_kinematics(robot, P0)
    upper = robot.upper_joints(theta0)
    lower = robot.lower_joints(P0)
    path = None
    drives = []
    arms_driven = prescribe and drive == "arms"
    if arms_driven:
        path = _HermitePath(arm_motion(robot, trajectory), theta0)
    for i in range(3):
        arm = bodies[f"arm{i + 1}"]
        if arms_driven:
            # Joint axes = the arm's frame at t_0 (local y = e_t): locked translations and rotations, the
            # rotation about local y offset by the prescribed change of theta_i (positive theta turns the
            # arm about +e_t, see initial_states). Exudyn's JointGeneric has no offset rate (its
            # offsetUserFunction_t is not implemented): the velocity- and acceleration-level drive rows of
            # the projections are the arm's own rate and acceleration instead (_StepMonitor).
            drives.append(mbs.CreateGenericJoint(
                name=f"arm{i + 1}_drive", itemNumbers=[ground, arm], position=robot.a[i],
                rotationMatrixAxes=states[f"arm{i + 1}"].rotation, constrainedAxes=[1, 1, 1, 1, 1, 1],
                useGlobalFrame=True, show=False,
                offsetUserFunction=lambda mbs, t, item, parameters, i=i: [0.0, 0.0, 0.0, 0.0,
                                                                          path.offset(t, i), 0.0]))
        else:
            mbs.CreateRevoluteJoint(name=f"arm{i + 1}_ground", itemNumbers=[ground, arm],
                                    position=robot.a[i], axis=robot.e_t[i], useGlobalFrame=True, show=False)
        for j in range(2):
            forearm = bodies[f"forearm{i + 1}{j + 1}"]
            mbs.CreateSphericalJoint(name=f"b{i + 1}{j + 1}", itemNumbers=[arm, forearm],
                                     position=upper[i, j], useGlobalFrame=True, show=False)
            mbs.CreateSphericalJoint(name=f"c{i + 1}{j + 1}", itemNumbers=[forearm, bodies["platform"]],
                                     position=lower[i, j], useGlobalFrame=True, show=False)
        if rods:
            for k, label in ((1, "s"), (2, "t")):
                rod = states[f"rod{i + 1}{k}"]
                for j, sign in ((1, 1.0), (2, -1.0)):
                    mbs.CreateRevoluteJoint(
                        name=f"{label}{i + 1}{j}", itemNumbers=[bodies[f"forearm{i + 1}{j}"],
                                                                bodies[f"rod{i + 1}{k}"]],
                        position=rod.position + sign * 0.5 * robot.Lr * robot.e_t[i],
                        axis=rod.rotation[:, 1], useGlobalFrame=True, show=False)

    if prescribe and drive == "platform":
        path = _HermitePath(trajectory, P0)
        for axis in range(3):
            drives.append(mbs.CreateCoordinateConstraint(
                name=f"platform_{'xyz'[axis]}", itemNumbers=[None, bodies["platform"]],
                coordinates=[None, axis],
                offsetUserFunction=lambda mbs, t, item, offset, axis=axis: path.offset(t, axis),
                offsetUserFunction_t=lambda mbs, t, item, offset, axis=axis: path.offset_rate(t, axis),
                show=False))

    sensors = {}

    def sensor(body, variable, local=(0.0, 0.0, 0.0)):
        return mbs.AddSensor(SensorBody(bodyNumber=body, localPosition=list(local),
                                        outputVariableType=variable, storeInternal=True, writeToFile=False))

    lower_local = robot.lower_joint_offsets()
    for i in range(3):
        arm = bodies[f"arm{i + 1}"]
        sensors["rotation", i] = sensor(arm, exu.OutputVariableType.RotationMatrix)
        sensors["angular_velocity", i] = sensor(arm, exu.OutputVariableType.AngularVelocity)
        for j, sign in ((0, 1.0), (1, -1.0)):
            # arm frame: local x along the arm from its centre, local y = e_t
            sensors["tip", i, j] = sensor(arm, exu.OutputVariableType.Position,
                                          (0.5 * robot.L, sign * 0.5 * robot.Lr, 0.0))
            sensors["lower", i, j] = sensor(bodies["platform"], exu.OutputVariableType.Position,
                                            lower_local[i, j])
    sensors["platform"] = sensor(bodies["platform"], exu.OutputVariableType.Position)
    mbs.Assemble()
    return DeltaModel(system_container, mbs, bodies, sensors, path, drives, drive if prescribe else "none")


def simulation_settings(options: Options, trajectory: Trajectory) -> exu.SimulationSettings:
    """Exudyn settings: fixed steps of the trajectory's dt, quiet, sensors stored in memory every step."""
    settings = exu.SimulationSettings()
    ti = settings.timeIntegration
    ti.numberOfSteps = trajectory.n - 1
    ti.startTime = float(trajectory.t[0])
    ti.endTime = float(trajectory.t[-1])
    ti.adaptiveStep = False  # a failed step is an error, never a silently halved step
    ti.verboseMode = 0
    ti.generalizedAlpha.spectralRadius = options.spectral_radius
    ti.generalizedAlpha.useIndex2Constraints = False
    ti.generalizedAlpha.useNewmark = False
    ti.newton.relativeTolerance = options.newton_relative_tolerance
    ti.newton.absoluteTolerance = options.newton_absolute_tolerance
    ti.newton.maxIterations = options.newton_max_iterations
    ti.newton.useModifiedNewton = options.modified_newton
    try:
        settings.linearSolver.solverType = exu.LinearSolverType.__members__[options.linear_solver]
    except KeyError:
        raise SolverError(f"unknown Exudyn linear solver {options.linear_solver!r}; known: "
                          f"{', '.join(exu.LinearSolverType.__members__)}") from None
    settings.linearSolver.ignoreSingularJacobian = options.ignore_singular_jacobian
    settings.solution.file.write = False
    settings.solution.sensors.writePeriod = 0.5 * trajectory.dt  # below dt: a row at every step
    settings.show.computationTime = False
    settings.show.statistics = False
    return settings


def _ep_rate_matrix(p: np.ndarray) -> np.ndarray:
    """G(p), shape (3, 4), of Euler parameters p = (p0, p1, p2, p3): the global angular velocity of a body
    is omega = 2 G(p) p_dot and its angular acceleration 2 (G(p) p_ddot + G(p_dot) p_dot) (Shabana,
    Computational Dynamics, ch. 2; the convention of Exudyn's ``NodeRigidBodyEP``, checked in the tests
    against Exudyn's own AngularVelocity output)."""
    p0, p1, p2, p3 = p
    return np.array([[-p1, p0, -p3, p2], [-p2, p3, p0, -p1], [-p3, -p2, p1, p0]])


#: Step s (s) of the central difference that gives the acceleration-level term of the velocity-level
#: constraints g(q, qdot, t) = C_q qdot + C_t: gamma = -(g(q + s qdot) - g(q - s qdot)) / (2 s) at fixed t
#: (the drive rows' explicit time part is added exactly). Truncation s^2 |d3g/ds3| / 6, with the third
#: derivative ~ |qdot|^3 / Lf^2 ~ 10, gives ~2e-10; roundoff ~1e-16 |C_q qdot| / s ~ 1e-11: both far below
#: the 1e-5 rad/s^2 figure of issue 11.
GAMMA_STEP = 1e-5

#: The cumulative Jacobian (below) is reset to zero this often (steps): its roundoff grows like
#: steps x 2.2e-16 relative, so at most ~2e-13 of C_q.
JACOBIAN_RESET_STEPS = 1000


def _norm(x: np.ndarray) -> float:
    """Euclidean norm of a vector (math.sqrt of a dot product: a fraction of np.linalg.norm's overhead)."""
    return math.sqrt(x @ x)


class _StepMonitor:
    """Post-step user function: the velocity projection, the acceleration projection (read-out), and the
    accuracy indicator of each step, with Exudyn's own constraint equations and Jacobian.

    At the step's end state (q, qdot, qddot), with C_q = Exudyn's constraint Jacobian and N = C_q^T C_q
    (Tikhonov-regularised, ``Options.projection_regularization``) factorised once by Cholesky:

    - velocities: dq = N^-1 C_q^T (C_q qdot + C_t) (least squares); ``projected`` sets qdot <- qdot - dq;
    - accelerations: gamma from ``GAMMA_STEP`` differences of Exudyn's velocity-level equations at
      (q, qdot projected), the drive rows' C_tt from the trajectory's acceleration; then
      ddq = N^-1 C_q^T (C_q qddot - gamma) and alpha from qddot - ddq (read-out only: the integrator's
      state keeps Exudyn's accelerations, which its generalized-alpha recursion uses);
    - torques (with a mass model): r = M qddot - f with Exudyn's M and f (``ComputeMassMatrix``,
      ``ComputeODE2RHS``) at (q, qdot, qddot) projected; the minimum-norm multipliers of C_q^T lambda = r
      are lambda = C_q N^-1 r (r lies in the range of C_q^T, N is regular). Along the redundant directions
      the multipliers are the factorisation's choice, but the drive rows' are unique: for an admissible
      virtual motion delta q (joint rows satisfied), delta q . r = sum_i tau_i delta omega_i, and with
      K[d, i] = c_d . N^-1 e_i (arm i's rate per unit rate of drive row d, since N^-1 c_d is the admissible
      motion of unit drive rate d; the identity for the arm drives, whose rows are the e_i) K tau =
      lambda_drive. The raw torques take Exudyn's own multipliers
      (M qddot + C_q^T lambda = f, hence the sign) at the integrator's state;
    - arm drive (``drive=arms``): the generic joints' rotation rows are replaced by omega . (u_x, e_t, u_z)
      = (0, omega_ref, 0) and their acceleration-level form (see ``step``);
    - indicator: the amplification of arm i's rate by a constraint residual, a_i = sqrt(e_i^T N^-1 e_i)
      with e_i the linear map qdot -> omega_i (it equals the norm of row e_i of C_q^+ and ignores the
      idle forearm spins, which no arm sees), and the residuals left (``run`` turns them into the status).

    Lean: the AE Jacobian is read from a second solver object that only evaluates; ComputeJacobianAE adds
    into that object's matrix, so instead of zeroing the 242 x 242 matrix every step the previous sum is
    subtracted (reset every ``JACOBIAN_RESET_STEPS``); LAPACK is called directly.
    """

    def __init__(self, model: "DeltaModel", settings: exu.SimulationSettings, trajectory: Trajectory,
                 robot: Robot, options: Options, projected: bool):
        mbs = model.mbs
        self.projected = projected
        self.evaluator = exu.MainSolverImplicitSecondOrder()
        self.evaluator.InitializeSolver(mbs, settings)
        self.n_ode2 = mbs.systemData.ODE2Size()
        n_total = self.n_ode2 + mbs.systemData.AEsize()
        self.zeros = np.zeros((n_total, n_total))
        self.previous = None
        self.steps_since_reset = 0
        self.regularization = options.projection_regularization
        self.dt = trajectory.dt
        self.t0 = float(trajectory.t[0])
        self.acceleration = trajectory.acceleration
        # Arm i: its 4 Euler-parameter coordinates (3, 4) and their reference values; B_i (4, 4) with
        # 2 e_t . G(p) = p B_i, i.e. B_i[m, j] = 2 e_t . G(unit_m)[:, j].
        self.arm_ep = np.array([np.asarray(mbs.systemData.GetObjectLTGODE2(model.bodies[f"arm{i + 1}"]))[3:7]
                                for i in range(3)])
        reference = np.asarray(mbs.systemData.GetODE2Coordinates(configuration=exu.ConfigurationType.Reference))
        self.arm_ep_reference = reference[self.arm_ep]
        self.arm_bilinear = np.array([[2.0 * robot.e_t[i] @ _ep_rate_matrix(unit) for unit in np.eye(4)]
                                      for i in range(3)])
        self.maps = np.zeros((self.n_ode2, 3))  # column i: e_i, the map qdot -> omega_i
        self.map_index = (self.arm_ep.ravel(), np.repeat(np.arange(3), 4))
        platform = np.asarray(mbs.systemData.GetObjectLTGODE2(model.bodies["platform"]))
        self.arms = model.drive == "arms"
        # the drive's equation of each coordinate constraint (platform), or the locked rotation about the
        # joint's local y = e_t of each arm's generic joint (its rows: 3 translations, then rotations x, y, z)
        self.drive_rows = np.array([mbs.systemData.GetObjectLTGAE(drive)[4 if self.arms else 0]
                                    for drive in model.drives])
        self.drive_columns = platform[:3]
        if self.arms:
            motion = arm_motion(robot, trajectory)
            self.arm_rate, self.arm_acceleration = motion.velocity, motion.acceleration
            self.rotation_rows = np.array([mbs.systemData.GetObjectLTGAE(drive)[3:6]
                                           for drive in model.drives]).ravel()
            # the joints' axes (u_x, e_t, u_z) = the arms' frames at t_0 (fixed in ground), and the bilinear
            # forms of omega . u in the Euler parameters, as for e_t above: shape (arm, axis, 4, 4)
            start = initial_states(robot, trajectory.position[0], trajectory.velocity[0], False)
            axes = [start[f"arm{i + 1}"].rotation for i in range(3)]
            self.arm_axis_bilinear = np.array([[[2.0 * axes[i][:, a] @ _ep_rate_matrix(unit)
                                                 for unit in np.eye(4)] for a in range(3)] for i in range(3)])
            self.rotation_index = (np.repeat(np.arange(9), 4), np.repeat(self.arm_ep, 3, axis=0).ravel())
        n = trajectory.n
        self.omega_integrator = np.full((n, 3), np.nan)
        self.alpha_integrator = np.full((n, 3), np.nan)
        self.alpha = np.full((n, 3), np.nan)
        self.amplification = np.full((n, 3), np.nan)
        self.correction = np.full(n, np.nan)
        self.rate_correction = np.full((n, 3), np.nan)
        self.velocity_residual = np.full(n, np.nan)
        self.acceleration_residual = np.full(n, np.nan)
        self.position_residual = np.full(n, np.nan)
        self.torques = robot.inertia is not None
        self.tau = np.full((n, 3), np.nan)
        self.tau_integrator = np.full((n, 3), np.nan)
        self.error: str | None = None
        self.done_first = False

    def __call__(self, mbs, t: float) -> bool:
        # Exudyn replaces an exception raised here by a generic message: keep ours and stop the solve.
        try:
            self.step(mbs, int(round((t - self.t0) / self.dt)))
        except Exception as exc:  # reported by run() as a SolverError with this text
            self.error = f"velocity projection failed at t = {t:.4f} s: {type(exc).__name__}: {exc}"
            return False
        return True

    def first_sample(self, mbs, t: float) -> bool:
        """Pre-step user function: the sample at t_0 (the assembled state and Exudyn's initial
        accelerations) at the start of the first step; nothing at later steps."""
        if self.done_first:
            return True
        self.done_first = True
        return self(mbs, t)

    def _jacobian(self, mbs) -> np.ndarray:
        """C_q at the current state, shape (AE rows, ODE2 coordinates)."""
        ev = self.evaluator
        if self.previous is None or self.steps_since_reset == JACOBIAN_RESET_STEPS:
            ev.SetSystemJacobian(self.zeros)
            self.previous, self.steps_since_reset = 0.0, 0
        ev.ComputeJacobianAE(mbs, 1.0, 0.0, 1.0, False)
        total = ev.GetSystemJacobian()[self.n_ode2:, :self.n_ode2]
        C_q = total - self.previous
        self.previous = total
        self.steps_since_reset += 1
        return C_q

    def step(self, mbs, k: int) -> None:
        data, ev, n2 = mbs.systemData, self.evaluator, self.n_ode2
        q = data.GetODE2Coordinates()
        qd = data.GetODE2Coordinates_t()
        qdd = data.GetODE2Coordinates_tt()
        C_q = self._jacobian(mbs)
        ev.ComputeAlgebraicEquations(mbs, False)
        self.position_residual[k] = _norm(ev.GetSystemResidual()[n2:])
        ev.ComputeAlgebraicEquations(mbs, True)
        C_dot = np.array(ev.GetSystemResidual()[n2:])
        # Arm i's rate is linear in its Euler-parameter rates: omega_i = 2 e_t . G(p) p_dot = p_dot . row_i
        # with row_i = p B_i (G is linear in p); the maps e_i are these rows placed in the arms' columns.
        p = self.arm_ep_reference + q[self.arm_ep]
        rows = np.matmul(p[:, None, :], self.arm_bilinear)[:, 0]
        self.maps[self.map_index] = rows.ravel()
        if self.arms:
            # The generic joints' rotation rows become omega_i . (u_x, e_t, u_z) = (0, omega_ref,i(t_k), 0)
            # (u_x, u_z: the joint's fixed axes normal to e_t): Exudyn's generic joint has no offset rate,
            # and its velocity-level rotation rows drift from its position-level ones as the offset grows
            # (measured 2e-10 at 0.6 rad). Positions stay Exudyn's; its own rows give the raw torques below.
            axis_rows = np.matmul(p[:, None, None, :], self.arm_axis_bilinear)[:, :, 0]  # (arm, axis, 4)
            rotation = np.zeros((9, n2))
            rotation[self.rotation_index] = axis_rows.ravel()
            exudyn_rotation_rows = C_q[self.rotation_rows].copy()
            C_q[self.rotation_rows] = rotation
            target = np.zeros((3, 3))
            target[:, 1] = self.arm_rate[k]
            C_dot[self.rotation_rows] = rotation @ qd - target.ravel()

        normal = C_q.T @ C_q
        normal.flat[::n2 + 1] += self.regularization * np.trace(normal) / n2
        factor, info = dpotrf(normal, lower=False, clean=False, overwrite_a=True)
        if info != 0:
            raise SolverError(f"Cholesky of the projection's normal matrix failed (LAPACK info {info})")

        def solve(rhs):
            x, solve_info = dpotrs(factor, rhs, lower=False)
            if solve_info != 0:
                raise SolverError(f"projection solve failed (LAPACK info {solve_info})")
            return x

        dq = solve(C_q.T @ C_dot)
        qd_projected = qd - dq
        self.omega_integrator[k] = (rows * qd[self.arm_ep]).sum(axis=1)
        self.rate_correction[k] = np.abs((rows * dq[self.arm_ep]).sum(axis=1))
        self.correction[k] = np.max(np.abs(dq))
        # what is left of the velocity-level constraints after the projection: C_q (qdot - dq) + C_t
        self.velocity_residual[k] = _norm(C_dot - C_q @ dq)
        inverse_maps = solve(self.maps)  # N^-1 e_i, shape (n2, 3)
        self.amplification[k] = np.sqrt(np.maximum((self.maps * inverse_maps).sum(axis=0), 0.0))
        self.alpha_integrator[k] = self._arm_accelerations(rows, qd, qdd)
        if self.torques:
            # Virtual power (class docstring): K[d, i] = c_d . N^-1 e_i, arm i's rate per unit rate of drive
            # row d along the admissible motion; K tau = lambda_d for drive multipliers lambda_d of
            # C_q^T lambda = M qddot - f. Exudyn's own enter its equations as M qddot + C_q^T lambda = f.
            drive_map = C_q[self.drive_rows] @ inverse_maps
            raw_multipliers = data.GetAECoordinates()[self.drive_rows]
            if self.arms:
                # N^-1 e_i is the admissible motion per unit arm rate i (the e_i are rows of C_q here), so
                # tau_i = -sum_d (c_d . N^-1 e_i) lambda_d over Exudyn's own rotation rows c_d of the arm
                # joints: all three, as its rows about u_x and u_z need not be exactly normal to that
                # motion at large offsets (see above)
                self.tau_integrator[k] = -(exudyn_rotation_rows @ inverse_maps).T @ \
                    data.GetAECoordinates()[self.rotation_rows]
            else:
                self.tau_integrator[k] = np.linalg.solve(drive_map, -raw_multipliers)
        if not (self.projected or self.torques):
            return
        data.SetODE2Coordinates_t(qd_projected)
        # gamma at (q, qdot projected): differences of the velocity-level equations along qdot.
        data.SetODE2Coordinates(q + GAMMA_STEP * qd_projected)
        ev.ComputeAlgebraicEquations(mbs, True)
        ahead = ev.GetSystemResidual()[n2:]
        data.SetODE2Coordinates(q - GAMMA_STEP * qd_projected)
        ev.ComputeAlgebraicEquations(mbs, True)
        gamma = (ev.GetSystemResidual()[n2:] - ahead) / (2.0 * GAMMA_STEP)
        data.SetODE2Coordinates(q)
        if self.arms:
            # rotation rows 2 u . G(p) p_dot = (0, omega_ref,i, 0): 2 u . G(p) p_ddot = (0, alpha_ref,i, 0)
            # (the term 2 u . G(p_dot) p_dot vanishes identically)
            target = np.zeros((3, 3))
            target[:, 1] = self.arm_acceleration[k]
            gamma[self.rotation_rows] = target.ravel()
        else:
            # drive rows c (q_axis - offset(t)): c q_ddot = c a_P(t), the path's own acceleration at t_k
            gamma[self.drive_rows] = C_q[self.drive_rows, self.drive_columns] * self.acceleration[k]
        qdd_projected = qdd - solve(C_q.T @ (C_q @ qdd - gamma))
        self.acceleration_residual[k] = _norm(C_q @ qdd_projected - gamma)
        self.alpha[k] = self._arm_accelerations(rows, qd_projected, qdd_projected)
        if self.torques:
            # Exudyn's own M and f (gravity, quadratic velocity terms) at the consistent state (q, qdot and
            # qddot projected); qdot is already set, qddot is not needed by either.
            ev.ComputeMassMatrix(mbs)
            ev.ComputeODE2RHS(mbs)
            inertial = ev.GetSystemMassMatrix() @ qdd_projected - ev.GetSystemResidual()[:n2]
            # minimum-norm multipliers C_q N^-1 (M qddot - f) of C_q^T lambda = M qddot - f; their drive rows
            # are unique (the redundancy lies in the joint rows), the torques follow by virtual power.
            self.tau[k] = np.linalg.solve(drive_map, C_q[self.drive_rows] @ solve(inertial))
        if not self.projected:
            # raw: the consistent torques above are the indicator only; the integrator keeps its own rates
            data.SetODE2Coordinates_t(qd)

    def _arm_accelerations(self, rows: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """alpha_i = 2 e_t . (G(p) p_ddot + G(p_dot) p_dot) = p_ddot . row_i + p_dot B_i p_dot, shape (3,)."""
        p_dot = qd[self.arm_ep]
        quadratic = np.matmul(np.matmul(p_dot[:, None, :], self.arm_bilinear), p_dot[:, :, None])[:, 0, 0]
        return (rows * qdd[self.arm_ep]).sum(axis=1) + quadratic


def _stored(mbs, sensor, n: int, t: np.ndarray) -> np.ndarray:
    """Values of a stored sensor, shape (n, m); SolverError unless it has exactly one row per sample."""
    data = np.asarray(mbs.GetSensorStoredData(sensor))
    if data.ndim != 2 or data.shape[0] != n or not np.allclose(data[:, 0], t, rtol=0.0, atol=1e-9):
        raise SolverError(f"exudyn: sensor {sensor} stored {data.shape[0] if data.ndim == 2 else 0} rows for "
                          f"{n} samples")
    return data[:, 1:]


def _honest_status(t: np.ndarray, monitor: "_StepMonitor", robot: Robot, options: Options,
                   projected: bool) -> tuple[str, str]:
    """``("ok", "")`` or a non-ok status and one line, from the predicted errors of each sample.

    With a_i the amplification of arm i's rate by a constraint residual (``_StepMonitor``), the first-order
    errors the step leaves are: theta_i ~ a_i |C| (the position-level residual, 2-norm), omega_i ~
    a_i (|C_q qdot + C_t| + |d C_q| |qdot|) with |d C_q| ~ |d theta| / min(L, Lf) (a rotation error of a
    link of length l moves its joint rows by l d theta, per unit of length), and for ``velocity=raw`` the
    arm-rate correction the projection would have made (the integrator's own rate error). ``ill-conditioned``
    when a large a_i (a near-singular pose) carries roundoff-level residuals beyond the promise,
    ``inaccurate`` when the raw rates miss it.
    """
    a = monitor.amplification
    angle_error = a * monitor.position_residual[:, None]
    speed = np.max(np.abs(monitor.omega_integrator), axis=1, keepdims=True)
    rate_error = a * (monitor.velocity_residual[:, None] + angle_error * speed / min(robot.L, robot.Lf))
    alpha_error = a * monitor.acceleration_residual[:, None]
    checks = [("ill-conditioned", "angle", angle_error, options.angle_accuracy, "rad"),
              ("ill-conditioned", "rate", rate_error, options.rate_accuracy, "rad/s")]
    if projected:
        checks.append(("ill-conditioned", "acceleration", alpha_error, options.acceleration_accuracy, "rad/s^2"))
    else:
        checks.append(("inaccurate", "raw rate", monitor.rate_correction, options.rate_accuracy, "rad/s"))
        if monitor.torques:
            # the raw torques against those of the consistent state (computed as the indicator), relative
            # to the chain's peak |tau| on the path
            peak = np.max(np.abs(monitor.tau), axis=0)
            checks.append(("inaccurate", "raw torque", np.abs(monitor.tau_integrator - monitor.tau) / peak,
                           options.torque_accuracy, "of the chain's peak |tau|"))
    for status, what, error, promise, unit in checks:
        worst = np.nanmax(error)
        if not worst <= promise:
            k, i = np.unravel_index(np.nanargmax(error), error.shape)
            return status, (f"exudyn: predicted {what} error {worst:.3g} {unit} > {promise:g} on chain {i + 1} "
                            f"at t = {t[k]:.4f} s (rate amplification {a[k, i]:.3g} of the constraint residual)")
    return "ok", ""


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
    rods = variant["rods"] == "true"
    projected = variant["velocity"] == "projected"
    n = trajectory.n
    if n < 2:
        raise SolverError("exudyn: the trajectory needs at least two samples (one time step)")
    with _quiet():
        start = time.perf_counter()
        model = build_model(robot, trajectory, rods, options, drive=variant["drive"])
        settings = simulation_settings(options, trajectory)
        mbs = model.mbs
        monitor = _StepMonitor(model, settings, trajectory, robot, options, projected)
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
            # kept its whole Exudyn system alive (~2.2 MiB per case, issue 14).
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
    status, message = _honest_status(t, monitor, robot, options, projected)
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


def _equation_counts(model: DeltaModel) -> tuple[dict, dict]:
    """Joints by kind and constraint equations by category, read from the assembled Exudyn system."""
    mbs = model.mbs
    joints: dict[str, int] = {}
    constraints: dict[str, int] = {}
    for index in range(mbs.systemData.NumberOfObjects()):
        kind = mbs.GetObject(index)["objectType"]
        n_equations = len(mbs.systemData.GetObjectLTGAE(index))
        if kind == "JointGeneric":
            # a driven arm-ground joint (drive=arms): a revolute joint's 5 equations and the drive's 1
            joints["revolute"] = joints.get("revolute", 0) + 1
            constraints["revolute"] = constraints.get("revolute", 0) + n_equations - 1
            constraints["prescribed_arms"] = constraints.get("prescribed_arms", 0) + 1
            continue
        if kind in JOINT_KINDS:
            joints[JOINT_KINDS[kind]] = joints.get(JOINT_KINDS[kind], 0) + 1
            category = JOINT_KINDS[kind]
        elif kind == "ConnectorCoordinate":
            category = "prescribed_platform"
        else:
            continue
        constraints[category] = constraints.get(category, 0) + n_equations
    euler = sum(len(mbs.systemData.GetNodeLTGAE(i)) for i in range(mbs.systemData.NumberOfNodes()))
    constraints["euler_parameter_norm"] = euler
    return joints, constraints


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
    with _quiet():
        driven = build_model(robot, at_home, rods, options, prescribe=True, drive=drive)
        free = build_model(robot, at_home, rods, options, prescribe=False)
        dof_driven = driven.mbs.ComputeSystemDegreeOfFreedom(settings, threshold=options.dof_threshold)
        dof_free = free.mbs.ComputeSystemDegreeOfFreedom(settings, threshold=options.dof_threshold)
        joints, constraints = _equation_counts(driven)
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


def _accuracy(variant: dict) -> Accuracy:
    # What its indicator checks (Options.angle_accuracy, rate_accuracy, acceleration_accuracy; issues 4
    # and 11) with velocities and accelerations projected; the raw generalized-alpha rates carry an O(dt^2)
    # error and the raw accelerations an O(dt) one: their status reports it against the same figures.
    # Torques are promised against the study's reference (its mass model with the rods) for the typical
    # model with rods only: without rods it is another mechanism (the difference is the rods' share).
    o = Options()
    rel_tau = o.torque_accuracy if variant["rods"] == "true" else None
    return Accuracy(abs_theta=o.angle_accuracy, abs_omega=o.rate_accuracy, abs_alpha=o.acceleration_accuracy,
                    rel_tau=rel_tau)


def _tolerances(variant: dict):
    # Newton converged to a tolerance, not to roundoff: a decade below the stated accuracy. The raw
    # rates' O(dt^2) error is deterministic: relative 1e-3.
    # Torques (N m, and of the chain's peak): measured ~6e-8 N m and ~4e-9 of peak, reproducible to
    # ~1e-11 N m between Newton settings; a decade below the stated 1e-6 of peaks of order 10 N m.
    if variant["velocity"] == "projected":
        return absolute(theta=1e-9, omega=1e-7, alpha=1e-6, tau=1e-7, residual=1e-9)
    return relative(1e-3, 1e-10)


SPEC = PipelineSpec(
    name="exudyn", run=run, describe=describe, variants=VARIANTS, label="Exudyn (typical model)",
    marker="s", styles={"rods=false": Style("#ff9896", "o"), "velocity=raw": Style("#800000", "v")},
    colour="tab:red", summary="the typical model with connecting rods, in Exudyn",
    quantities=("theta", "omega", "alpha", "tau"), packages=("exudyn",),
    sources=("study/pipelines/exudyn/pipeline.py",),
    accuracy=_accuracy, tolerances=_tolerances,
)
