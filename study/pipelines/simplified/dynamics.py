"""The simplified model with masses (issue 12): M qddot + C_q^T lambda = Q_e + Q_v in the 66 absolute
coordinates, the driving multipliers, and the actuator torques of the arms.

Inverse dynamics on the kinematic solution: q, qdot, qddot come from ``study.pipelines.simplified.solver`` (positions by
Newton, velocities and accelerations from the same factorization of C_qd), so the equations of motion are
solved for the multipliers only and the mass matrix is never inverted.

Bodies and their mass (``build_mass_model``; body frames and reference points as in ``study.pipelines.simplified.model``)
-------------------------------------------------------------------------------------------------------
- arm i: mass ``arm_mass`` with its centre of mass at ``arm_com`` from the revolute joint along the arm
  (the reference point is the arm's midpoint, so the centre of mass is offset from it); about the
  centre of mass ``arm_inertia - arm_mass arm_com^2`` about the revolute axis, the same about the third
  axis normal to the arm, none along the arm (a slender arm). The arm only ever rotates about its fixed
  axis, so its angular velocity and acceleration are along that axis: only the axial inertia enters the
  torque (the transverse inertia times omega or alpha is a moment normal to the axis, carried by the
  revolute joint; ``tests/pipelines/simplified/test_simplified_torques.py`` changes it and the torques do not move).
- forearm ij: a uniform slender rod, mass ``forearm_mass`` at its midpoint (the reference point),
  transverse inertia m Lf^2 / 12, none about its own axis; ``rod_mass=lumped`` adds half of each of the
  chain's two connecting rods, ``rod_mass / 2`` at the points d1 and d2 from b_ij on the forearm axis
  (exact: the two forearms of a chain stay parallel, so a rod only translates, and a translating body is
  its mass moving with either end); ``rod_mass=ignored`` leaves the rods' mass out (the simplification).
  All of a forearm's mass lies on its axis, so its inertia about that axis is zero.
- platform: ``platform_mass`` at P (the reference point), no rotational inertia.
- ground: none (its coordinates are pinned by C_f).

Equations of motion (derivation)
--------------------------------
For one body with q_n = [R; theta] (theta the three angles of its sequence), A(theta) its rotation
matrix, the base-frame angular velocity is omega = G theta_dot with the columns g_k = vee(A_k A^T)
(A_k = dA/d theta_k; [omega]x = A_dot A^T), and in body coordinates omega_bar = A^T omega = G_bar
theta_dot. With the centre of mass at u_c = A u_c_bar from the reference point, v_c = R_dot + omega x u_c,
and the kinetic energy T = 1/2 m |v_c|^2 + 1/2 omega_bar . J_bar omega_bar (J_bar about the centre of
mass, body frame) is 1/2 q_dot^T M q_dot with the mass matrix (Shabana, *Computational Dynamics*, 3rd ed.,
sec. 7.8)

    M_n = [[ m I,                 -m A u~_c G_bar       ],
           [ sym,   G_bar^T (J_bar + m u~_c^T u~_c) G_bar ]],

u~ the skew matrix of u_c_bar. With the reference point at the centre of mass (u_c = 0: forearm without
rods, platform) this is blockdiag(m I, G_bar^T J_bar G_bar). Lagrange's equations give
M q_ddot = Q_e + Q_v + constraint forces, with the quadratic velocity vector Q_v = -M_dot q_dot +
dT/dq (the angle derivatives of the kinetic energy; for u_c = 0: Q_v,theta = -d/dt(G_bar^T J_bar G_bar)
theta_dot + dT/dtheta = -G_bar^T (omega_bar x J_bar omega_bar + J_bar G_bar_dot theta_dot), Q_v,R = 0).
The same vector is the projection of the Newton-Euler inertia forces of the body onto its coordinates,
which is what ``generalised_forces`` evaluates, for all bodies and samples at once:

    r_R = F,   r_theta,k = g_k . (N + u_c x F),
    F = m (g - a_c),   a_c = R_ddot + alpha x u_c + omega x (omega x u_c),
    N = -(J alpha + omega x J omega),   J = A J_bar A^T,

so that r = Q_e + Q_v - M q_ddot (the moment N + u_c x F is about the reference point). omega and alpha
come from the sequence's axes (``_body_kinematics``): omega = sum_k rate_k g_k, alpha = G theta_ddot +
G_dot theta_dot. Gravity g = -gravity e_z gives Q_e. ``mass_matrix``
builds M explicitly (for tests and documentation); the tests check it against the Hessian of T and r
against Lagrange's equations by finite differences.

Multipliers and torques
-----------------------
M q_ddot + C_q^T lambda = Q_e + Q_v, i.e. C_q^T lambda = r, 66 equations for the 63 multipliers of the
non-driving rows and the 3 of C_in. The forearm spins and the platform angles carry no inertia, so M is
singular in those directions; that does not matter here: q_ddot is known and M is only multiplied, and
the system is solved for lambda from its projection onto the constraint directions. Its dependent columns,
C_qd^T lambda_63 = r_d, use the kinematic solve's factorization (transposed); its independent columns
give the driving multipliers lambda_in = r_i - C_qi^T lambda_63. Since C_qi^T C_qd^-T = (C_qd^-1 C_qi)^T,
lambda_in = r_i + X^T r_d = N^T r with X = dq_d/dv = -C_qd^-1 C_qi the velocity Jacobian and N = [X; I]
the velocity transformation qdot = N v: the driving multipliers need the three columns of X (three more
right-hand sides of the velocity solve's LU), not the other 63 multipliers (those, and the check that
the FLARM rows' multipliers vanish, are ``multipliers``). For the spin FLARM rows the multipliers are
exactly zero: a forearm spin carries neither inertia nor applied force (the spin coordinate appears in no
other row because the spherical joints lie on the forearm axis), so holding it costs no torque, which is
why the simplified model's kinematics is the mechanism's.

The model drives the platform, the robot drives its arms. The driving force on the platform is
F = -lambda_in (the constraint force of C_in); by virtual power the arm torques that produce the same
motion satisfy tau . omega = F . v for every admissible motion, omega = H v with H = B N the arms' rates
per platform velocity (B: the arm angle rates to e_t . omega of each arm, the generalised force of a torque
tau e_t on the arm's angles is B^T tau), so H^T tau = F. Driving the arms instead (C_in replaced by
theta_i(q) - theta_i(t)) gives the same numbers: projecting C_63^T mu = r + B^T tau onto N eliminates mu
and leaves N^T r + H^T tau = 0, the same 3 x 3 system; it would need a new 66 x 66 factorization, the
mapping reuses the kinematic one.

Error estimate (``TorqueSolution.predicted_error``): tau is linear in r, and r in q_ddot; the kinematic
solve's own first-order errors dqdot, dqddot propagate as tau(q, qdot + dqdot, qddot + dqddot) - tau, and
the roundoff of X and H as EPS cond(C_qd) |H^-T| (|X|^T |r_d| + |B_d| |X| |tau|) (Higham, *Accuracy and
Stability of Numerical Algorithms*, sec. 7.1). Left out: the error of X from the position error dq
(-C_qd^-1 B(X, dq), the same operator that makes dqdot and dqddot, so of the relative size of dqddot /
qddot, which the alpha check bounds far below the torque's stated 1e-6 of peak).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from study.errors import ParameterError
from study.delta.kinematics import inverse_kinematics
from study.pipelines.simplified import model as mbs
from study.pipelines.simplified.rotations import SEQUENCES, RotationBatch
from study.delta.robot import Inertia

#: Variant ``rod_mass``: the connecting rods' mass lumped half to each attachment point, or left out (a
#: choice of the mass model: this model has no rod bodies in either case; the engines' ``rods`` key is
#: whether the rods are bodies of the model).
ROD_MASS = ("lumped", "ignored")

#: Unit roundoff of IEEE double (the roundoff part of the error estimate).
EPS = float(np.finfo(float).eps)

#: Samples per vectorised block: the largest per-body array, the elementary rotations (block, 11, 3, 3, 3)
#: doubles, is ~2.4 MB per 1000 samples; blocks of 2048 bound the memory for any path length
#: (MAX_SAMPLES is 200 000) at no measurable cost (per-call overhead is amortised over 2048 samples).
BLOCK = 2048

#: [e]x = -sum_k eps_ijk e_k: the skew matrix of a vector by contraction with the Levi-Civita symbol.
_LEVI_CIVITA_NEG = -np.array([[[0, 0, 0], [0, 0, 1], [0, -1, 0]], [[0, 0, -1], [0, 0, 0], [1, 0, 0]],
                              [[0, 1, 0], [-1, 0, 0], [0, 0, 0]]], dtype=float)


@dataclass(frozen=True)
class MassModel:
    """Mass, centre of mass and inertia of the 11 bodies in their own frames (module doc).

    Attributes
    ----------
    mass : ndarray, shape (11,)
        kg.
    com : ndarray, shape (11, 3)
        Centre of mass from the body's reference point R_n, body frame (m).
    inertia : ndarray, shape (11, 3, 3)
        Inertia tensor about the centre of mass, body frame (kg m^2).
    gravity : float
        m/s^2, along -z.
    rods : str
        ``lumped`` or ``ignored``.
    arm_axes : ndarray, shape (3, 3)
        e_t of each arm, base frame (the torque axis).
    axes : ndarray, shape (11, 3, 3)
        Unit axes of the three elementary rotations of each body's sequence (``rotations.SEQUENCES``).
    """

    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    gravity: float
    rods: str
    arm_axes: np.ndarray
    axes: np.ndarray


def build_mass_model(model: mbs.Model, inertia: Inertia, rods: str = "lumped",
                     arm_transverse: float | None = None) -> MassModel:
    """The bodies' masses for ``model`` (its frames at the pose it was built at) and ``inertia``.

    Parameters
    ----------
    model : Model
        The kinematic model (``study.pipelines.simplified.model.build_model``).
    inertia : Inertia
        The robot's mass model.
    rods : str
        ``lumped`` (each connecting rod's mass half to each of its two attachment points) or ``ignored``.
    arm_transverse : float or None
        The arm's inertia about its centre of mass about the axis normal to both the arm and e_t
        (kg m^2); None: equal to the axial one (a slender arm). It does not enter the torques (module doc).
    """
    if rods not in ROD_MASS:
        raise ParameterError(f"unknown rod_mass treatment {rods!r}; known: {', '.join(ROD_MASS)}")
    robot = model.robot
    P0 = model.q0[mbs.INDEPENDENT]
    theta0 = inverse_kinematics(robot, P0)
    R, A = mbs.body_frames(robot, model.sequences, theta0, P0)
    upper = robot.upper_joints(theta0)
    mass = np.zeros(mbs.N_BODIES)
    com = np.zeros((mbs.N_BODIES, 3))
    J = np.zeros((mbs.N_BODIES, 3, 3))
    axial = inertia.arm_inertia - inertia.arm_mass * inertia.arm_com**2  # parallel-axis theorem
    transverse = axial if arm_transverse is None else float(arm_transverse)
    for i in range(3):
        n = mbs.arm_body(i)
        along = model.arm_direction[i]                        # body frame, joint to tip
        axis = A[n].T @ robot.e_t[i]                          # body frame
        third = np.cross(axis, along)
        mass[n] = inertia.arm_mass
        com[n] = A[n].T @ (robot.a[i] + inertia.arm_com * (A[n] @ along) - R[n])
        J[n] = axial * np.outer(axis, axis) + transverse * np.outer(third, third)
        for j in range(2):
            n = mbs.forearm_body(i, j)
            b = A[n].T @ (upper[i, j] - R[n])                 # body frame, on the forearm axis
            e = -b / np.linalg.norm(b)                        # unit, from b towards c
            # point masses on the axis at s (m from the midpoint along e): the rod itself at 0, and
            # under rod_mass=lumped half of each connecting rod at d1 and d2 from b
            points = [(inertia.forearm_mass, 0.0)]
            if rods == "lumped":
                points += [(0.5 * inertia.rod_mass, d - 0.5 * robot.Lf) for d in (robot.d1, robot.d2)]
            m_total = sum(m for m, _ in points)
            s_c = sum(m * s for m, s in points) / m_total if m_total > 0 else 0.0
            transverse_f = (inertia.forearm_mass * robot.Lf**2 / 12.0
                            + sum(m * (s - s_c) ** 2 for m, s in points))
            mass[n] = m_total
            com[n] = s_c * e
            J[n] = transverse_f * (np.eye(3) - np.outer(e, e))
    mass[mbs.PLATFORM] = inertia.platform_mass
    axes = np.array([[np.eye(3)[k] for k in SEQUENCES[name]] for name in model.sequences])
    return MassModel(mass=mass, com=com, inertia=J, gravity=inertia.gravity, rods=rods,
                     arm_axes=np.array(robot.e_t, dtype=float), axes=axes)


def _vee(S: np.ndarray) -> np.ndarray:
    """The vector of the skew part of 3 x 3 matrices (..., 3, 3): [vee(S)]x = (S - S^T) / 2."""
    return 0.5 * np.stack([S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0],
                           S[..., 1, 0] - S[..., 0, 1]], axis=-1)


def _body_kinematics(masses: MassModel, q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray):
    """Per sample and body (shape (n, 11, ...)): A, the columns g_k of G (n, 11, 3 k, 3), omega, alpha
    (base frame, rad/s, rad/s^2) and R_ddot.

    For A = E_1(a) E_2(b) E_3(c) (elementary rotations about the sequence's axes e_1, e_2, e_3) the
    angular velocity is omega = a' g_1 + b' g_2 + c' g_3 with g_1 = e_1, g_2 = E_1 e_2, g_3 = E_1 E_2 e_3
    (each rate turns about its axis as carried by the rotations before it), and, since g_k turns with the
    rotations before it, dg_2/dt = (a' g_1) x g_2 and dg_3/dt = (a' g_1 + b' g_2) x g_3:
    alpha = G theta_ddot + (a' g_1) x (b' g_2) + (a' g_1 + b' g_2) x (c' g_3). This needs two 3 x 3
    products per body and sample, a tenth of the second variations of A (``RotationBatch.variations``).
    """
    n = len(q)
    shape = (n, mbs.N_BODIES, 6)
    angles, rates, accelerations = (x.reshape(shape)[:, :, 3:] for x in (q, qdot, qddot))
    axes = masses.axes                                                              # (11, 3 slots, 3)
    # elementary rotations E = e e^T + cos (I - e e^T) + sin [e]x (Rodrigues)
    P = axes[..., :, None] * axes[..., None, :]
    K = np.einsum("ijk,bsk->bsij", _LEVI_CIVITA_NEG, axes)
    c = np.cos(angles)[..., None, None]
    s = np.sin(angles)[..., None, None]
    E = P + c * (np.eye(3) - P) + s * K                                             # (n, 11, 3 slots, 3, 3)
    E12 = E[:, :, 0] @ E[:, :, 1]
    A = E12 @ E[:, :, 2]
    g = np.empty((n, mbs.N_BODIES, 3, 3))
    g[:, :, 0] = axes[:, 0]
    g[:, :, 1] = (E[:, :, 0] @ axes[:, 1, :, None])[..., 0]
    g[:, :, 2] = (E12 @ axes[:, 2, :, None])[..., 0]
    w = g * rates[..., None]                                                        # rate k times g_k
    omega = w.sum(axis=2)
    alpha = (np.einsum("nbkx,nbk->nbx", g, accelerations) + np.cross(w[:, :, 0], w[:, :, 1])
             + np.cross(w[:, :, 0] + w[:, :, 1], w[:, :, 2]))
    R_ddot = qddot.reshape(shape)[:, :, :3]
    return A, g, omega, alpha, R_ddot


def generalised_forces(model: mbs.Model, masses: MassModel, q: np.ndarray, qdot: np.ndarray,
                       qddot: np.ndarray) -> np.ndarray:
    """r = Q_e + Q_v - M qddot in the 66 coordinates (module doc: the Newton-Euler projection).

    Parameters
    ----------
    q, qdot, qddot : ndarray, shape (n, 66)
        Coordinates (m, rad), rates and accelerations.

    Returns
    -------
    ndarray, shape (n, 66)
        N on the position coordinates, N m (per rad) on the angles.
    """
    q, qdot, qddot = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, qdot, qddot))
    out = np.empty_like(q)
    for start in range(0, len(q), BLOCK):
        block = slice(start, start + BLOCK)
        out[block] = _forces_block(model, masses, q[block], qdot[block], qddot[block])
    return out


def _forces_block(model, masses, q, qdot, qddot):
    A, g, omega, alpha, R_ddot = _body_kinematics(masses, q, qdot, qddot)
    u_c = (A @ masses.com[None, :, :, None])[..., 0]                                # (n, 11, 3)
    a_c = R_ddot + np.cross(alpha, u_c) + np.cross(omega, np.cross(omega, u_c))
    gravity = np.array([0.0, 0.0, -masses.gravity])
    F = masses.mass[None, :, None] * (gravity - a_c)                                 # (n, 11, 3)
    J = A @ masses.inertia[None] @ np.swapaxes(A, -1, -2)
    J_omega = (J @ omega[..., None])[..., 0]
    N = -((J @ alpha[..., None])[..., 0] + np.cross(omega, J_omega))
    moment = N + np.cross(u_c, F)                                            # about R_n
    r = np.empty((len(q), mbs.N_BODIES, 6))
    r[:, :, :3] = F
    r[:, :, 3:] = np.einsum("nbkx,nbx->nbk", g, moment)
    return r.reshape(len(q), mbs.N_COORDINATES)


def mass_matrix(model: mbs.Model, masses: MassModel, q: np.ndarray) -> np.ndarray:
    """The mass matrix M(q) (66, 66) of module doc (block diagonal by body; kg, kg m, kg m^2)."""
    q = np.asarray(q, dtype=float)
    angles = q.reshape(mbs.N_BODIES, 6)[:, 3:]
    A4 = model.batch.matrices_and_derivatives(angles)
    A = A4[:, 0]
    G = np.swapaxes(_vee(A4[:, 1:] @ np.swapaxes(A, -1, -2)[:, None]), -1, -2)     # (11, 3 xyz, 3 k)
    M = np.zeros((mbs.N_COORDINATES, mbs.N_COORDINATES))
    for b in range(mbs.N_BODIES):
        u = A[b] @ masses.com[b]
        skew = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
        Jv = np.hstack([np.eye(3), -skew @ G[b]])                                    # v_c = Jv qdot_n
        Jw = np.hstack([np.zeros((3, 3)), G[b]])                                     # omega = Jw qdot_n
        J = A[b] @ masses.inertia[b] @ A[b].T
        s = slice(6 * b, 6 * b + 6)
        M[s, s] = masses.mass[b] * Jv.T @ Jv + Jw.T @ J @ Jw
    return M


def arm_rate_rows(model: mbs.Model, masses: MassModel, q: np.ndarray) -> np.ndarray:
    """B (n, 3, 66): e_t,i . omega of arm i per coordinate rate (zero outside the arm's angles); B^T tau is
    the generalised force of the torques tau e_t,i on the arms."""
    q = np.atleast_2d(q)
    arms = [mbs.arm_body(i) for i in range(3)]
    angles = q.reshape(len(q), mbs.N_BODIES, 6)[:, arms, 3:]
    A4 = RotationBatch([model.sequences[b] for b in arms]).matrices_and_derivatives(angles)
    g = _vee(A4[:, :, 1:] @ np.swapaxes(A4[:, :, 0], -1, -2)[:, :, None])          # (n, 3 arm, 3 k, 3)
    B = np.zeros((len(q), 3, mbs.N_COORDINATES))
    for i, b in enumerate(arms):
        B[:, i, 6 * b + 3: 6 * b + 6] = g[:, i] @ masses.arm_axes[i]
    return B


def velocity_jacobians(model: mbs.Model, q: np.ndarray) -> np.ndarray:
    """X = dq_d/dv = -C_qd^-1 C_qi (n, 63, 3) at each q (n, 66), with a fresh LU per sample: the fallback
    for a solution that does not carry them (the solver computes them with its own factorization)."""
    data = model.create_data()
    out = np.empty((len(q), len(mbs.DEPENDENT), 3))
    for k, qk in enumerate(np.atleast_2d(q)):
        mbs.evaluate(model, data, qk)
        out[k] = -np.linalg.solve(data.C_qd, data.C_qi)
    return out


@dataclass
class TorqueSolution:
    """Actuator torques of the simplified model along a motion.

    Attributes
    ----------
    tau : ndarray, shape (n, 3)
        Torque on arm i about e_t,i (N m), positive in the sense that increases theta_i.
    driving_force : ndarray, shape (n, 3)
        F = -lambda_in, the force the driving constraints C_in exert on the platform (N).
    predicted_error : ndarray, shape (n, 3)
        First-order estimate of the torque error (N m, module doc): the propagated kinematic errors plus
        roundoff.
    roundoff : ndarray, shape (n, 3)
        Its roundoff part alone (N m).
    """

    tau: np.ndarray
    driving_force: np.ndarray
    predicted_error: np.ndarray
    roundoff: np.ndarray


def _inverse3(M: np.ndarray) -> np.ndarray:
    """Inverses of a stack of 3 x 3 matrices (n, 3, 3) in closed form: with columns a, b, c, the rows of
    M^-1 are b x c, c x a, a x b over det = a . (b x c) (Cramer; as accurate as a pivoted solve for the
    well-conditioned 3 x 3 arm Jacobians, and vectorised). inf / NaN at an exactly singular matrix, which
    only a singular pose of the mechanism gives (the torques do not exist there)."""
    a, b, c = M[..., 0], M[..., 1], M[..., 2]
    rows = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=-2)
    det = np.einsum("...i,...i->...", a, rows[..., 0, :])
    with np.errstate(divide="ignore", invalid="ignore"):
        return rows / det[..., None, None]


def _driving(r: np.ndarray, X: np.ndarray) -> np.ndarray:
    """The driving multipliers lambda_in = N^T r = r_i + X^T r_d, shape (n, 3), for r (n, 66)."""
    return r[:, mbs.INDEPENDENT] + (r[:, None, mbs.DEPENDENT] @ X)[:, 0]


def _torques_from(r: np.ndarray, X: np.ndarray, B: np.ndarray):
    """tau, F (n, 3) and H^-T (n, 3, 3) from r (n, 66), X (n, 63, 3), B (n, 3, 66): H^T tau = F.
    (An explicit 3 x 3 inverse: H is as well conditioned as the mechanism's Jacobian, and the estimate
    needs |H^-T| anyway.)"""
    F = -_driving(r, X)
    H_inv_t = _inverse3(np.swapaxes(B[:, :, mbs.DEPENDENT] @ X, -1, -2))           # H = d omega / d v
    return (H_inv_t @ F[..., None])[..., 0], F, H_inv_t


def torques(model: mbs.Model, masses: MassModel, q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray,
            X: np.ndarray | None = None, cond: np.ndarray | None = None, qdot_error: np.ndarray | None = None,
            qddot_error: np.ndarray | None = None) -> TorqueSolution:
    """Arm torques by virtual power from the driving multipliers (module doc).

    Parameters
    ----------
    q, qdot, qddot : ndarray, shape (n, 66)
        The kinematic solution.
    X : ndarray, shape (n, 63, 3), optional
        The velocity Jacobians dq_d/dv from the solver's factorization; None: ``velocity_jacobians``.
    cond : ndarray, shape (n,), optional
        Condition estimate of C_qd (the roundoff part of the error estimate; None: not counted).
    qdot_error, qddot_error : ndarray, shape (n, 66), optional
        The solver's first-order error estimates (None: not counted).
    """
    q, qdot, qddot = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, qdot, qddot))
    X = velocity_jacobians(model, q) if X is None else X
    B = arm_rate_rows(model, masses, q)
    r = generalised_forces(model, masses, q, qdot, qddot)
    tau, F, H_inv_t = _torques_from(r, X, B)
    error, roundoff = np.zeros_like(tau), np.zeros_like(tau)
    if qdot_error is not None and qddot_error is not None:
        # tau is linear in r and r in qddot; qdot enters quadratically: the first-order difference
        r_err = generalised_forces(model, masses, q, qdot + qdot_error, qddot + qddot_error) - r
        error += np.abs((H_inv_t @ -_driving(r_err, X)[..., None])[..., 0])
    if cond is not None:
        c = np.where(np.isfinite(cond), cond, np.nan)[:, None]
        absX = np.abs(X)
        d = mbs.DEPENDENT
        scale = (np.abs(r[:, None, d]) @ absX + np.abs(tau)[:, None, :] @ (np.abs(B[:, :, d]) @ absX))[:, 0]
        roundoff = EPS * c * (np.abs(H_inv_t) @ scale[..., None])[..., 0]
        error += roundoff
    return TorqueSolution(tau=tau, driving_force=F, predicted_error=error, roundoff=roundoff)


@dataclass
class Multipliers:
    """All 66 Lagrange multipliers at one sample, from a dense solve of C_q^T lambda = r (a diagnostic
    and a second implementation of the driving multipliers; rows in the order of C, eq. 2).

    Attributes
    ----------
    values : ndarray, shape (66,)
        lambda (N on point rows, N m on angle rows, N m on dot-product rows).
    categories : tuple of str
        Category of each row (``Model.row_categories``).
    residual : float
        max |C_q^T lambda - r| (the system is square; roundoff).
    """

    values: np.ndarray
    categories: tuple
    residual: float

    def of(self, category: str) -> np.ndarray:
        """The multipliers of one row category (``fixed``, ``revolute``, ``spherical``, ``flarm``,
        ``driving``)."""
        return self.values[np.array([c == category for c in self.categories])]


def multipliers(model: mbs.Model, masses: MassModel, q: np.ndarray, qdot: np.ndarray,
                qddot: np.ndarray) -> Multipliers:
    """lambda of C_q^T lambda = Q_e + Q_v - M qddot at one sample (q, qdot, qddot of shape (66,)), by a
    dense LU of the whole 66 x 66 C_q (``model.full_jacobian``)."""
    r = generalised_forces(model, masses, q[None], qdot[None], qddot[None])[0]
    C_q = mbs.full_jacobian(model, q)
    lam = np.linalg.solve(C_q.T, r)
    return Multipliers(values=lam, categories=tuple(model.row_categories),
                       residual=float(np.max(np.abs(C_q.T @ lam - r))))


def potential_energy(model: mbs.Model, masses: MassModel, q: np.ndarray) -> np.ndarray:
    """Gravity's potential energy sum m g z_c (J), shape (n,), for q of shape (n, 66)."""
    q = np.atleast_2d(q)
    angles = q.reshape(len(q), mbs.N_BODIES, 6)[:, :, 3:]
    A = model.batch.matrices(angles)
    z = q.reshape(len(q), mbs.N_BODIES, 6)[:, :, 2] + (A @ masses.com[None, :, :, None])[..., 2, 0]
    return masses.gravity * z @ masses.mass


__all__ = ["ROD_MASS", "MassModel", "build_mass_model", "generalised_forces", "mass_matrix", "arm_rate_rows",
           "velocity_jacobians", "TorqueSolution", "torques", "Multipliers", "multipliers",
           "potential_energy"]
