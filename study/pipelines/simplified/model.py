"""The simplified absolute-coordinate model of the paper (sections 4-7): bodies, coordinates, the
constraint vector C(q, t) and its analytic Jacobian C_q.

Bodies n = 0..10: 0 ground, 1..3 arms (chain i = 1..3 is body i), 4..9 forearms (chain i, forearm j = 1, 2
is body 4 + 2 (i - 1) + (j - 1)), 10 platform. Each body has q_n = [R_n (3); angles_n (3)]: the base-frame
position of its reference point (ground: origin; arm: arm midpoint; forearm: midpoint of b_ij c_ij;
platform: P) and three orientation angles of a rotation sequence (``study.pipelines.simplified.rotations``); q has 66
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
from dataclasses import dataclass

import numpy as np

from study.delta.kinematics import inverse_kinematics
from study.pipelines.simplified.rotations import (RotationBatch, RotationKernel, angles_from_matrix, matrix_from_angles,
                                 rotation_about)
from study.delta.robot import E_Z, Robot

GROUND, PLATFORM = 0, 10
N_BODIES = 11
N_COORDINATES = 6 * N_BODIES
N_DRIVING = 3
N_CONSTRAINTS = N_COORDINATES - N_DRIVING  # 63 non-driving rows
#: q indices of the independent coordinates: the platform position, driven by C_in (section 7).
INDEPENDENT = np.array([6 * PLATFORM, 6 * PLATFORM + 1, 6 * PLATFORM + 2])
DEPENDENT = np.setdiff1d(np.arange(N_COORDINATES), INDEPENDENT)
PLATFORM_POSITION = slice(6 * PLATFORM, 6 * PLATFORM + 3)  # the same coordinates as a slice (cheaper)

ORIENTATIONS = ("hybrid", "euler313", "bryant123")
FLARMS = ("spin", "azimuth")
#: Jacobian assembly: ``exact``, or the diagnostic ``heading-sign`` (see ``build_model``).
JACOBIANS = ("exact", "heading-sign")
#: For the nine ordered angle pairs (k, l), row-major, the copy of ``RotationKernel.SECOND_ORDER`` that
#: holds d2A/(d angle_k d angle_l).
_PAIR_COPY = np.array([4, 7, 8, 7, 5, 9, 8, 9, 6])
#: Body-frame y axis, the axis of the heading-sign term (see ``Model``).
_E_Y = np.array([0.0, 1.0, 0.0])

#: Constraint categories in the paper's order (eq. 2).
CATEGORY_ORDER = ("fixed", "revolute", "spherical", "flarm", "driving")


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

    Attachments are body-fixed vectors u (body ``att_body[a]``, body coordinates ``att_u[a]``). The first
    ``2 n_pt`` are the two sides of the point constraints, side 2 stored negated, so that point constraint
    p is R_m - R_n + A_m u[2p] + A_n u[2p + 1] and its angle derivatives are dA/d angle_k u, unsigned. The
    rest are pairs (``dot_a1``, ``dot_a2``) of directions of the dot-product constraints.

    Attributes
    ----------
    orientation, flarm : str
    sequences : list of str
        Rotation sequence per body.
    q0 : ndarray, shape (66,)
        The configuration the model was assembled at (FLARM reference values are taken from it).
    att_body : ndarray of int, shape (n_att,)
    att_u : ndarray, shape (n_att, 3)
        m for points, unit vectors for directions.
    pt_rows : ndarray of int, shape (n_pt,)
        First row of each point constraint; its bodies are ``att_body[2p]`` (+ side), ``att_body[2p+1]``.
    dot_rows, dot_a1, dot_a2 : ndarray of int, shape (n_dot,)
        Dot-product constraints (A_m h_m) . (A_n h_n) = 0: row and the two attachments.
    ang_rows, ang_coord : ndarray of int; ang_value : ndarray
        Angle constraints q[ang_coord] - ang_value = 0 (rad).
    arm_direction : ndarray, shape (3, 3)
        Unit vector from joint to tip of each arm, body coordinates (for theta and omega).
    joints : dict
        Joints by kind, counted as the constraints were built.
    row_categories : tuple of str, length 66
        Category of every row of C, driving rows included.
    jacobian : str
        ``exact`` (default) or ``heading-sign``: a diagnostic Jacobian with a flipped sign in its heading column (the candidate root cause).
        The point-constraint Jacobian of a body is -A u~ G (Shabana, *Computational Dynamics*, sec. 2.6),
        G the 3-1-3 matrix that maps the angle rates to the body-frame angular velocity; its heading
        column is (sin(theta) sin(psi), sin(theta) cos(psi), cos(theta)). ``heading-sign`` writes
        -sin(theta) cos(psi) for the middle entry in the point constraints of every forearm: the heading
        column of those rows becomes dA/d phi u + 2 sin(theta) cos(psi) A (u x e_y). C itself, the
        other columns and the other bodies are untouched; gamma (``second_variation``) stays exact.
    """

    robot: Robot
    orientation: str
    flarm: str
    sequences: list[str]
    q0: np.ndarray
    att_body: np.ndarray
    att_u: np.ndarray
    pt_rows: np.ndarray
    dot_rows: np.ndarray
    dot_a1: np.ndarray
    dot_a2: np.ndarray
    ang_rows: np.ndarray
    ang_coord: np.ndarray
    ang_value: np.ndarray
    arm_direction: np.ndarray
    joints: dict
    row_categories: tuple
    jacobian: str = "exact"

    def __post_init__(self) -> None:
        m, three = N_CONSTRAINTS, np.arange(3)
        self.rotations = RotationKernel(self.sequences)
        self.batch = RotationBatch(self.sequences)  # the general evaluator (second variations)
        self.n_pt_att = 2 * len(self.pt_rows)
        # A u for every attachment as one dense product (all bodies x all attachments, 11 x too much
        # arithmetic but a single BLAS call) followed by a gather of each attachment's own body block.
        n_att = len(self.att_body)
        self._uT = np.ascontiguousarray(self.att_u.T)                                # (3, n_att)
        own = np.arange(n_att)[:, None]
        self._take3 = (3 * self.att_body[:, None] + three) * n_att + own             # (n_att, 3)
        self._take12 = (12 * self.att_body[:, None] + np.arange(12)) * n_att + own   # (n_att, 12)
        self._take30 = (30 * self.att_body[:, None] + np.arange(30)) * n_att + own   # (n_att, 30)
        colpos = np.empty(N_COORDINATES, dtype=int)
        colpos[DEPENDENT] = np.arange(len(DEPENDENT))
        colpos[INDEPENDENT] = len(DEPENDENT) + np.arange(len(INDEPENDENT))
        self.colpos = colpos
        # Linear part of C (every row but the dot products):
        # C_lin = L_q q + L_u (A u of the point attachments, flattened) - offset.
        self._L_q = np.zeros((m, N_COORDINATES))
        self._L_q[np.arange(6), np.arange(6)] = 1.0                                   # C_f
        pt_att_rows = np.repeat(self.pt_rows, 2)                                      # row of each attachment
        pt_sign = np.tile([1.0, -1.0], len(self.pt_rows))
        for a in range(self.n_pt_att):
            rows = pt_att_rows[a] + three
            self._L_q[rows, 6 * self.att_body[a] + three] += pt_sign[a]
        self._L_q[self.ang_rows, self.ang_coord] = 1.0
        self._L_u = np.zeros((m, 3 * self.n_pt_att))
        for a in range(self.n_pt_att):
            self._L_u[pt_att_rows[a] + three, 3 * a + three] = 1.0
        self._offset = np.zeros(m)
        self._offset[self.ang_rows] = self.ang_value
        # ... as one product C_lin = L z with z = [q; A u of the point attachments; 1]
        self._L = np.hstack([self._L_q, self._L_u, -self._offset[:, None]])
        self._take3_points = self._take3[: self.n_pt_att]
        self._dot_pairs = np.stack([self.dot_a1, self.dot_a2], axis=1)                # (n_dot, 2)
        self._take3_dots = self._take3[self._dot_pairs]
        # Jacobian entries that change with q: angle columns of point and dot constraints.
        ang_cols = 6 * self.att_body[:, None] + 3 + three                              # (n_att, 3 k)
        idx_pt = (colpos[ang_cols[: self.n_pt_att]][:, :, None] * m
                  + pt_att_rows[:, None, None] + three[None, None, :])                  # (n_pt_att, 3 k, 3 i)
        idx_d1 = colpos[ang_cols[self.dot_a1]] * m + self.dot_rows[:, None]
        idx_d2 = colpos[ang_cols[self.dot_a2]] * m + self.dot_rows[:, None]
        self._idx_varying = np.concatenate([idx_pt.ravel(), np.hstack([idx_d1, idx_d2]).ravel()])
        # Dot constraints from G = W_1 W_2^T (4 x 4 per constraint, W = [A h, dA/d1 h, dA/d2 h, dA/d3 h]):
        # G[0, 0] is the constraint, G[k, 0] and G[0, k] its derivatives on either body's angle k.
        self._dot_jacobian = np.array([4, 8, 12, 1, 2, 3])                            # in G.reshape(16)
        # Constant entries: the non-zeros of L_q (R columns of points, C_f, angle constraints).
        rows, cols = np.nonzero(self._L_q)
        self._idx_const = colpos[cols] * m + rows
        self._val_const = self._L_q[rows, cols]
        every = np.concatenate([self._idx_varying, self._idx_const])
        if len(np.unique(every)) != len(every):
            raise AssertionError("Jacobian index arrays overlap: two constraint terms share one entry")
        # heading-sign: the point attachments of 3-1-3 forearms, their bodies and u x e_y
        forearms = [forearm_body(i, j) for i in range(3) for j in range(2)]
        typo = [a for a in range(self.n_pt_att)
                if self.att_body[a] in forearms and self.sequences[self.att_body[a]] == "euler313"]
        if self.jacobian == "heading-sign" and len(typo) != 2 * len(forearms):
            raise ValueError("jacobian=heading-sign is defined for 3-1-3 forearms only (orientation "
                             f"{self.orientation!r} gives them other angles)")
        self._typo_att = np.array(typo, dtype=int)
        self._typo_body = self.att_body[self._typo_att]
        self._typo_w = np.cross(self.att_u[self._typo_att], _E_Y)
        # Second variations B(a, b) (``evaluate(..., second=True)``, ``apply_second_variation``) as one
        # dense product per sample, B = S z with z = [x_ab (99), p (3 n_dot)]:
        # - x_ab = a_k b_l for the nine ordered angle pairs (k, l) of every body (11 x 9); S's columns for
        #   them hold A_kl u summed over a point row's two attachments, and for a dot-product row
        #   (A_m h_m) . (A_n h_n) the terms (A_kl h_m) . (A_n h_n) and (A_m h_m) . (A_kl h_n);
        # - p = the componentwise products (A_a h_m)_i (A_b h_n)_i + (A_b h_m)_i (A_a h_n)_i of each dot
        #   row, summed into it by S's last 3 n_dot columns (constant); A_a h = S_a a_angles with S_a
        #   (2 x 3 n_dot, 33): the first directions of every dot row, then the second ones.
        n_nine = 9 * N_BODIES
        nine = np.arange(9)
        n_dot = len(self.dot_rows)
        self._s_columns = n_nine + 3 * n_dot
        cols = self._s_columns
        idx_pt = ((pt_att_rows[:, None, None] + three[None, None, :]) * cols
                  + 9 * self.att_body[: self.n_pt_att, None, None] + nine[None, :, None])     # (n_pt_att, 9, 3)
        idx_d1 = self.dot_rows[:, None] * cols + 9 * self.att_body[self.dot_a1, None] + nine  # (n_dot, 9)
        idx_d2 = self.dot_rows[:, None] * cols + 9 * self.att_body[self.dot_a2, None] + nine
        self._idx_s = np.concatenate([idx_pt.ravel(), idx_d1.ravel(), idx_d2.ravel()])
        if len(np.unique(self._idx_s)) != len(self._idx_s):
            raise AssertionError("second-variation index arrays overlap")
        # ... taken from W10 (n_att, 10, 3): for pair (k, l) the copy _PAIR_COPY[3 k + l]
        pair_take = lambda att: ((att[:, None, None] * 10 + _PAIR_COPY[None, :, None]) * 3  # noqa: E731
                                 + three[None, None, :])
        self._take_s_pt = pair_take(np.arange(self.n_pt_att)).ravel()
        self._take_s_d1, self._take_s_d2 = pair_take(self.dot_a1), pair_take(self.dot_a2)  # (n_dot, 9, 3)
        self._s_constant = (self.dot_rows[:, None] * cols + n_nine + 3 * np.arange(n_dot)[:, None] + three).ravel()
        dirs = np.concatenate([self.dot_a1, self.dot_a2])
        self._idx_sa = ((3 * np.arange(2 * n_dot)[:, None, None] + three[None, None, :]) * 3 * N_BODIES
                        + 3 * self.att_body[dirs, None, None] + three[None, :, None]).ravel()   # (2 n_dot, 3 k, 3 i)
        self._take_sa = ((dirs[:, None, None] * 10 + 1 + three[None, :, None]) * 3 + three[None, None, :]).ravel()
        # the 33 angle coordinates of q, body by body
        self._angle_idx = (6 * np.arange(N_BODIES)[:, None] + 3 + three).ravel()

    @property
    def constraint_counts(self) -> dict:
        """Rows of C by category, in the paper's order: counted from the rows the model built."""
        return {name: self.row_categories.count(name) for name in CATEGORY_ORDER}

    @property
    def categories(self) -> dict:
        """Row block of each category: name -> (first row, number of rows)."""
        return {name: (self.row_categories.index(name), size) for name, size in self.constraint_counts.items()}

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
        # second variations (``evaluate(..., second=True)``): S and S_a (see Model)
        n_dot = len(model.dot_rows)
        self.S = np.zeros((m, model._s_columns))
        self.S.reshape(-1)[model._s_constant] = 1.0
        self.S_a = np.zeros((2 * 3 * n_dot, 3 * N_BODIES))


