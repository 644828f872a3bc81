"""The Delta built in code as a Pinocchio model (it cannot load our MJCF): a kinematic tree cut at the six
lower ball joints, closed by six 3D point constraints.

Tree (``build``):

- arm i: a revolute joint (``JointModelRY``) at a_i in the frame (e_r,i, e_t,i, e_z): its axis is e_t,i and
  its angle is theta_i (b_i = a_i + L (cos theta e_r - sin theta e_z), positive down as in
  ``models/README.md``); mass ``arm_mass`` with its centre at ``arm_com`` along the arm and the inertia
  ``arm_inertia`` about the axis;
- forearm ij (j = 1, 2): a universal joint (``JointModelUniversal``, axes e_t then the arm's x) at the arm
  tip offset b_ij = b_i +/- (Lr/2) e_t: a universal joint forces the forearm's spin about its own axis, so
  its axial inertia is exactly zero and its transverse inertia m Lf^2/12 about its middle (the reference's
  slender rod); the forearm hangs along -z of the joint frame, its lower end c_ij at Lf;
- connecting rods (variant ``rods=true``): each rod translates with its two ends (the chain's forearms
  are parallel), so it is exactly two point masses of half its mass at d1 (or d2) along each forearm
  of its chain;
- platform: a free-flyer (position P and a quaternion), a point mass ``platform_mass`` at P (payload
  included). The parallelograms keep it from rotating; its rotational inertia (a disc of radius r, about
  its centre) is there only so that the tree's M is positive definite: at zero angular velocity and
  acceleration it carries no torque.

Constraints (``constraints``): six ``RigidConstraintModel`` of type CONTACT_3D, the forearm's lower end on
the platform's point c_ij - P: 18 rows on 3 + 12 + 6 = 21 velocity coordinates, rank 18, mobility 3.
``contact_points`` gives the same points as frames, for the position, velocity and acceleration of the
gaps in world axes (Newton on the gaps, inverse dynamics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from study.delta.dynamics import require_inertia
from study.delta.robot import E_Z, Robot


def _pin():
    import pinocchio as pin  # here: the registry imports pipelines lazily, the engine only when asked for

    return pin


@dataclass
class DeltaModel:
    """The Pinocchio model and what the pipeline needs to know about its coordinates.

    Attributes
    ----------
    model : pinocchio.Model
    arm_q, arm_v : ndarray of int, shape (3,)
        Configuration and velocity indices of theta_1..3.
    platform_q, platform_v : int
        First configuration index (position, then the quaternion x, y, z, w) and velocity index (linear in
        the platform's frame, then angular) of the free-flyer.
    forearm_joints : list of int
        Joint ids of the six forearms, chain-major (chain i, forearm j -> index 2 i + j).
    platform_joint : int
    end_frames, platform_frames : list of int
        Frame ids of the forearms' lower ends and of the platform's points c_ij, same order.
    offsets : ndarray, shape (6, 3)
        c_ij - P (m).
    rods : bool
    """

    model: object
    arm_q: np.ndarray
    arm_v: np.ndarray
    platform_q: int
    platform_v: int
    forearm_joints: list
    platform_joint: int
    end_frames: list
    platform_frames: list
    offsets: np.ndarray
    rods: bool

    @property
    def unknown_v(self) -> np.ndarray:
        """Velocity indices solved for when the platform's translation is prescribed (inverse mode): all but
        the platform's three linear coordinates (18: the arms, the universal joints, the platform's
        rotation)."""
        linear = np.arange(self.platform_v, self.platform_v + 3)
        return np.setdiff1d(np.arange(self.model.nv), linear)

    @property
    def platform_linear_v(self) -> np.ndarray:
        return np.arange(self.platform_v, self.platform_v + 3)


def build(robot: Robot, rods: bool = True) -> DeltaModel:
    """The Pinocchio model of the robot's mass model (``robot.inertia``; ParameterError without one)."""
    pin = _pin()
    inertia = require_inertia(robot)
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, 0.0, -inertia.gravity]), np.zeros(3))
    arm_q, arm_v, forearms, ends = [], [], [], []
    # the arm: about its axis arm_inertia = I_c + m c^2 (Steiner); I_c on the other axes too (any value
    # would do: the arm turns about e_t only, the joint takes the rest)
    I_c = inertia.arm_inertia - inertia.arm_mass * inertia.arm_com**2
    arm_body = pin.Inertia(inertia.arm_mass, np.array([inertia.arm_com, 0.0, 0.0]), I_c * np.eye(3))
    m_f, Lf = inertia.forearm_mass, robot.Lf
    forearm_body = pin.Inertia(m_f, np.array([0.0, 0.0, -0.5 * Lf]), np.diag([m_f * Lf**2 / 12.0] * 2 + [0.0]))
    if rods:
        for d in (robot.d1, robot.d2):
            forearm_body += pin.Inertia(0.5 * inertia.rod_mass, np.array([0.0, 0.0, -d]), np.zeros((3, 3)))
    for i in range(3):
        frame = np.column_stack([robot.e_r[i], robot.e_t[i], E_Z])  # local x = e_r, y = e_t, z = e_z
        arm = model.addJoint(0, pin.JointModelRY(), pin.SE3(frame, robot.a[i]), f"arm{i + 1}")
        model.appendBodyToJoint(arm, arm_body, pin.SE3.Identity())
        arm_q.append(model.joints[arm].idx_q)
        arm_v.append(model.joints[arm].idx_v)
        for j, sign in ((1, 1.0), (2, -1.0)):  # b_i1 = b_i + (Lr/2) e_t, b_i2 = b_i - (Lr/2) e_t
            tip = pin.SE3(np.eye(3), np.array([robot.L, sign * 0.5 * robot.Lr, 0.0]))
            joint = model.addJoint(arm, pin.JointModelUniversal(np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])),
                                   tip, f"forearm{i + 1}{j}")
            model.appendBodyToJoint(joint, forearm_body, pin.SE3.Identity())
            forearms.append(joint)
            lower_end = pin.SE3(np.eye(3), np.array([0.0, 0.0, -Lf]))
            ends.append(model.addFrame(pin.Frame(f"c{i + 1}{j}_forearm", joint, lower_end, pin.FrameType.OP_FRAME)))
    platform = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "platform")
    m_p, r = inertia.platform_mass, robot.r
    model.appendBodyToJoint(platform, pin.Inertia(m_p, np.zeros(3), m_p * r**2 * np.diag([0.25, 0.25, 0.5])),
                            pin.SE3.Identity())
    offsets = robot.lower_joint_offsets().reshape(6, 3)
    platform_frames = [model.addFrame(pin.Frame(f"c{k // 2 + 1}{k % 2 + 1}_platform", platform,
                                                pin.SE3(np.eye(3), offsets[k]), pin.FrameType.OP_FRAME))
                       for k in range(6)]
    return DeltaModel(model=model, arm_q=np.array(arm_q), arm_v=np.array(arm_v),
                      platform_q=model.joints[platform].idx_q, platform_v=model.joints[platform].idx_v,
                      forearm_joints=forearms, platform_joint=platform, end_frames=ends,
                      platform_frames=platform_frames, offsets=offsets, rods=rods)


