"""The Exudyn model of the typical Delta: its options, bodies, joints, driving and masses.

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

Masses: with a mass model (``robot.inertia``) the bodies carry it (``study_inertia``: arms with
their centre of mass and inertia about the joint, forearms and rods uniform slender rods with a tiny axial
inertia ``Options.axial_inertia``, the platform a point mass with a tiny rotational inertia) and gravity
is the model's; without one, the ``Options`` densities (they do not change the kinematics).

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
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field

import exudyn as exu
import numpy as np
from exudyn.itemInterface import SensorBody
from exudyn.utilities import InertiaCylinder, RigidBodyInertia

from study.delta.kinematics import arm_accelerations, arm_rates, inverse_kinematics
from study.delta.robot import E_Z, Robot
from study.delta.trajectory import Trajectory
from study.errors import SolverError

#: Exudyn object types -> joint kind reported by ``describe``.
JOINT_KINDS = {"JointRevoluteZ": "revolute", "JointSpherical": "spherical"}


@dataclass(frozen=True)
class ForwardSettings:
    """``mode=forward`` settings of pipeline ``exudyn`` (SI units; measured numbers in README.md; the run in
    ``forward.py``).

    Attributes
    ----------
    step : float
        Longest generalized-alpha step (s); each piece between samples and breaks takes a whole, even
        number of equal steps. 6.25e-5 s: the cycle's error is 4.2e-5 rad at 5e-4 s, second order
        (README.md: measured at this step).
    estimate : bool
        Run the step-halving estimate (a second run at twice the step).
    order : float
        Convergence order p of the estimate |y_h - y_2h| / (2^p - 1): generalized-alpha is second order.
    gap_limit : float
        Largest loop-closure gap (m) for status ``ok`` (index 3: the Newton tolerance).
    torque : callable or None
        tau(t) for an array of times -> (m, 3) N m with ``breaks`` (``study.delta.forward.TableTorque`` of a
        torque file); None: the reference torques along the path's law.
    """

    step: float = 6.25e-5
    estimate: bool = True
    order: float = 2.0
    gap_limit: float = 1e-9
    torque: object = None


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
    abs_theta, abs_omega, abs_alpha : float
        The promise of ``status == "ok"``: theta within 1e-8 rad, omega within 1e-6 rad/s (the
        acceptance thresholds) and, projected, alpha within 1e-5 rad/s^2 of the exact kinematics, as
        predicted per sample by the step's indicator (``honest_status``).
    rel_tau : float
        With a mass model: tau within this fraction of each chain's peak |tau| on the path (by
        default 1e-6). Projected, the torques are evaluated at the consistent state, so their error is that of the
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

    Mass model devices (``study_inertia``; the study's mass model has none of these inertias):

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

    Forward dynamics (variant ``mode=forward``, ``forward.py``):

    forward : ForwardSettings
        The integration step, the step-halving estimate and the torque source of a torque-driven run.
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
    abs_theta: float = 1e-8
    abs_omega: float = 1e-6
    abs_alpha: float = 1e-5
    rel_tau: float = 1e-6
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
    forward: ForwardSettings = field(default_factory=ForwardSettings)


@contextmanager
def quiet():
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


class HermitePath:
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
    path : HermitePath or None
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
    path: HermitePath | None
    drives: list
    drive: str = "platform"


def study_inertia(robot: Robot, options: Options, rods: bool = True) -> dict:
    """The study's mass model (``robot.inertia``) as one ``RigidBodyInertia`` per body kind.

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
        path = HermitePath(arm_motion(robot, trajectory), theta0)
    for i in range(3):
        arm = bodies[f"arm{i + 1}"]
        if arms_driven:
            # Joint axes = the arm's frame at t_0 (local y = e_t): locked translations and rotations, the
            # rotation about local y offset by the prescribed change of theta_i (positive theta turns the
            # arm about +e_t, see initial_states). Exudyn's JointGeneric has no offset rate (its
            # offsetUserFunction_t is not implemented): the velocity- and acceleration-level drive rows of
            # the projections are the arm's own rate and acceleration instead (StepMonitor).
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
        path = HermitePath(trajectory, P0)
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



def equation_counts(model: DeltaModel) -> tuple[dict, dict]:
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