def build_model(robot: Robot, orientation: str = "hybrid", flarm: str = "spin",
                P0: np.ndarray | None = None, jacobian: str = "exact") -> Model:
    """Assemble the model at the loop-closure pose of platform position ``P0`` (default: home).

    The body-fixed vectors are read off that pose (so they are the geometry of section 5 in each body's
    frame), and the FLARM reference values are the pose's own angles. ``jacobian="heading-sign"`` builds
    the diagnostic Jacobian of ``Model.jacobian`` (3-1-3 forearms only: orientation hybrid or euler313).
    """
    if flarm not in FLARMS:
        raise ValueError(f"unknown flarm {flarm!r}; known: {', '.join(FLARMS)}")
    if jacobian not in JACOBIANS:
        raise ValueError(f"unknown jacobian {jacobian!r}; known: {', '.join(JACOBIANS)}")
    sequences = body_sequences(orientation)
    P0 = robot.home if P0 is None else np.asarray(P0, dtype=float)
    theta0 = inverse_kinematics(robot, P0)
    R, A = body_frames(robot, sequences, theta0, P0)
    q0 = configuration(robot, sequences, theta0, P0)
    upper, lower = robot.upper_joints(theta0), robot.lower_joints(P0)

    def local_point(n: int, point: np.ndarray) -> np.ndarray:
        return A[n].T @ (np.asarray(point) - R[n])

    point_att: list[tuple[int, np.ndarray]] = []     # (body, u) pairs, side 2 negated
    pt_rows: list[int] = []
    dot_att: list[tuple[int, np.ndarray]] = []
    dot_rows: list[int] = []

    def point_constraint(row: int, m: int, n: int, point: np.ndarray) -> None:
        pt_rows.append(row)
        point_att.extend([(m, local_point(m, point)), (n, -local_point(n, point))])

    def dot_constraint(row: int, m: int, h_m: np.ndarray, n: int, h_n: np.ndarray) -> None:
        dot_rows.append(row)
        dot_att.extend([(m, A[m].T @ h_m), (n, A[n].T @ h_n)])

    categories: list[str] = []  # category of every row, in order
    joints = {"revolute": 0, "spherical": 0}

    def new_rows(category: str, size: int) -> int:
        categories.extend([category] * size)
        return len(categories) - size

    new_rows("fixed", 6)  # C_f: the ground's own six coordinates (written directly in L_q)
    for i in range(3):  # C_rev: arm i on the ground, 5 rows each
        row = new_rows("revolute", 5)
        point_constraint(row, GROUND, arm_body(i), robot.a[i])
        dot_constraint(row + 3, arm_body(i), robot.e_t[i], GROUND, robot.e_r[i])
        dot_constraint(row + 4, arm_body(i), robot.e_t[i], GROUND, E_Z)
        joints["revolute"] += 1
    for i in range(3):  # C_sph, upper: arm i - forearm ij at b_ij
        for j in range(2):
            point_constraint(new_rows("spherical", 3), arm_body(i), forearm_body(i, j), upper[i, j])
            joints["spherical"] += 1
    for i in range(3):  # C_sph, lower: forearm ij - platform at c_ij
        for j in range(2):
            point_constraint(new_rows("spherical", 3), forearm_body(i, j), PLATFORM, lower[i, j])
            joints["spherical"] += 1
    ang_rows, ang_coord = [], []
    for i in range(3):  # C_FLARM
        for j in range(2):
            n = forearm_body(i, j)
            row = new_rows("flarm", 1)
            if flarm == "spin":
                ang_rows.append(row)
                ang_coord.append(6 * n + 5)
            elif sequences[n] == "euler313":
                ang_rows.append(row)
                ang_coord.append(6 * n + 3)
            else:
                axis = A[n][:, 2]
                normal = np.cross(E_Z, axis)
                dot_constraint(row, n, axis, GROUND, normal / np.linalg.norm(normal))
    if len(categories) != N_CONSTRAINTS:
        raise AssertionError(f"the model built {len(categories)} non-driving rows, expected {N_CONSTRAINTS}")
    new_rows("driving", N_DRIVING)  # C_in: R_platform - P(t), handled by the partition (section 7)
    attachments = point_att + dot_att
    n_pt_att = len(point_att)
    dot_a1 = n_pt_att + 2 * np.arange(len(dot_rows))
    arm_direction = np.array([A[arm_body(i)].T @ (robot.arm_tips(theta0)[i] - robot.a[i]) / robot.L
                              for i in range(3)])
    ang_coord_arr = np.array(ang_coord, dtype=int)
    return Model(robot=robot, orientation=orientation, flarm=flarm, sequences=sequences, q0=q0,
                 att_body=np.array([b for b, _ in attachments], dtype=int),
                 att_u=np.array([u for _, u in attachments]), pt_rows=np.array(pt_rows, dtype=int),
                 dot_rows=np.array(dot_rows, dtype=int), dot_a1=dot_a1, dot_a2=dot_a1 + 1,
                 ang_rows=np.array(ang_rows, dtype=int), ang_coord=ang_coord_arr,
                 ang_value=q0[ang_coord_arr].copy(), arm_direction=arm_direction, joints=joints,
                 row_categories=tuple(categories), jacobian=jacobian)


