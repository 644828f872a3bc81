"""The simplified absolute-coordinate model of the paper (sections 4-7): bodies, coordinates, the
constraint vector C(q, t) and its analytic Jacobian C_q.

Bodies n = 0..10: 0 ground, 1..3 arms (chain i = 1..3 is body i), 4..9 forearms (chain i, forearm j = 1, 2
is body 4 + 2 (i - 1) + (j - 1)), 10 platform. Each body has q_n = [R_n (3); angles_n (3)]: the base-frame
position of its reference point (ground: origin; arm: arm midpoint; forearm: midpoint of b_ij c_ij;
platform: P) and three orientation angles of a rotation sequence (``study.mbs.rotations``); q has 66
coordinates, body n at ``q[6 n : 6 n + 6]`` (paper eq. 1).

Body frames: the arm's frame (3-1-3) is the paper's, angles (alpha_i, pi/2, psi_i) with body x along the
arm and body z = -e_t the revolute axis, so psi_i = -theta_i (section 5); with 1-2-3 Bryant angles the
arm frame is the base frame turned about e_t by theta_i (angles (0, 0, 0) at home; the paper's frame
would put chain 3's arm, alpha = 270 deg, exactly at the Bryant singularity b = -90 deg). Forearm frames
have body z along the forearm from c_ij up to b_ij and body x horizontal, so the third angle of either
sequence is the spin about the forearm's own axis. Ground and platform frames are the base frame at home.

Constraints in the paper's order (eq. 2), C = [C_f (6), C_rev (3 x 5), C_sph (12 x 3), C_FLARM (6),
C_in (3)]:

- C_f: q_0 = 0 (the ground's six coordinates pinned).
- C_rev, arm i on the ground: joint point coincidence R_0 + A_0 a_i - R_i - A_i u_i = 0 (3), and the arm's
  axis h_i (body z) normal to two ground vectors normal to the joint axis e_t:
  (A_i h_i) . (A_0 e_r) = 0, (A_i h_i) . (A_0 e_z) = 0 (2).
- C_sph: six upper (arm i - forearm ij at b_ij), then six lower (forearm ij - platform at c_ij):
  R_m + A_m u_m - R_n - A_n u_n = 0.
- C_FLARM (section 6), variant ``flarm``: ``spin`` holds each forearm's third angle (its spin about its
  own axis) at its initial value; ``azimuth`` holds the forearm's heading about the base vertical
  instead: for 3-1-3 the first angle at its initial value, for 1-2-3 (no heading angle) the forearm axis
  kept in its initial vertical plane, (A_f e_z) . (A_0 n0) = 0 with n0 the plane's horizontal normal.
- C_in: R_platform - P(t) = 0 (the driving constraints, section 6).

Units of the rows: point constraints m; angle constraints rad; dot products dimensionless.

The Jacobian is assembled analytically: every body-fixed vector u ("attachment") contributes
A u and dA/d angle_k u, computed for all attachments in one batched product, and scattered into a
preallocated matrix through flat index arrays prepared once (``Model``); the matrix is stored
column-major with the 63 dependent coordinates first, so the dependent block C_qd is a contiguous view
handed to LAPACK without a copy (partition of section 7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from study.loop_closure import inverse_kinematics
from study.mbs.rotations import RotationBatch, angles_from_matrix, matrix_from_angles, rotation_about
from study.params import E_Z, Robot

GROUND, PLATFORM = 0, 10
N_BODIES = 11
N_COORDINATES = 6 * N_BODIES
N_DRIVING = 3
N_CONSTRAINTS = N_COORDINATES - N_DRIVING  # 63 non-driving rows
#: q indices of the independent coordinates: the platform position, driven by C_in (section 7).
INDEPENDENT = np.array([6 * PLATFORM, 6 * PLATFORM + 1, 6 * PLATFORM + 2])
DEPENDENT = np.setdiff1d(np.arange(N_COORDINATES), INDEPENDENT)

ORIENTATIONS = ("hybrid", "euler313", "bryant123")
FLARMS = ("spin", "azimuth")

#: Row blocks of C in the paper's order (eq. 2): name -> (first row, number of rows).
CATEGORIES = {"fixed": (0, 6), "revolute": (6, 15), "spherical": (21, 36), "flarm": (57, 6),
              "driving": (63, 3)}


def arm_body(i: int) -> int:
    """Body index of the arm of chain ``i`` (0-based chain index)."""
    return 1 + i


def forearm_body(i: int, j: int) -> int:
    """Body index of forearm ``j`` (0, 1) of chain ``i`` (0-based)."""
    return 4 + 2 * i + j


def body_sequences(orientation: str) -> list[str]:
    """Rotation sequence of each of the 11 bodies for variant ``orientation``.

    ``hybrid``: the paper's 3-1-3 Euler angles for ground, arms and forearms, 1-2-3 Bryant angles for the
    platform only (its home orientation is the 3-1-3 singularity); ``euler313``: the paper everywhere;
    ``bryant123``: Bryant angles everywhere.
    """
    if orientation == "hybrid":
        return ["euler313"] * PLATFORM + ["bryant123"]
    if orientation in ("euler313", "bryant123"):
        return [orientation] * N_BODIES
    raise ValueError(f"unknown orientation {orientation!r}; known: {', '.join(ORIENTATIONS)}")


def body_frames(robot: Robot, sequences: list[str], theta: np.ndarray, P: np.ndarray):
    """Reference points and rotation matrices of the 11 bodies in the assembled pose (theta, P).

    Returns
    -------
    R : ndarray, shape (11, 3)
        Reference points (m).
    A : ndarray, shape (11, 3, 3)
        Body-to-base rotation matrices.
    """
    R = np.zeros((N_BODIES, 3))
    A = np.tile(np.eye(3), (N_BODIES, 1, 1))
    tips = robot.arm_tips(theta)
    upper = robot.upper_joints(theta)
    lower = robot.lower_joints(P)
    for i in range(3):
        n = arm_body(i)
        R[n] = 0.5 * (robot.a[i] + tips[i])
        if sequences[n] == "euler313":
            A[n] = matrix_from_angles("euler313", np.array([robot.alpha[i], 0.5 * math.pi, -theta[i]]))
        else:
            A[n] = rotation_about(robot.e_t[i], theta[i])
        for j in range(2):
            n = forearm_body(i, j)
            R[n] = 0.5 * (upper[i, j] + lower[i, j])
            z = (upper[i, j] - lower[i, j]) / np.linalg.norm(upper[i, j] - lower[i, j])
            x = np.cross(E_Z, z)
            x /= np.linalg.norm(x)
            A[n] = np.column_stack([x, np.cross(z, x), z])
    R[PLATFORM] = P
    return R, A


def configuration(robot: Robot, sequences: list[str], theta: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The 66 coordinates q of the pose (theta, P) (m, rad). The arms' 3-1-3 angles are written as the
    paper does, (alpha_i, pi/2, -theta_i); every other body's angles come from its rotation matrix."""
    R, A = body_frames(robot, sequences, theta, P)
    q = np.zeros(N_COORDINATES)
    for n in range(N_BODIES):
        q[6 * n: 6 * n + 3] = R[n]
        if n == GROUND:
            continue
        if 1 <= n <= 3 and sequences[n] == "euler313":
            q[6 * n + 3: 6 * n + 6] = (robot.alpha[n - 1], 0.5 * math.pi, -theta[n - 1])
        else:
            q[6 * n + 3: 6 * n + 6] = angles_from_matrix(sequences[n], A[n])
    return q


