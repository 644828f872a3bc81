"""Reference inverse dynamics of the Delta in closed form: the actuator torques of the study's mass model.

The robot has three degrees of freedom, the arm angles theta; every body's motion follows from theta,
omega, alpha and the platform's P, V, A (closed-form kinematics, ``study.delta.kinematics``). The torques come
from the principle of virtual power in the three arm angles (Kane's form of d'Alembert's principle, e.g.
Kane and Levinson, "Dynamics: Theory and Applications", 1985, ch. 6): for every virtual arm rate
delta omega,

    sum_i tau_i delta omega_i = sum_bodies [ m (a_G - g) . delta v_G + dH_G/dt . delta w ],

with g = -gravity e_z, a_G and v_G the acceleration and velocity of a body's centre of mass, H_G its angular
momentum about it and w its angular velocity. Joints are frictionless, the constraint forces do no virtual
work. The bodies (``study.delta.robot.Inertia``):

- arm i: rotates about the fixed axis e_t,i through a_i with angular velocity omega_i e_t,i (see
  ``study.delta.robot``: theta is positive down, so d b_i / d theta_i = e_t x (b_i - a_i)); its term is
  ``arm_inertia alpha_i`` plus gravity on its centre of mass at ``arm_com`` along the arm (a rotation about a
  fixed axis has no velocity term about that axis);
- forearm ij: a uniform slender rod from b_ij to c_ij; its centre of mass at the middle, its angular velocity
  normal to its axis n = (c - b)/Lf, w = n x dn/dt (the spin about its own axis carries no inertia and is
  left undefined), dH/dt = (m Lf^2 / 12) n x d2n/dt2 (for w normal to n, the transverse inertia acts as a
  scalar and the gyroscopic term w x I w vanishes);
- connecting rod (typical model, two per chain, at d1 and d2 along the chain's two forearms): the two
  forearms of a chain are parallel and equally long (a parallelogram, ``models/README.md``), so the rod
  keeps its direction e_t and translates with its attachment points s = b + (d/Lf)(c - b); only its mass
  counts;
- platform: a point mass at P (it does not rotate).

The velocity relation of chain i is d_i . (v_b,i - V) = 0 with the forearm vector d_i = b_i - (P + r cos(delta)
e_r,i) (``study.delta.kinematics``); differentiating once more gives the closed-form arm acceleration

    d_i . A = J_theta,i alpha_i + w_i,   w_i = omega_i^2 d_i . d2b_i/dtheta_i^2 + |v_b,i - V|^2,

so the platform acceleration splits into A = G alpha + J_P^-1 w with G = J_P^-1 diag(J_theta) = dV/d omega,
the platform's velocity Jacobian. The torques split the same way: ``inertia`` = M(theta) alpha (all
accelerations proportional to alpha), ``velocity`` = the quadratic terms (the accelerations at alpha = 0:
the arm tips' centripetal d2b/dtheta2 omega^2 and the platform's A - G alpha), ``gravity`` = the static
torques (dV/dtheta through the mechanism).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from study.errors import ParameterError
from study.delta.kinematics import arm_rate_jacobian, forearm_vectors
from study.delta.robot import E_Z, Inertia, Robot

#: Names of the three parts of the torque, in the order ``ReferenceTorques.parts`` returns them.
TERMS = ("gravity", "inertia", "velocity")


@dataclass
class ReferenceTorques:
    """Actuator torques of the mass model along a motion, and their split.

    Attributes
    ----------
    tau : ndarray, shape (n, 3)
        Actuator torque on arm i about e_t,i (N m), positive in the sense that increases theta_i;
        ``tau = gravity + inertia + velocity``.
    gravity : ndarray, shape (n, 3)
        Static part g(theta) = dV/dtheta (N m).
    inertia : ndarray, shape (n, 3)
        Acceleration part M(theta) alpha (N m).
    velocity : ndarray, shape (n, 3)
        Quadratic velocity part h(theta, omega) (N m).
    closure : ndarray, shape (n,)
        Largest second-order loop-closure residual of the inputs over the chains,
        |d . A - J_theta alpha - w| / (L Lf) (1/s^2): roundoff when P, V, A, theta, omega, alpha are
        consistent; large when alpha does not belong to A.
    rods : bool
        Whether the connecting rods' mass was included.
    """

    tau: np.ndarray
    gravity: np.ndarray
    inertia: np.ndarray
    velocity: np.ndarray
    closure: np.ndarray
    rods: bool = True

    def parts(self) -> dict[str, np.ndarray]:
        """The three parts by name (``TERMS``), each (n, 3) N m."""
        return {"gravity": self.gravity, "inertia": self.inertia, "velocity": self.velocity}

    def peak(self) -> np.ndarray:
        """Peak |tau| of each chain over the motion, shape (3,) (N m)."""
        return np.max(np.abs(self.tau), axis=0)

    def shares(self) -> dict[str, np.ndarray]:
        """Share of each part per chain, shape (3,) each: the part's mean |.| over the motion divided by the
        sum of the three parts' mean |.| (the three shares add up to 1; a part that cancels another one
        still counts with its full size)."""
        mean_abs = {k: np.mean(np.abs(v), axis=0) for k, v in self.parts().items()}
        total = sum(mean_abs.values())
        with np.errstate(invalid="ignore", divide="ignore"):
            return {k: np.where(total > 0, v / total, np.nan) for k, v in mean_abs.items()}

    def peak_shares(self) -> dict[str, np.ndarray]:
        """Peak |part| of each chain as a fraction of the chain's peak |tau|, shape (3,) each (the parts
        peak at different times, so these need not add up to 1)."""
        peak = self.peak()
        with np.errstate(invalid="ignore", divide="ignore"):
            return {k: np.max(np.abs(v), axis=0) / peak for k, v in self.parts().items()}


def require_inertia(robot: Robot) -> Inertia:
    """The robot's mass model; ParameterError if its file has no ``[inertia]`` section."""
    if robot.inertia is None:
        raise ParameterError(f"robot {robot.name!r} has no [inertia] section: torques need the mass model")
    return robot.inertia