def constraints(model: Model, q: np.ndarray) -> np.ndarray:
    """The 63 non-driving constraints C(q) (m, rad or dimensionless by row, see module doc), shape (63,)."""
    A = model.rotations.matrices(q.reshape(N_BODIES, 6)[:, 3:])
    Y = A.reshape(3 * N_BODIES, 3) @ model._uT                                      # every body x every u
    z = np.empty(model._L.shape[1])
    z[:N_COORDINATES] = q
    Y.take(model._take3_points, out=z[N_COORDINATES:-1].reshape(-1, 3))
    z[-1] = 1.0
    C = model._L @ z
    h = Y.take(model._take3_dots)                                                    # (n_dot, 2, 3)
    C[model.dot_rows] = np.einsum("ij,ij->i", h[:, 0], h[:, 1])
    return C


def evaluate(model: Model, data: Data, q: np.ndarray, second: bool = False) -> np.ndarray:
    """C(q) (63,) and the Jacobian, written into ``data.C_q`` (63 x 66, dependent columns first).

    ``second=True`` also writes the matrices of the second variation B(a, b) = (C_q a)_q b at q into
    ``data`` (for ``apply_second_variation``), from the same batched rotation products.
    """
    angles = q.reshape(N_BODIES, 6)[:, 3:]
    if second:
        A10 = model.rotations.second_order(angles)                                   # (11, 10, 3, 3)
        W10 = (A10.reshape(30 * N_BODIES, 3) @ model._uT).take(model._take30).reshape(-1, 10, 3)
        _fill_second_variation(model, data, W10)
        A4, W = A10[:, :4], W10[:, :4]
    else:
        A4 = model.rotations.matrices_and_derivatives(angles)                          # (11, 4, 3, 3)
        W = (A4.reshape(12 * N_BODIES, 3) @ model._uT).take(model._take12).reshape(-1, 4, 3)  # (n_att, 4, 3)
    z = np.empty(model._L.shape[1])
    z[:N_COORDINATES] = q
    z[N_COORDINATES:-1].reshape(-1, 3)[:] = W[: model.n_pt_att, 0]
    z[-1] = 1.0
    C = model._L @ z
    Wd = W[model._dot_pairs]                                                         # (n_dot, 2, 4, 3)
    G = (Wd[:, 0] @ Wd[:, 1].transpose(0, 2, 1)).reshape(-1, 16)
    C[model.dot_rows] = G[:, 0]
    if model.jacobian == "heading-sign":
        # the diagnostic typo (Model.jacobian): + 2 sin(theta) cos(psi) A (u x e_y) in the heading column
        angles = q.reshape(N_BODIES, 6)[model._typo_body, 3:]
        factor = 2.0 * np.sin(angles[:, 1]) * np.cos(angles[:, 2])
        A = A4[model._typo_body, 0]
        W = W.copy()  # (W may be a view of the second-order products, which stay exact)
        W[model._typo_att, 1] += factor[:, None] * np.einsum("nij,nj->ni", A, model._typo_w)
    data.buffer[model._idx_varying] = np.concatenate([W[: model.n_pt_att, 1:].ravel(),
                                                      G[:, model._dot_jacobian].ravel()])
    return C