@dataclass
class Model:
    """What the model is: bodies, attachments, constraint layout and index arrays (built once).

    Attributes
    ----------
    orientation, flarm : str
        The variant.
    sequences : list of str
        Rotation sequence per body.
    q0 : ndarray, shape (66,)
        The configuration the model was assembled at (FLARM reference values are taken from it).
    att_body : ndarray of int, shape (n_att,)
        Body of each attachment (body-fixed vector).
    att_u : ndarray, shape (n_att, 3)
        The vector in body coordinates (m for points, unit for directions).
    pt_rows, pt_a1, pt_a2 : ndarray of int, shape (n_pt,)
        Point constraints: first row, attachment of the + side, of the - side.
    dot_rows, dot_a1, dot_a2 : ndarray of int, shape (n_dot,)
        Dot-product constraints (A_m h_m) . (A_n h_n) = 0.
    ang_rows, ang_coord : ndarray of int; ang_value : ndarray
        Angle constraints q[ang_coord] - ang_value = 0 (rad).
    joints : dict
        Joint counts by kind.
    """

    robot: Robot
    orientation: str
    flarm: str
    sequences: list[str]
    q0: np.ndarray
    att_body: np.ndarray
    att_u: np.ndarray
    pt_rows: np.ndarray
    pt_a1: np.ndarray
    pt_a2: np.ndarray
    dot_rows: np.ndarray
    dot_a1: np.ndarray
    dot_a2: np.ndarray
    ang_rows: np.ndarray
    ang_coord: np.ndarray
    ang_value: np.ndarray
    joints: dict
    rotations: RotationBatch = field(repr=False, default=None)
    # index arrays (prepared in __post_init__)
    colpos: np.ndarray = field(repr=False, default=None)

    def __post_init__(self) -> None:
        self.rotations = RotationBatch(self.sequences)
        colpos = np.empty(N_COORDINATES, dtype=int)
        colpos[DEPENDENT] = np.arange(len(DEPENDENT))
        colpos[INDEPENDENT] = len(DEPENDENT) + np.arange(len(INDEPENDENT))
        self.colpos = colpos
        m = N_CONSTRAINTS
        three = np.arange(3)
        # constraint rows, flattened per block
        self.pt_rows3 = (self.pt_rows[:, None] + three).ravel()
        # Jacobian: angle columns of point constraints; + side then - side: (2 n_pt, 3 k, 3 i)
        att = np.concatenate([self.pt_a1, self.pt_a2])
        rows = np.concatenate([self.pt_rows, self.pt_rows])
        ang_cols = 6 * self.att_body[att][:, None] + 3 + three                   # (2 n_pt, 3 k)
        self._pt_att = att
        self._pt_sign = np.concatenate([np.ones(len(self.pt_a1)), -np.ones(len(self.pt_a2))])[:, None, None]
        idx_pt = colpos[ang_cols][:, :, None] * m + (rows[:, None, None] + three[None, None, :])
        cols1 = 6 * self.att_body[self.dot_a1][:, None] + 3 + three
        cols2 = 6 * self.att_body[self.dot_a2][:, None] + 3 + three
        idx_d1 = colpos[cols1] * m + self.dot_rows[:, None]
        idx_d2 = colpos[cols2] * m + self.dot_rows[:, None]
        self._idx_varying = np.concatenate([idx_pt.ravel(), idx_d1.ravel(), idx_d2.ravel()])
        # constant entries: C_f identity, +/- I on the R columns of point constraints, angle constraints
        const_idx, const_val = [], []
        for r in range(6):
            const_idx.append(colpos[r] * m + r)
            const_val.append(1.0)
        for side, sign in ((self.pt_a1, 1.0), (self.pt_a2, -1.0)):
            for row, a in zip(self.pt_rows, side):
                for i in range(3):
                    const_idx.append(colpos[6 * self.att_body[a] + i] * m + row + i)
                    const_val.append(sign)
        for row, c in zip(self.ang_rows, self.ang_coord):
            const_idx.append(colpos[c] * m + row)
            const_val.append(1.0)
        self._idx_const = np.array(const_idx)
        self._val_const = np.array(const_val)
        every = np.concatenate([self._idx_varying, self._idx_const])
        if len(np.unique(every)) != len(every):
            raise AssertionError("Jacobian index arrays overlap: two constraint terms share one entry")

    # ---- counts ----
    @property
    def constraint_counts(self) -> dict:
        return {name: size for name, (_, size) in CATEGORIES.items()}

    def create_data(self) -> "Data":
        return Data(self)