def constraints(delta: DeltaModel, Kp: float, Kd: float):
    """The six CONTACT_3D constraints (the lower ball joints) with Baumgarte gains Kp (1/s^2), Kd (1/s),
    and their data: (models, datas)."""
    pin = _pin()
    models = pin.StdVec_RigidConstraintModel()
    for k in range(6):
        cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, delta.model, delta.forearm_joints[k],
                                      delta.model.frames[delta.end_frames[k]].placement,
                                      delta.platform_joint, pin.SE3(np.eye(3), delta.offsets[k]),
                                      pin.ReferenceFrame.LOCAL)
        cm.m_baumgarte_parameters.Kp = Kp
        cm.m_baumgarte_parameters.Kd = Kd
        cm.name = f"ball{k // 2 + 1}{k % 2 + 1}"
        models.append(cm)
    datas = pin.StdVec_RigidConstraintData()
    for cm in models:
        datas.append(cm.createData())
    return models, datas


def gaps(delta: DeltaModel, data) -> np.ndarray:
    """Ball-joint gaps c_ij(forearm) - c_ij(platform) in world axes, shape (18,) (m); frames placed."""
    return np.concatenate([data.oMf[e].translation - data.oMf[p].translation
                           for e, p in zip(delta.end_frames, delta.platform_frames, strict=True)])


def gap_jacobian(delta: DeltaModel, data) -> np.ndarray:
    """d gaps / d v, shape (18, nv), world axes (``computeJointJacobians`` and frame placements done)."""
    pin = _pin()
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    point = lambda f: pin.getFrameJacobian(delta.model, data, f, frame)[:3]  # noqa: E731 (linear rows)
    rows = [point(e) - point(p) for e, p in zip(delta.end_frames, delta.platform_frames, strict=True)]
    return np.vstack(rows)


def gap_drift(delta: DeltaModel, data) -> np.ndarray:
    """The gaps' second derivative at zero joint acceleration, J' v (18,) (m/s^2), world axes, after
    ``forwardKinematics(q, v, 0)``: the difference of the two points' classical accelerations."""
    pin = _pin()
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    return np.concatenate([pin.getFrameClassicalAcceleration(delta.model, data, e, frame).linear
                           - pin.getFrameClassicalAcceleration(delta.model, data, p, frame).linear
                           for e, p in zip(delta.end_frames, delta.platform_frames, strict=True)])


def home_configuration(robot: Robot, delta: DeltaModel) -> np.ndarray:
    """A configuration near home to start Newton from: the arms at theta = 0, each forearm's universal
    angles pointing it from b_ij to c_ij of the platform at home, the platform at home, not rotated.
    (Geometry of the home pose only; Newton closes the loops.)"""
    pin = _pin()
    q = pin.neutral(delta.model)
    P = robot.home
    b = robot.upper_joints(np.zeros(3)).reshape(6, 3)
    c = robot.lower_joints(P).reshape(6, 3)
    for k, joint in enumerate(delta.forearm_joints):
        i = k // 2
        frame = np.column_stack([robot.e_r[i], robot.e_t[i], E_Z])
        n = frame.T @ (c[k] - b[k]) / robot.Lf  # the forearm direction in the arm's frame at theta = 0
        # n = R_y(q1) R_x(q2) (0, 0, -1) = (-sin q1 cos q2, sin q2, -cos q1 cos q2)
        q2 = np.arcsin(n[1])
        q1 = np.arctan2(-n[0], -n[2])
        idx = delta.model.joints[joint].idx_q
        q[idx:idx + 2] = (q1, q2)
    q[delta.platform_q:delta.platform_q + 3] = P
    return q
