"""The D3S-800 Delta as MJCF, generated from a ``Robot`` (``models/d3s800.toml`` is the source of truth).

``robot_xml(robot)`` writes the robot file committed as ``models/mujoco/d3s800.xml`` (a test checks the
committed file equals what this module writes now); ``scene_xml()`` writes ``models/mujoco/scene.xml``,
which only includes the robot and adds a light and a floor (mujoco_menagerie layout). Regenerate both
with ``python -m study.pipelines.mujoco.mjcf``.

The kinematic tree, in the frames of ``study.delta.robot`` (chain i at plan angle alpha_i; e_r, e_t, e_z):

- ``arm{i}``: a hinge at a_i = R e_r about +e_t. A positive rotation about +e_t turns e_r towards -e_z,
  so the hinge angle *is* theta_i (positive down) and the arm tip is b_i = a_i + L (cos theta e_r -
  sin theta e_z).
- ``forearm{i}{j}``: a ball joint at b_ij = b_i +/- (Lr/2) e_t (j = 1: +). The body frame is the arm
  frame turned about e_t by beta so that its -z axis runs along the forearm from b_ij to c_ij at home
  (at home c_ij - b_ij has no e_t component, ``Robot.lower_joint_offsets``), hence the forearm's far end
  is the point (0, 0, -Lf) and its y axis is e_t.
- ``platform``: three slide joints along the base axes from its home P0 = ``Robot.home`` (no rotation
  dofs: a Delta platform only translates). Slide coordinates are P - P0. Each slide carries an actuator
  ``drive_{x,y,z}`` with integrator dynamics (force = act, d act/dt = ctrl): the pipeline's feed-forward
  force, linear in time over each step.
- ``upper_rod{i}``, ``lower_rod{i}`` (typical model, ``rods=True``): the connecting rods at
  s_ij = b_ij + d1 u and t_ij = b_ij + d2 u (u the forearm direction), each on a hinge whose axis is the
  forearm frame's x axis, i.e. normal to the plane of the forearm pair. The upper rod hangs from forearm
  i1 and the lower rod from forearm i2, so that each forearm's spin about its own axis is locked by one
  rod (a rod hinged on a forearm cannot follow that forearm's spin and still meet the other forearm).

Loops are closed with ``<equality><connect>`` given by body and anchor (anchor in body1's frame; MuJoCo
places the matching point on body2 where the anchor sits at qpos0), so the assembled home pose is the
model's reference pose qpos0: each forearm to the platform at c_ij (anchor (0, 0, -Lf)), and the free
end of each rod to the other forearm of its chain (a ball there; the rod's hinge is its revolute joint).
MJCF reference: https://mujoco.readthedocs.io/en/stable/XMLreference.html (equality/connect, solref,
solimp).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from study.errors import ParameterError
from study.delta.robot import Robot
from study.paths import MODELS

#: Where the committed MJCF lives, and its file names.
MUJOCO_MODELS = MODELS / "mujoco"
ROBOT_FILE = "d3s800.xml"
RIG_FILE = "d3s800_rig.xml"
SCENE_FILE = "scene.xml"

#: A moving body needs mass and inertia above MuJoCo's mjMINVAL (1e-15) or the compiler refuses it. A zero
#: mass of the robot file becomes MIN_MASS (kg): 1e-9 of the smallest assumed mass (0.02 kg), far below
#: the 1e-3 torque figure; MIN_INERTIA (kg m^2) floors an inertia that would be zero or rounded to zero,
#: 1e3 above mjMINVAL so that the written digits never bring it down to the bound.
MIN_MASS = 1e-9
MIN_INERTIA = 1e-12

#: Numbers are written with this many significant digits: far below the study's 1e-5 rad tolerance, and
#: enough that the connect anchors (placed by MuJoCo at qpos0) sit within 1e-12 m of the geometry.
DIGITS = 15


@dataclass(frozen=True)
class ModelSettings:
    """Everything in the MJCF that is not geometry: solver, softness, inertia. SI units.

    The paper is kinematic and gives no masses; the inertias below are nominal (thin tubes of plausible
    mass) and do not enter the kinematic answer except through the soft-constraint errors. See
    ``models/mujoco/README.md`` for the measured effect of each choice.

    Attributes
    ----------
    timestep : float
        Integration step (s). The pipeline sets it from the trajectory's sample interval and
        ``Options.max_timestep`` at run time; 1 ms (the paper's sample interval) is written into the file.
    integrator : str
        MJCF ``option/integrator``. RK4: with no contacts and smooth motion it is the most accurate per
        unit of cost here (the convergence table in ``models/mujoco/README.md``).
    solref : tuple of 2 floats
        Equality softness (timeconst s, dampratio) for every connect: timeconst = 4 timestep (MuJoCo's
        floor is 2 timestep: it clamps smaller values up unless ``refsafe`` is off), the measured best
        with RK4 (at 2 timestep the omega error is 10 times larger, at 6 and more the theta error
        grows; models/mujoco/README.md); dampratio 1 = critically damped return of a loop gap.
    solimp : tuple of 5 floats
        Equality impedance (dmin, dmax, width m, midpoint, power): d = 0.9999 makes the connects nearly
        hard (the regularizer R = (1 - d)/d A_ii, so 1e-4 of the constraint's own inertia).
    arm_mass, forearm_mass, rod_mass, platform_mass : float
        Body masses (kg). The platform is heavy so that the chains' reactions barely disturb the driven
        motion (it is pushed along the path by a feed-forward force, see ``study.pipelines.mujoco.rig``).
    tube_radius : float
        Wall radius of the thin-walled tubes whose inertia the arms, forearms and rods carry (m).
    platform_thickness : float
        Thickness of the solid disc whose inertia the platform carries (m); nonzero keeps the disc
        strictly inside MuJoCo's triangle inequality A + B >= C.
    ball_damping, ball_armature : float
        Damping (N m s/rad) and armature (kg m^2) of the forearm ball joints: the spin of a forearm about
        its own axis is an idle motion when there are no rods, and this keeps it from wandering (the
        slide-driven rig only: the arm-actuated robot's joints are frictionless, as in the mass model).
    forearm_axial_inertia : float
        Arm-actuated robot: a forearm's (and a rod's) inertia about its own axis (kg m^2). The mass model
        has none; MuJoCo refuses a moving body's inertia below mjMINVAL = 1e-15 (measured: 1e-15 accepted,
        1e-16 refused), so 1e-12 = ``MIN_INERTIA``, with a margin of 1e3 for the written digits. Its effect
        on the torques is proportional to it, 3.3e-3 of the chain's peak per 1e-3 kg m^2 on the
        pick-and-place cycle, mostly through the rods, which spin about their own axis with their forearm's
        swing (``models/mujoco/README.md``): 3e-12 of the peak here, roundoff; forward simulations with
        and without rods run as well as with 1e-6 kg m^2. Capped at the body's transverse inertia.
    servo_kp, servo_kv : float
        Arm-actuated robot: gains of each arm's ``position`` servo, N m/rad and N m s/rad. With the arm
        and its share of the chain (estimated 0.15 kg m^2 at home) they give ~58 rad/s (9 Hz) and a
        damping ratio ~0.6: a plain servo for a user of the model (not tuned further). The pipeline's
        tracking simulation replaces them by ``Options.tracking_kp``, ``tracking_kv``.
    """

    timestep: float = 1e-3
    integrator: str = "RK4"
    solref: tuple[float, float] = (4e-3, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.9999, 0.9999, 0.001, 0.5, 2.0)
    arm_mass: float = 0.5
    forearm_mass: float = 0.1
    rod_mass: float = 0.01
    platform_mass: float = 1e7
    tube_radius: float = 0.01
    platform_thickness: float = 0.01
    ball_damping: float = 1e-4
    ball_armature: float = 1e-5
    forearm_axial_inertia: float = 1e-12
    servo_kp: float = 500.0
    servo_kv: float = 10.0

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def fmt(*values: float, digits: int = DIGITS) -> str:
    """Space-separated numbers, ``digits`` significant digits, ``-0`` written as ``0``."""
    return " ".join(f"{(0.0 if abs(v) < 1e-15 else float(v)):.{digits}g}" for v in values)


def forearm_tilt(robot: Robot) -> float:
    """beta (rad): the forearm frame is the arm frame turned by beta about e_t so that its -z axis runs
    from b_ij to c_ij at home (theta = 0, P = ``robot.home``)."""
    horizontal = robot.R + robot.L - robot.r_eff
    return math.atan2(horizontal, -robot.home[2])


def _tube_inertia(mass: float, length: float, radius: float, axis: int) -> tuple[float, float, float]:
    """Principal inertias (kg m^2) of a thin-walled tube of ``length`` and wall ``radius`` along body axis
    ``axis`` (0, 1, 2): axial m rho^2, transverse m (rho^2 / 2 + l^2 / 12) (a thin cylindrical shell).

    A physical body's principal inertias satisfy the triangle inequality A + B >= C, which MuJoCo checks
    at compile time; here the margin is strict for every positive length: about the axis,
    2 transverse - axial = m l^2 / 6 > 0, and about a transverse axis, transverse + axial > transverse.
    """
    transverse = mass * (radius**2 / 2.0 + length**2 / 12.0)
    out = [transverse, transverse, transverse]
    out[axis] = mass * radius**2
    return tuple(out)


def _disc_inertia(mass: float, radius: float, thickness: float) -> tuple[float, float, float]:
    """Principal inertias (kg m^2) of a solid disc (cylinder of ``radius`` and ``thickness``, axis z):
    m (3 r^2 + h^2) / 12 twice and m r^2 / 2. A + B - C = m h^2 / 6 > 0: a disc of zero thickness would
    sit exactly on MuJoCo's triangle-inequality bound, where rounding the written numbers can break it
    (an earlier bug: 7 of 20 random geometries refused)."""
    transverse = mass * (3.0 * radius**2 + thickness**2) / 12.0
    return transverse, transverse, mass * radius**2 / 2.0


class _Writer:
    """Lines of XML with 2-space indentation."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.depth = 0

    def line(self, text: str) -> None:
        self.lines.append("  " * self.depth + text if text else "")

    def open(self, text: str) -> None:
        self.line(text)
        self.depth += 1

    def close(self, tag: str) -> None:
        self.depth -= 1
        self.line(f"</{tag}>")

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


DRIVES = ("platform", "arms")


@dataclass(frozen=True)
class _Inertials:
    """Mass (kg), centre of mass (m, body frame) and principal inertias (kg m^2) of each body kind."""

    arm: tuple
    forearm: tuple
    rod: tuple
    platform: tuple


def _rig_inertials(robot: Robot, s: ModelSettings) -> _Inertials:
    """The slide-driven rig's nominal thin tubes and its heavy drive inertia (``ModelSettings``)."""
    span = robot.Lr / 2.0
    return _Inertials(
        arm=(s.arm_mass, (robot.L / 2, 0.0, 0.0), _tube_inertia(s.arm_mass, robot.L, s.tube_radius, 0)),
        forearm=(s.forearm_mass, (0.0, 0.0, -robot.Lf / 2),
                 _tube_inertia(s.forearm_mass, robot.Lf, s.tube_radius, 2)),
        rod=(s.rod_mass, span, _tube_inertia(s.rod_mass, robot.Lr, s.tube_radius, 1)),
        platform=(s.platform_mass, (0.0, 0.0, 0.0), _disc_inertia(s.platform_mass, robot.r, s.platform_thickness)))


def _robot_inertials(robot: Robot, s: ModelSettings) -> _Inertials:
    """The mass model of ``robot.inertia`` as MuJoCo inertials.

    - arm: ``arm_mass`` at ``arm_com`` along the arm; about the hinge axis (body y) ``arm_inertia``, i.e.
      ``arm_inertia - arm_mass arm_com^2`` about the centre of mass (parallel axes); the other two principal
      inertias do not enter (the arm turns about its fixed hinge only): a thin tube's along the arm and
      the hinge value across it, which satisfies MuJoCo's triangle inequality;
    - forearm: a uniform slender rod, m Lf^2 / 12 transverse about its middle; about its own axis the
      reference has none, MuJoCo needs a positive value: ``forearm_axial_inertia`` (its effect on the
      torques is measured, ``models/mujoco/README.md``);
    - rod: a uniform slender rod, m Lr^2 / 12 transverse, axial the same (a rod only translates in the
      exact motion: its rotational inertia does not enter);
    - platform: a point mass at P; the parallelograms keep it from turning, so its rotational inertia
      (a disc of the platform's radius, ``platform_thickness`` thick) does not enter either.

    A moving body needs a positive mass in MuJoCo; a zero mass of the TOML becomes ``MIN_MASS``.
    """
    inertia = robot.inertia
    if inertia is None:
        raise ParameterError(f"robot {robot.name!r} has no [inertia] section: the arm-actuated MJCF needs "
                             "the mass model")

    def mass(value: float) -> float:
        return max(value, MIN_MASS)

    def axial(transverse: float) -> float:
        # A slender body's axial inertia is at most its transverse one (which keeps MuJoCo's triangle
        # inequality A + B >= C with margin), at least MIN_INERTIA.
        return min(max(s.forearm_axial_inertia, MIN_INERTIA), transverse)

    arm_mass = mass(inertia.arm_mass)
    about_com = max(inertia.arm_inertia - inertia.arm_mass * inertia.arm_com**2, MIN_INERTIA)
    # along the arm: a thin tube's, at most the inertia across it (the triangle inequality with margin)
    arm_axial = min(max(arm_mass * s.tube_radius**2, MIN_INERTIA), about_com)
    forearm_mass = mass(inertia.forearm_mass)
    forearm_t = forearm_mass * robot.Lf**2 / 12.0
    rod_mass = mass(inertia.rod_mass)
    rod_t = rod_mass * robot.Lr**2 / 12.0
    platform_mass = mass(inertia.platform_mass)
    return _Inertials(
        arm=(arm_mass, (inertia.arm_com, 0.0, 0.0), (arm_axial, about_com, about_com)),
        forearm=(forearm_mass, (0.0, 0.0, -robot.Lf / 2),
                 (forearm_t, forearm_t, axial(forearm_t))),
        rod=(rod_mass, robot.Lr / 2.0, (rod_t, axial(rod_t), rod_t)),
        platform=(platform_mass, (0.0, 0.0, 0.0), _disc_inertia(platform_mass, robot.r, s.platform_thickness)))


def _inertial_line(mass: float, pos, diag) -> str:
    return f'<inertial pos="{fmt(*pos)}" mass="{fmt(mass)}" diaginertia="{fmt(*diag)}"/>'


def home_servo_setpoints(robot: Robot, settings: ModelSettings = ModelSettings()) -> np.ndarray:
    """Servo setpoints (rad), shape (3,), that hold the arm-actuated model still at home under gravity.

    A ``position`` servo pushes kp (ctrl - theta) - kv omega; at rest at theta = 0 it must supply the
    static torques of the mass model, tau = g(theta) (``study.delta.dynamics``, closed form), so ctrl = tau / kp.
    """
    from study.delta.dynamics import reference_torques  # here: dynamics builds on the loop closure
    zero = np.zeros((1, 3))
    tau = reference_torques(robot, robot.home[None], zero, zero, zero, zero, zero).tau[0]
    if settings.servo_kp <= 0.0:  # no servo (a tracking model without feedback): nothing to hold
        return np.zeros(3)
    return tau / settings.servo_kp


def robot_xml(robot: Robot, rods: bool = True, settings: ModelSettings = ModelSettings(),
              drive: str = "platform", feedforward: bool = False) -> str:
    """The MJCF text of the robot (no light or floor: see ``scene_xml``).

    Parameters
    ----------
    robot : Robot
    rods : bool
        Include the connecting rods (the paper's typical model); without them each forearm's spin about
        its axis is an idle degree of freedom.
    settings : ModelSettings
    drive : str
        ``platform``: the kinematic test rig, gravity off, nominal inertias, a heavy platform on three
        slides pushed by feed-forward forces (``drive_{x,y,z}``). ``arms``: the robot, gravity on, the mass
        model of ``robot.inertia``, a free platform, a ``position`` servo on each arm hinge and a ``home``
        keyframe (the committed ``models/mujoco/d3s800.xml``).
    feedforward : bool
        ``drive="arms"`` only: add an actuator ``feedforward{i}`` per arm (force = act, d act/dt = ctrl),
        through which the pipeline applies a torque linear in time over each step.
    """
    if drive not in DRIVES:
        raise ParameterError(f"unknown MJCF drive {drive!r}; known: {', '.join(DRIVES)}")
    arms = drive == "arms"
    s = settings
    beta = math.degrees(forearm_tilt(robot))
    home = robot.home
    offsets = robot.lower_joint_offsets()
    inertials = _robot_inertials(robot, s) if arms else _rig_inertials(robot, s)
    w = _Writer()
    name = robot.name.lower().replace("-", "")
    w.line("<!-- Generated by study.pipelines.mujoco.mjcf from models/d3s800.toml (the source of truth); "
           "do not edit by hand. -->")
    w.line(f'<mujoco model="{name}{"" if arms else " rig"}">')
    w.depth += 1
    w.line('<compiler angle="degree" autolimits="true"/>')
    w.line("")
    if arms:
        # Gravity of the mass model along -z. Dense Jacobians: nv is small and the pipeline reads efc_J.
        w.line(f'<option timestep="{fmt(s.timestep)}" integrator="{s.integrator}" '
               f'gravity="0 0 {fmt(-robot.inertia.gravity)}" jacobian="dense"/>')
    else:
        # Gravity off: the rig is kinematic (the platform is driven along a path, the arms are passive),
        # and under gravity the soft connects would sag by a load-dependent amount. Dense Jacobians: nv is
        # small, and the projected variant reads efc_J as a matrix.
        w.line(f'<option timestep="{fmt(s.timestep)}" integrator="{s.integrator}" gravity="0 0 0" '
               'jacobian="dense"/>')
    w.line("")
    w.open("<default>")
    w.open(f'<default class="{name}">')
    w.line('<geom type="capsule" contype="0" conaffinity="0" group="2"/>')
    w.line('<site size="0.008" group="3"/>')
    w.line("<!-- timeconst = 4 timestep (measured best, README); d = 0.9999: nearly hard connects. -->")
    w.line(f'<equality solref="{fmt(*s.solref)}" solimp="{fmt(*s.solimp)}"/>')
    w.open('<default class="arm">')
    w.line('<joint type="hinge" axis="0 1 0"/>')
    w.line(f'<geom size="0.02" fromto="0 0 0 {fmt(robot.L)} 0 0" rgba="0.3 0.3 0.35 1"/>')
    if arms:
        w.line(f'<position kp="{fmt(s.servo_kp)}" kv="{fmt(s.servo_kv)}"/>')
    w.close("default")
    w.open('<default class="forearm">')
    if arms:
        w.line('<joint type="ball"/>')  # frictionless, no armature: the mass model's own inertia only
    else:
        w.line(f'<joint type="ball" damping="{fmt(s.ball_damping)}" armature="{fmt(s.ball_armature)}"/>')
    w.line(f'<geom size="0.008" fromto="0 0 0 0 0 {fmt(-robot.Lf)}" rgba="0.15 0.15 0.15 1"/>')
    w.close("default")
    w.open('<default class="rod">')
    w.line('<joint type="hinge" axis="1 0 0"/>')
    w.line('<geom size="0.005" rgba="0.6 0.6 0.6 1"/>')
    w.close("default")
    if not arms:
        w.open('<default class="slide">')
        w.line('<joint type="slide"/>')
        w.close("default")
    w.close("default")
    w.close("default")
    w.line("")
    w.open("<worldbody>")
    w.line(f"<!-- Arm frames: x = e_r, y = e_t (the hinge axis). Forearm frames: the arm frame turned by "
           f"{fmt(beta, digits=6)} deg")
    w.line("     about e_t, so -z runs along the forearm from b_ij to c_ij at home (theta = 0). -->")
    w.open(f'<body name="base" childclass="{name}">')
    w.line(f'<geom type="cylinder" size="{fmt(robot.R + 0.03)} 0.01" pos="0 0 0.02" rgba="0.7 0.7 0.75 1"/>')
    arm_mass, arm_com, arm_diag = inertials.arm
    forearm_mass, forearm_com, forearm_diag = inertials.forearm
    rod_mass, rod_half, rod_diag = inertials.rod
    key_qpos: list[float] = []  # qpos0 in MuJoCo's order (depth first through the tree below)
    for i in range(3):
        c = i + 1
        alpha = math.degrees(robot.alpha[i])
        # Arm frame: x = e_r, y = e_t, z = e_z (a turn by alpha_i about z), origin at a_i.
        w.open(f'<body name="arm{c}" pos="{fmt(*robot.a[i])}" euler="0 0 {fmt(alpha)}">')
        w.line(_inertial_line(arm_mass, arm_com, arm_diag))
        w.line(f'<joint name="arm{c}" class="arm"/>')
        key_qpos.append(0.0)
        w.line('<geom class="arm"/>')
        for j, sign in ((1, 1.0), (2, -1.0)):
            y = sign * robot.Lr / 2
            w.line(f'<site name="b{c}{j}" pos="{fmt(robot.L, y, 0.0)}"/>')
        for j, sign in ((1, 1.0), (2, -1.0)):
            y = sign * robot.Lr / 2
            w.open(f'<body name="forearm{c}{j}" pos="{fmt(robot.L, y, 0.0)}" euler="0 {fmt(beta)} 0">')
            w.line(_inertial_line(forearm_mass, forearm_com, forearm_diag))
            w.line(f'<joint name="forearm{c}{j}" class="forearm"/>')
            key_qpos.extend((1.0, 0.0, 0.0, 0.0))
            w.line('<geom class="forearm"/>')
            if rods:
                w.line(f'<site name="s{c}{j}" pos="0 0 {fmt(-robot.d1)}"/>')
                w.line(f'<site name="t{c}{j}" pos="0 0 {fmt(-robot.d2)}"/>')
                # Upper rod on forearm i1 towards -e_t, lower rod on forearm i2 towards +e_t.
                level, d, span = ("upper", robot.d1, -robot.Lr) if j == 1 else ("lower", robot.d2, robot.Lr)
                w.open(f'<body name="{level}_rod{c}" pos="0 0 {fmt(-d)}">')
                w.line(_inertial_line(rod_mass, (0.0, math.copysign(rod_half, span), 0.0), rod_diag))
                w.line(f'<joint name="{level}_rod{c}" class="rod"/>')
                key_qpos.append(0.0)
                w.line(f'<geom class="rod" fromto="0 0 0 0 {fmt(span)} 0"/>')
                w.close("body")
            w.close("body")
        w.close("body")
    w.close("body")
    w.open(f'<body name="platform" pos="{fmt(*home)}" childclass="{name}">')
    platform_mass, platform_com, platform_diag = inertials.platform
    if arms:
        w.line("<!-- The payload's point mass at P; the parallelograms keep the platform from turning, so "
               "its rotational")
        w.line("     inertia (a disc of the platform's radius) does not enter the torques. -->")
        w.line(_inertial_line(platform_mass, platform_com, platform_diag))
        w.line('<freejoint name="platform"/>')
        key_qpos.extend((*home, 1.0, 0.0, 0.0, 0.0))
    else:
        w.line("<!-- A drive inertia, not the platform's mass: pushed along the path by m a(t), it moves by "
               "under 1e-9 m")
        w.line("     under the chains' reactions (models/mujoco/README.md). -->")
        w.line(_inertial_line(platform_mass, platform_com, platform_diag))
        for axis, vector in zip("xyz", ("1 0 0", "0 1 0", "0 0 1")):
            w.line(f'<joint name="platform_{axis}" class="slide" axis="{vector}"/>')
    w.line(f'<geom type="cylinder" size="{fmt(robot.r + 0.01)} 0.008" rgba="0.7 0.7 0.75 1"/>')
    for i in range(3):
        for j in range(2):
            w.line(f'<site name="c{i + 1}{j + 1}" pos="{fmt(*offsets[i, j])}"/>')
    w.close("body")
    w.close("worldbody")
    w.line("")
    w.open("<equality>")
    for i in range(3):
        for j in range(2):
            w.line(f'<connect name="loop{i + 1}{j + 1}" class="{name}" body1="forearm{i + 1}{j + 1}" '
                   f'body2="platform" anchor="0 0 {fmt(-robot.Lf)}"/>')
    if rods:
        for i in range(3):
            c = i + 1
            w.line(f'<connect name="upper_rod{c}" class="{name}" body1="upper_rod{c}" body2="forearm{c}2" '
                   f'anchor="0 {fmt(-robot.Lr)} 0"/>')
            w.line(f'<connect name="lower_rod{c}" class="{name}" body1="lower_rod{c}" body2="forearm{c}1" '
                   f'anchor="0 {fmt(robot.Lr)} 0"/>')
    w.close("equality")
    w.line("")
    if arms:
        w.line("<!-- Arm servos: torque = kp (ctrl - theta) - kv omega on each hinge, positive down (increasing "
               "theta). -->")
        if feedforward:
            w.line("<!-- feedforward{i}: torque = act, d act/dt = ctrl, linear in time over a step "
                   "(study.pipelines.mujoco.arms). -->")
        w.open("<actuator>")
        for c in (1, 2, 3):
            if feedforward:
                # The same servo with its setpoint as an activation: act = setpoint, d act/dt = ctrl, so the
                # pipeline's setpoint is linear in time over a step (a held setpoint lags by omega h / 2).
                w.line(f'<general name="arm{c}" joint="arm{c}" dyntype="integrator" gainprm="{fmt(s.servo_kp)}" '
                       f'biastype="affine" biasprm="0 {fmt(-s.servo_kp)} {fmt(-s.servo_kv)}"/>')
            else:
                w.line(f'<position name="arm{c}" class="arm" joint="arm{c}"/>')
        if feedforward:
            for c in (1, 2, 3):
                w.line(f'<general name="feedforward{c}" joint="arm{c}" dyntype="integrator" gainprm="1"/>')
        w.close("actuator")
        w.line("")
        setpoints = home_servo_setpoints(robot, s)
        w.line("<!-- home: the assembled pose at theta = 0; the servo setpoints whose torques hold it still "
               "under gravity. -->")
        w.open("<keyframe>")
        if feedforward:
            w.line(f'<key name="home" qpos="{fmt(*key_qpos)}" act="{fmt(*setpoints, 0.0, 0.0, 0.0)}"/>')
        else:
            w.line(f'<key name="home" qpos="{fmt(*key_qpos)}" ctrl="{fmt(*setpoints)}"/>')
        w.close("keyframe")
    else:
        w.line("<!-- The platform drive: force = gain act (gain the platform's mass), d act/dt = ctrl, so the force is linear in time over a "
               "step;")
        w.line("     the pipeline sets act and ctrl per sample (study.pipelines.mujoco.rig). -->")
        w.open("<actuator>")
        for axis in "xyz":
            # gain = the platform's mass: act is the commanded acceleration (m/s^2) and ctrl its rate, both
            # well inside MuJoCo's mjMAXVAL (1e10); with gain 1 the cycle's force rate m da/dt exceeded it
            w.line(f'<general name="drive_{axis}" joint="platform_{axis}" dyntype="integrator" '
                   f'gainprm="{fmt(s.platform_mass)}"/>')
        w.close("actuator")
    w.depth -= 1
    w.line("</mujoco>")
    return w.text()


def scene_xml(robot_file: str = ROBOT_FILE) -> str:
    """The scene: includes the robot, adds a light and a floor below the workspace (visual only)."""
    return f"""<mujoco model="d3s800 scene">
  <include file="{robot_file}"/>

  <statistic center="0 0 -0.6" extent="1.4"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-20"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
      rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>

  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <!-- 1.4 m below the base plane: under the lowest reachable platform position. -->
    <geom name="floor" pos="0 0 -1.4" size="0 0 0.05" type="plane" material="groundplane"/>
  </worldbody>
</mujoco>
"""


def model_files(robot: Robot) -> dict[str, str]:
    """The committed files by name: ``d3s800.xml`` (the arm-actuated robot with its masses, typical model
    with rods), ``scene.xml`` (including it) and ``d3s800_rig.xml`` (the slide-driven kinematic rig)."""
    return {ROBOT_FILE: robot_xml(robot, drive="arms"), SCENE_FILE: scene_xml(ROBOT_FILE),
            RIG_FILE: robot_xml(robot, drive="platform")}


def write_model_files(robot: Robot, directory: Path = MUJOCO_MODELS) -> list[Path]:
    """Write ``model_files(robot)`` into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for filename, text in model_files(robot).items():
        path = directory / filename
        path.write_text(text)
        out.append(path)
    return out


#: The README's picture, rendered offscreen from the committed scene at the home keyframe.
PICTURE_FILE = "d3s800.png"


def render_picture(path: Path = MUJOCO_MODELS / PICTURE_FILE, width: int = 480, height: int = 480) -> Path:
    """Render ``scene.xml`` at its ``home`` keyframe offscreen into a PNG (needs an OpenGL context: run
    with ``MUJOCO_GL=egl`` on a machine without a display; matplotlib writes the file)."""
    import matplotlib.image
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(MUJOCO_MODELS / SCENE_FILE))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    camera = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, camera)
    camera.lookat[:] = (0.0, 0.0, -0.45)
    camera.distance, camera.azimuth, camera.elevation = 2.2, 120.0, -15.0
    with mujoco.Renderer(model, height, width) as renderer:
        renderer.update_scene(data, camera)
        matplotlib.image.imsave(path, renderer.render())
    return path


if __name__ == "__main__":
    import sys

    from study.delta.robot import load_robot

    for written in write_model_files(load_robot()):
        print(f"wrote {written}")
    if "--picture" in sys.argv[1:]:
        print(f"wrote {render_picture()}")