class Data:
    """Buffers of one computation with a model (Pinocchio's model/data split): the Jacobian storage.

    ``C_q`` is the (63, 66) Jacobian of the non-driving rows in column order [dependent (63),
    independent (3)], column-major; ``C_qd`` and ``C_qi`` are views of its two blocks.
    """

    def __init__(self, model: Model):
        m = N_CONSTRAINTS
        self.buffer = np.zeros(N_COORDINATES * m)
        self.buffer[model._idx_const] = model._val_const
        self.C_q = self.buffer.reshape(N_COORDINATES, m).T
        self.C_qd = self.C_q[:, : len(DEPENDENT)]
        self.C_qi = self.C_q[:, len(DEPENDENT):]


def build_model(robot: Robot, orientation: str = "hybrid", flarm: str = "spin",
                P0: np.ndarray | None = None) -> Model:
    """Assemble the model at the loop-closure pose of platform position ``P0`` (default: home).

    The body-fixed vectors are read off that pose (so they are the geometry of section 5 in each body's
    frame), and the FLARM reference values are the pose's own angles.
    """
    if flarm not in FLARMS:
        raise ValueError(f"unknown flarm {flarm!r}; known: {', '.join(FLARMS)}")
    sequences = body_sequences(orientation)
    P0 = robot.home if P0 is None else np.asarray(P0, dtype=float)
    theta0 = inverse_kinematics(robot, P0)
    R, A = body_frames(robot, sequences, theta0, P0)
    q0 = configuration(robot, sequences, theta0, P0)
    upper, lower = robot.upper_joints(theta0), robot.lower_joints(P0)

    att_body: list[int] = []
    att_u: list[np.ndarray] = []

    def attach(n: int, point=None, direction=None) -> int:
        """Body-fixed vector of body n from a base-frame point (or direction) in the assembly pose."""
        u = A[n].T @ (np.asarray(point) - R[n]) if point is not None else A[n].T @ np.asarray(direction)
        att_body.append(n)
        att_u.append(u)
        return len(att_body) - 1

    pt_rows, pt_a1, pt_a2, dot_rows, dot_a1, dot_a2 = [], [], [], [], [], []
    row = CATEGORIES["revolute"][0]
    for i in range(3):  # C_rev: arm i on the ground, 5 rows each
        n = arm_body(i)
        pt_rows.append(row)
        pt_a1.append(attach(GROUND, point=robot.a[i]))
        pt_a2.append(attach(n, point=robot.a[i]))
        for k, ground_vector in enumerate((robot.e_r[i], E_Z)):
            dot_rows.append(row + 3 + k)
            dot_a1.append(attach(n, direction=robot.e_t[i]))
            dot_a2.append(attach(GROUND, direction=ground_vector))
        row += 5
    for i in range(3):  # C_sph, upper: arm i - forearm ij at b_ij
        for j in range(2):
            pt_rows.append(row)
            pt_a1.append(attach(arm_body(i), point=upper[i, j]))
            pt_a2.append(attach(forearm_body(i, j), point=upper[i, j]))
            row += 3
    for i in range(3):  # C_sph, lower: forearm ij - platform at c_ij
        for j in range(2):
            pt_rows.append(row)
            pt_a1.append(attach(forearm_body(i, j), point=lower[i, j]))
            pt_a2.append(attach(PLATFORM, point=lower[i, j]))
            row += 3
    ang_rows, ang_coord = [], []
    for i in range(3):  # C_FLARM
        for j in range(2):
            n = forearm_body(i, j)
            if flarm == "spin":
                ang_rows.append(row)
                ang_coord.append(6 * n + 5)
            elif sequences[n] == "euler313":
                ang_rows.append(row)
                ang_coord.append(6 * n + 3)
            else:
                axis = A[n][:, 2]
                normal = np.cross(E_Z, axis)
                dot_rows.append(row)
                dot_a1.append(attach(n, direction=axis))
                dot_a2.append(attach(GROUND, direction=normal / np.linalg.norm(normal)))
            row += 1
    assert row == N_CONSTRAINTS
    ang_coord_arr = np.array(ang_coord, dtype=int)
    as_int = lambda x: np.array(x, dtype=int)  # noqa: E731
    return Model(robot=robot, orientation=orientation, flarm=flarm, sequences=sequences, q0=q0,
                 att_body=as_int(att_body), att_u=np.array(att_u), pt_rows=as_int(pt_rows),
                 pt_a1=as_int(pt_a1), pt_a2=as_int(pt_a2), dot_rows=as_int(dot_rows),
                 dot_a1=as_int(dot_a1), dot_a2=as_int(dot_a2), ang_rows=as_int(ang_rows),
                 ang_coord=ang_coord_arr, ang_value=q0[ang_coord_arr].copy(),
                 joints={"revolute": 3, "spherical": 12})