def _fill_second_variation(model: Model, data: Data, W10: np.ndarray) -> None:
    """Write S and S_a of ``apply_second_variation`` into ``data`` from every attachment's
    [A u, A_k u (3), A_kl u (6)], W10 of shape (n_att, 10, 3) (``RotationKernel.SECOND_ORDER``)."""
    flat = W10.reshape(-1)
    h1, h2 = W10[model.dot_a1, 0], W10[model.dot_a2, 0]                                 # (n_dot, 3)
    data.S.reshape(-1)[model._idx_s] = np.concatenate([
        flat.take(model._take_s_pt),
        np.einsum("kci,ki->kc", flat.take(model._take_s_d1), h2).ravel(),
        np.einsum("kci,ki->kc", flat.take(model._take_s_d2), h1).ravel()])
    data.S_a.reshape(-1)[model._idx_sa] = flat.take(model._take_sa)


def apply_second_variation(model: Model, data: Data, pairs: np.ndarray) -> np.ndarray:
    """B(a, b) = (C_q a)_q b, shape (m, 63), for the direction pairs ``pairs`` (2, m, 66), a = pairs[0],
    b = pairs[1], at the q of the last ``evaluate(model, data, q, second=True)``.

    Only the orientation angles enter C non-linearly. A point row is the sum over its two attachments
    of A_ab u = sum_kl A_kl u a_k b_l (A_kl the second angle derivatives of the body's rotation
    matrix); a dot-product row (A_m h_m) . (A_n h_n) follows the product rule, (A_ab h_m) . (A_n h_n) +
    (A_a h_m) . (A_b h_n) + (A_b h_m) . (A_a h_n) + (A_m h_m) . (A_ab h_n), with A_a = sum_k A_k a_k;
    the linear rows (C_f, the angle rows of FLARM) give 0. One product B = S [x_ab, p] (see ``Model``).
    """
    m = pairs.shape[1]
    rates = pairs.reshape(2 * m, N_COORDINATES).take(model._angle_idx, axis=1)          # (2 m, 33)
    ra, rb = rates[:m], rates[m:]
    z = np.empty((m, model._s_columns))
    np.multiply(ra.reshape(m, N_BODIES, 3, 1), rb.reshape(m, N_BODIES, 1, 3),
                out=z[:, : 9 * N_BODIES].reshape(m, N_BODIES, 3, 3))
    H = (rates @ data.S_a.T).reshape(2, m, 2, -1)                                       # [a|b], dirs, 3 n_dot
    z[:, 9 * N_BODIES:] = H[0, :, 0] * H[1, :, 1] + H[1, :, 0] * H[0, :, 1]
    return z @ data.S.T