def _tip_derivatives(robot: Robot, theta: np.ndarray):
    """d b_i / d theta_i and d2 b_i / d theta_i^2, each shape (..., 3, 3) [.., chain, xyz] (m/rad, m/rad^2)."""
    c = np.cos(theta)[..., None]
    s = np.sin(theta)[..., None]
    db = robot.L * (-s * robot.e_r - c * E_Z)
    d2b = robot.L * (-c * robot.e_r + s * E_Z)
    return db, d2b


def platform_jacobian(robot: Robot, P: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """G = dV/d omega, the platform's velocity Jacobian in the arm rates: V = G omega.

    Parameters
    ----------
    P : ndarray, shape (n, 3)
        Platform centre (m).
    theta : ndarray, shape (n, 3)
        Arm angles (rad).

    Returns
    -------
    G : ndarray, shape (n, 3, 3)
        [sample, xyz, chain] (m/rad); column k is the platform velocity per unit omega_k.
    """
    J_theta, J_P = arm_rate_jacobian(robot, P, theta)
    # J_P V = diag(J_theta) omega  ->  G = J_P^-1 diag(J_theta)
    return np.linalg.solve(J_P, np.eye(3)[None] * J_theta[:, None, :])


def _velocity_product(robot: Robot, P, V, theta, omega):
    """w_i = omega_i^2 d_i . d2b_i + |v_b,i - V|^2 (m^2/s^2), shape (n, 3), and d, db, d2b."""
    d = forearm_vectors(robot, P, theta)
    db, d2b = _tip_derivatives(robot, theta)
    rel = db * omega[..., None] - V[..., None, :]  # d(d_i)/dt = v_b,i - V
    w = omega**2 * np.einsum("...ij,...ij->...i", d, d2b) + np.einsum("...ij,...ij->...i", rel, rel)
    return w, d, db, d2b


def _generalised_forces(robot: Robot, inertia: Inertia, db: np.ndarray, G: np.ndarray, n_axis: np.ndarray,
                        acc_b: np.ndarray, acc_P: np.ndarray, rods: bool) -> np.ndarray:
    """sum over the forearms, rods and platform of [m a_G . dv_G/d omega_k + dH/dt . dw/d omega_k].

    ``acc_b`` (n, 3, 3) are accelerations of the arm tips (of both upper joints b_ij of chain i: the
    +/- (Lr/2) e_t offsets lie along the fixed arm axis) and ``acc_P`` (n, 3) that of the platform (and of
    every lower joint c_ij: the platform does not rotate); every point of a forearm or rod is an affine
    combination x = (1 - lam) b + lam c of its chain's two ends, with acceleration and velocity Jacobian
    the same combination (the body is rigid). ``n_axis`` (n, 3, 3) is the unit forearm direction
    (c - b)/Lf of each chain. Returns shape (n, 3) (N m).
    """
    def point_masses(mass: float, lam: float) -> np.ndarray:
        # tau_k += m a_x . [(1 - lam) delta_ik db_i + lam G[:, k]], summed over the chains i
        a_x = (1.0 - lam) * acc_b + lam * acc_P[:, None, :]
        own = mass * (1.0 - lam) * np.einsum("nix,nix->ni", a_x, db)
        through_platform = mass * lam * np.einsum("nix,nxk->nk", a_x, G)
        return own + through_platform

    # Two forearms per chain with identical motion (parallelogram): translation of the centre of mass ...
    tau = point_masses(2.0 * inertia.forearm_mass, 0.5)
    # ... and rotation: dH/dt = I_t n x n'' with I_t = m Lf^2/12, n'' = (a_c - a_b)/Lf; the virtual angular
    # velocity is n x dn/d omega_k with dn/d omega_k = (G[:, k] - delta_ik db_i)/Lf, and
    # dH/dt . (n x u) = (dH/dt x n) . u.
    I_t = 2.0 * inertia.forearm_mass * robot.Lf**2 / 12.0
    n_dd = (acc_P[:, None, :] - acc_b) / robot.Lf
    h = np.cross(I_t * np.cross(n_axis, n_dd), n_axis) / robot.Lf
    tau += np.einsum("nix,nxk->nk", h, G) - np.einsum("nix,nix->ni", h, db)
    if rods:
        # Each rod joins the chain's two forearms at the same fraction d/Lf of their length, and both of
        # its ends move alike: it translates with s = b + (d/Lf)(c - b).
        for d_rod in (robot.d1, robot.d2):
            tau += point_masses(inertia.rod_mass, d_rod / robot.Lf)
    tau += inertia.platform_mass * np.einsum("nx,nxk->nk", acc_P, G)
    return tau


def reference_torques(robot: Robot, P: np.ndarray, V: np.ndarray, A: np.ndarray, theta: np.ndarray,
                      omega: np.ndarray, alpha: np.ndarray, rods: bool = True) -> ReferenceTorques:
    """Actuator torques of the mass model (``robot.inertia``) along a motion, by virtual power.

    Parameters
    ----------
    robot : Robot
        With a mass model (``[inertia]``).
    P, V, A : array_like, shape (n, 3)
        Platform centre (m), velocity (m/s), acceleration (m/s^2).
    theta, omega, alpha : array_like, shape (n, 3)
        Arm angles (rad), rates (rad/s), accelerations (rad/s^2) of the same motion (e.g. from
        ``kinematics.inverse_kinematics``, ``kinematics.arm_rates`` and ``kinematics.arm_accelerations``).
    rods : bool
        Include the six connecting rods' mass (the typical model); False leaves it out (the simplification).

    Returns
    -------
    ReferenceTorques
        ``tau`` (n, 3) N m and its gravity / inertia / velocity split.
    """
    inertia = require_inertia(robot)
    P, V, A, theta, omega, alpha = (np.atleast_2d(np.asarray(x, dtype=float))
                                    for x in (P, V, A, theta, omega, alpha))
    w, d, db, d2b = _velocity_product(robot, P, V, theta, omega)
    J_theta = np.einsum("nij,nij->ni", d, db)
    G = platform_jacobian(robot, P, theta)
    n_axis = -d / robot.Lf  # c - b = -(b - (P + r cos(delta) e_r)) for both forearms of a chain

    # Accelerations of the arm tips and the platform, split into the part proportional to alpha and the rest.
    acc_b_alpha = db * alpha[..., None]
    acc_b_velocity = d2b * (omega**2)[..., None]
    acc_P_alpha = np.einsum("nxk,nk->nx", G, alpha)
    acc_P_velocity = A - acc_P_alpha
    g_up = np.broadcast_to(inertia.gravity * E_Z, P.shape)  # "a - g" of a uniform field: +g e_z everywhere

    def forces(acc_b, acc_P):
        return _generalised_forces(robot, inertia, db, G, n_axis, acc_b, acc_P, rods)

    # Arms: I alpha about the fixed axis; gravity on the centre of mass at arm_com along the arm,
    # m g e_z . d(com)/dtheta = -m g c cos(theta).
    arm_gravity = -inertia.arm_mass * inertia.gravity * inertia.arm_com * np.cos(theta)
    gravity = forces(np.broadcast_to(g_up[:, None, :], db.shape), g_up) + arm_gravity
    inertia_part = forces(acc_b_alpha, acc_P_alpha) + inertia.arm_inertia * alpha
    velocity = forces(acc_b_velocity, acc_P_velocity)
    closure = np.max(np.abs(np.einsum("nij,nj->ni", d, A) - J_theta * alpha - w), axis=-1) / (robot.L * robot.Lf)
    return ReferenceTorques(gravity + inertia_part + velocity, gravity, inertia_part, velocity, closure,
                            rods=rods)