def constraints(model: Model, q: np.ndarray) -> np.ndarray:
    """The 63 non-driving constraints C(q) (m, rad or dimensionless by row, see module doc), shape (63,)."""
    body = q.reshape(N_BODIES, 6)
    A = model.rotations.matrices(body[:, 3:])
    X = body[model.att_body, :3] + (A[model.att_body] @ model.att_u[:, :, None])[:, :, 0]
    Au = X - body[model.att_body, :3]
    C = np.empty(N_CONSTRAINTS)
    C[:6] = q[:6]
    C[model.pt_rows3] = (X[model.pt_a1] - X[model.pt_a2]).ravel()
    C[model.dot_rows] = np.einsum("ij,ij->i", Au[model.dot_a1], Au[model.dot_a2])
    C[model.ang_rows] = q[model.ang_coord] - model.ang_value
    return C


def evaluate(model: Model, data: Data, q: np.ndarray) -> np.ndarray:
    """C(q) (63,) and the Jacobian, written into ``data.C_q`` (63 x 66, dependent columns first)."""
    body = q.reshape(N_BODIES, 6)
    A4 = model.rotations.matrices_and_derivatives(body[:, 3:])                 # (11, 4, 3, 3)
    W = (A4[model.att_body] @ model.att_u[:, None, :, None])[..., 0]            # (n_att, 4, 3)
    Au, dAu = W[:, 0], W[:, 1:]                                                 # (n_att, 3), (n_att, 3 k, 3)
    X = body[model.att_body, :3] + Au
    C = np.empty(N_CONSTRAINTS)
    C[:6] = q[:6]
    C[model.pt_rows3] = (X[model.pt_a1] - X[model.pt_a2]).ravel()
    h1, h2 = Au[model.dot_a1], Au[model.dot_a2]
    C[model.dot_rows] = np.einsum("ij,ij->i", h1, h2)
    C[model.ang_rows] = q[model.ang_coord] - model.ang_value
    data.buffer[model._idx_varying] = np.concatenate([
        (model._pt_sign * dAu[model._pt_att]).ravel(),
        np.einsum("nki,ni->nk", dAu[model.dot_a1], h2).ravel(),
        np.einsum("nki,ni->nk", dAu[model.dot_a2], h1).ravel()])
    return C