def second_variation(model: Model, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The symmetric bilinear form B(a, b) = (C_q a)_q b of the 63 non-driving rows at ``q``:
    B(a, b)_r = sum_ij d2C_r/(dq_i dq_j) a_i b_j, analytic (``_fill_second_variation``). The exact C is
    differentiated under every ``jacobian`` variant.

    With a = b = qdot, -B is gamma, the right-hand side of the acceleration equation C_q qddot = gamma
    (``gamma``). The solver uses ``evaluate(..., second=True)`` and ``apply_second_variation`` instead,
    sharing the rotation matrices with the Jacobian.

    Parameters
    ----------
    q : ndarray, shape (66,)
        Coordinates (m, rad).
    a, b : ndarray, shape (..., 66)
        Coordinate increments or rates (broadcast against each other).

    Returns
    -------
    ndarray, shape (..., 63)
        Per row: the row's unit times those of a and b per rad^2 (point rows m, others dimensionless).
    """
    data = model.create_data()
    evaluate(model, data, q, second=True)
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    lead = a.shape[:-1]
    out = apply_second_variation(model, data, np.stack([a.reshape(-1, N_COORDINATES), b.reshape(-1, N_COORDINATES)]))
    return out.reshape(*lead, N_CONSTRAINTS)


def gamma(model: Model, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """gamma = -(C_q qdot)_q qdot (63,) at (q, qdot), so that C_q qddot = gamma (Shabana, *Computational
    Dynamics*, eq. 3.122, with C_t = 0 for the non-driving rows). Units per row: m/s^2 (points),
    1/s^2 (dot products); 0 for the linear rows."""
    return -second_variation(model, q, qdot, qdot)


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

    The arm direction d = A_i u_dir (u_dir the body-fixed unit vector from joint to tip) gives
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
    arms = [arm_body(i) for i in range(3)]
    angles = q.reshape(len(q), N_BODIES, 6)[:, arms, 3:]                               # (n, 3, 3)
    A4 = RotationBatch([model.sequences[b] for b in arms]).matrices_and_derivatives(angles)
    W = (A4 @ model.arm_direction[None, :, None, :, None])[..., 0]                     # (n, 3 arm, 4, 3)
    d = W[:, :, 0]
    theta = np.arctan2(-d[..., 2], np.einsum("nij,ij->ni", d, robot.e_r))
    if qdot is None:
        return theta, None
    rates = np.atleast_2d(qdot).reshape(len(q), N_BODIES, 6)[:, arms, 3:]
    d_dot = np.einsum("nakj,nak->naj", W[:, :, 1:], rates)
    omega = np.einsum("naj,aj->na", np.cross(d, d_dot), robot.e_t)
    return theta, omega


def arm_accelerations(model: Model, q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray) -> np.ndarray:
    """Angular accelerations alpha = d omega / dt (rad/s^2, sign as theta: positive down) of the arms.

    With d = A_i u_dir the arm direction (``arm_angles``), omega = e_t . (d x d_dot) and, since
    d_dot x d_dot = 0, alpha = e_t . (d x d_ddot) with d_ddot = A_ab u_dir (a = b = the angle rates) +
    sum_k dA_i/d angle_k u_dir angle_ddot_k.

    Parameters
    ----------
    q, qdot, qddot : ndarray, shape (n, 66)

    Returns
    -------
    ndarray, shape (n, 3)
    """
    q = np.atleast_2d(q)
    arms = [arm_body(i) for i in range(3)]
    shape = (len(q), N_BODIES, 6)
    angles = q.reshape(shape)[:, arms, 3:]
    rates = np.atleast_2d(qdot).reshape(shape)[:, arms, 3:]
    accelerations = np.atleast_2d(qddot).reshape(shape)[:, arms, 3:]
    batch = RotationBatch([model.sequences[b] for b in arms])
    # [A, A_rates, A_rates, A_(rates, rates)] and [A, A_acc, ...]
    V = batch.variations(angles[None], np.stack([rates, accelerations]), np.stack([rates, accelerations]))
    u = model.arm_direction[None, :, :, None]
    d = (V[0, :, :, 0] @ u)[..., 0]
    d_ddot = (V[0, :, :, 3] @ u)[..., 0] + (V[1, :, :, 1] @ u)[..., 0]
    return np.einsum("naj,aj->na", np.cross(d, d_ddot), model.robot.e_t)