def full_constraints(model: Model, q: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The paper's whole C(q, t) (66,): the 63 rows of ``constraints`` and C_in = R_platform - P(t)."""
    return np.concatenate([constraints(model, q), q[INDEPENDENT] - np.asarray(P, dtype=float)])


def full_jacobian(model: Model, q: np.ndarray) -> np.ndarray:
    """The paper's square C_q (66, 66), rows in the order of eq. 2, columns in the order of q."""
    data = model.create_data()
    evaluate(model, data, q)
    out = np.zeros((N_COORDINATES, N_COORDINATES))
    out[:N_CONSTRAINTS] = data.C_q[:, model.colpos]
    out[N_CONSTRAINTS + np.arange(N_DRIVING), INDEPENDENT] = 1.0
    return out


def structural_pattern(model: Model) -> np.ndarray:
    """Entries of C_q (66, 66) that the assembly writes (structurally non-zero), bool."""
    m = N_CONSTRAINTS
    pattern = np.zeros((N_COORDINATES, N_COORDINATES), dtype=bool)
    idx = np.concatenate([model._idx_varying, model._idx_const])
    position, row = np.divmod(idx, m)
    inverse = np.empty_like(model.colpos)
    inverse[model.colpos] = np.arange(N_COORDINATES)
    pattern[row, inverse[position]] = True
    pattern[m + np.arange(N_DRIVING), INDEPENDENT] = True
    return pattern


def arm_angles(model: Model, q: np.ndarray, qdot: np.ndarray | None = None):
    """theta (rad, positive down) and omega (rad/s) of the three arms, from the arms' orientation.

    The arm direction d = A_i u_dir (u_dir the body-fixed unit vector from the joint to the tip) gives
    theta = atan2(-d . e_z, d . e_r); for a rotation about e_t, omega = e_t . (d x d_dot) with
    d_dot = sum_k dA_i/d angle_k u_dir angle_dot_k. Works for any rotation sequence.

    Parameters
    ----------
    q, qdot : ndarray, shape (n, 66)

    Returns
    -------
    theta, omega : ndarray, shape (n, 3) (omega None if qdot is None)
    """
    robot = model.robot
    q = np.atleast_2d(q)
    n = q.shape[0]
    theta = np.empty((n, 3))
    omega = np.empty((n, 3)) if qdot is not None else None
    for i in range(3):
        b = arm_body(i)
        u_dir = -model.att_u[model.pt_a2[i]]
        u_dir = u_dir / np.linalg.norm(u_dir)
        angles = q[:, 6 * b + 3: 6 * b + 6]
        batch = RotationBatch([model.sequences[b]] * n)
        A4 = batch.matrices_and_derivatives(angles)                              # (n, 4, 3, 3)
        W = A4 @ u_dir                                                           # (n, 4, 3)
        d = W[:, 0]
        theta[:, i] = np.arctan2(-d[:, 2], d @ robot.e_r[i])
        if qdot is not None:
            d_dot = np.einsum("nki,nk->ni", W[:, 1:], np.atleast_2d(qdot)[:, 6 * b + 3: 6 * b + 6])
            omega[:, i] = np.cross(d, d_dot) @ robot.e_t[i]
    return theta, omega
