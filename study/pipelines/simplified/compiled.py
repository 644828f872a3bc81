"""``solver=block``: the exact solver of the simplified model (``solver.solve_trajectory`` under ``lu``),
compiled with numba and with linear algebra that follows the block structure of C_qd.

What it computes is what ``solve_trajectory(..., solver="lu", position="newton")`` computes, sample by
sample with the same rules and the same ``Options``: the predictor q_k = q_(k-1) + dt qdot_(k-1) with the
platform position set to P(t_k), the modified Newton iteration on the 63 non-driving rows (frozen
factorization, renewed when a step is not ``min_contraction`` times shorter or after
``max_frozen_iterations``; stop on the residual, the contraction estimate or, with fresh factors, a step
below ``tol_step``; the residual re-checked at the accepted q), one factorization at the converged q, the
velocity solve C_qd qdot_d = -C_qi v, and, with the same factors (no new factorization), the acceleration
solve C_qd qddot_d = gamma - C_qi a_P. The whole loop over the samples is one compiled call: the time
per sample is arithmetic, not the interpreter (measured: ~94 % of the numpy evaluation's time as
per-call overhead).

Second implementation of C and C_q. Only the geometry is taken from ``model.Model`` (which rows join which
bodies at which body-fixed vectors, the FLARM reference angles). The rotation matrices, their first and
second angle derivatives and every entry of C, C_q and gamma are evaluated here by code of their own, so
that the tests compare two implementations (``evaluate`` and ``gamma`` against ``model.constraints``,
``model.full_jacobian`` and its finite differences).

Block structure (orientation=hybrid, flarm=spin). Order the 63 dependent coordinates as ground (6), chain
1, 2, 3 (its two forearms and its arm, 18 each) and the platform's three angles, and the rows as C_f (6)
and chain 1, 2, 3 (5 revolute, 6 upper and 6 lower spherical, 2 FLARM rows: 19 each). Then

    C_qd = [ I    0    0    0    0  ]      G_i (19 x 6): the revolute rows on the ground's coordinates,
           [ G_1  B_1  0    0    E_1]      B_i (19 x 18): chain i's rows on its own coordinates,
           [ G_2  0    B_2  0    E_2]      E_i (19 x 3): the lower spherical rows on the platform angles.
           [ G_3  0    0    B_3  E_3]

The ground rows give the ground's unknowns at once. Gaussian elimination with partial (row) pivoting of
the 18 chain columns of [B_i E_i] within chain i's 19 rows (B_i has full column rank: with the platform
held, a chain's arm angle is fixed by its loop; one row is left over) leaves P_i [B_i E_i] = L_i [[U_i,
F_i], [0, s_i^T]], and the three left-over rows s_i^T form a 3 x 3 system S in the platform angles
(the platform's rotation balances the three chains' excess rows). This is an exact LU factorization of
C_qd with a structured pivot order: 3 eliminations of 19 x 21 and one 3 x 3 instead of a dense 63 x 63
LU, a few per cent of its flops even before the sparsity inside the blocks is used (below). Pivoting is restricted to a chain's
rows; the growth factor is that of partial pivoting on a 19 x 21 block. A pivot that is exactly zero is
refused (the model is singular there; ``lu`` refuses on dgetrf's info > 0).

Condition estimate. ``lu`` refuses a C_qd whose LAPACK dgecon 1-norm estimate exceeds ``max_cond``; here
the same estimate is made from the block factors: ||C_qd||_1 exactly (column sums of the blocks) times
Higham's estimate of ||C_qd^-1||_1 (N. J. Higham, "FORTRAN codes for estimating the one-norm of a real or
complex matrix", ACM TOMS 14 (1988) 381-396, Algorithm 4.1: Hager's method with at most 5 iterations and
the alternating-sign extra vector, the algorithm of LAPACK's dlacn2), with solves by C_qd and C_qd^T
through the block factors, every factorization. The estimate is a lower bound of ||C_qd^-1||_1, usually
exact; dgecon runs the same algorithm on U^-1 L^-1 = C_qd^-1 P (its columns permuted by dgetrf's pivots),
so the two estimates can pick different columns and differ slightly where the estimate is not exact.

Second derivatives (gamma). For r = A(phi) u (u body-fixed) at qddot = 0, r' = omega x r and
r'' = alpha0 x r + omega x (omega x r), with omega the body's base-frame angular velocity and alpha0 its
rate at zero angle accelerations. For A = E_1(a) E_2(b) E_3(c) (rotations about the base axes e_1, e_2,
e_3 of the sequence), omega = w1 + w2 + w3 with w1 = a' e_1, w2 = b' E_1 e_2, w3 = c' E_1 E_2 e_3; the
direction E_1 e_2 turns with w1 and E_1 E_2 e_3 with w1 + w2, so alpha0 = w1 x w2 + (w1 + w2) x w3. Then
gamma = -(C_q qdot)_q qdot is, per row: point constraints -(r_m'' + r_n'') (side n stored negated); dot
products (A_m h_m).(A_n h_n): -(h_m'' . h_n + 2 h_m' . h_n' + h_m . h_n''); C_f and the FLARM rows are
linear in q: 0. No row depends on t (C_in is handled by the partition), so C_t = C_tt = C_qt = 0. The arm
accelerations follow the same way: alpha_i = e_t . (d x d'') for d = A_i u_dir, with the angle
accelerations added to alpha0. ``arm_motion`` reads theta, omega, alpha a second way (Leibniz's rule on
the product of the three rotations and their derivatives) for the tests.

Error estimates. As ``solver.accelerations_and_estimates`` (main's numpy solver), with the same factors:
dq = C_qd^-1 C(q) (the Newton correction left over), dqdot = -C_qd^-1 B(qdot, dq) and
dqddot = -C_qd^-1 [B(qddot, dq) + 2 B(qdot, dqdot)], with B(a, b) = (C_q a)_q b the symmetric bilinear
second variation: the polarization of the quadratic form above (omega and alpha0 of a and of b per body,
``_second_variation``), so B(qdot, qdot) = -gamma.

Cost. The elimination touches structural non-zeros only: rows are grouped per forearm, and a symbolic
elimination in ``block_layout`` (conservative for any pivot choice) bounds the rows a pivot search has to
look at and the columns a pivot row can fill; numerically the non-zero patterns of L and U are recorded
at each factorization and the solves run on them. On the paper's path a sample costs ~2 Newton
iterations (2 evaluations of C, 2 solves), one evaluation of C and C_q, one factorization with its
condition estimate (5 solves; ~4 us), the velocity and acceleration solves with gamma (~3 us), the error
estimates (3 solves, 3 second variations; ~4 us): ~21 us per sample on this machine unloaded, against
~27 us for one bare 66 x 66 ``numpy.linalg.solve`` (numbers: ``delta-study bench``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from study.errors import SolverError, VariantError
from study.pipelines.simplified.model import (DEPENDENT, INDEPENDENT, N_BODIES, N_CONSTRAINTS, N_COORDINATES, PLATFORM,
                             Model, arm_body, forearm_body)
from study.pipelines.result import variant_label
from study.pipelines.simplified.rotations import SEQUENCES
from study.pipelines.simplified.solver import Options, TrajectorySolution, svd_rank
from study.delta.trajectory import Trajectory

#: The variant the block structure is written for (the default model); other variants are refused.
SUPPORTED = {"orientation": "hybrid", "flarm": "spin", "position": "newton", "jacobian": "exact"}

N_CHAINS = 3
BLOCK_ROWS = 19      # rows of one chain: 5 revolute + 6 upper + 6 lower spherical + 2 FLARM
CHAIN_COLS = 18      # coordinates of one chain: its two forearms, then its arm
N_GROUND = 6         # the ground's coordinates, pinned by the 6 rows of C_f
N_PLATFORM_ANGLES = 3
BLOCK_COLS = CHAIN_COLS + N_PLATFORM_ANGLES
#: Flat Jacobian storage: the chain blocks [B_i E_i] (3 x 19 x 21), then the ground blocks G_i (3 x 19 x 6).
_B_SIZE = N_CHAINS * BLOCK_ROWS * BLOCK_COLS
_G_SIZE = N_CHAINS * BLOCK_ROWS * N_GROUND
#: Iterations of the norm estimator (Higham 1988, Algorithm 4.1; ITMAX of LAPACK's dlacn2).
ESTIMATOR_ITERATIONS = 5

# Kernel outcomes
OK, BAD_ASSEMBLY, NOT_AT_START, SINGULAR, NOT_CONVERGED = range(5)


@dataclass(frozen=True)
class BlockLayout:
    """The model's geometry and the block structure as flat arrays for the compiled kernels.

    Attributes
    ----------
    axes : ndarray of int, shape (11, 3)
        Axis (0 = x, 1 = y, 2 = z) of each body's three elementary rotations.
    pt_body : ndarray of int, shape (n_pt, 2)
        Bodies m, n of each point constraint R_m - R_n + A_m u_m + A_n u_n = 0.
    pt_u : ndarray, shape (n_pt, 2, 3)
        Body-fixed vectors (m), side n negated.
    pt_row : ndarray of int, shape (n_pt,)
        First of the constraint's three rows (paper order).
    pt_idx : ndarray of int, shape (n_pt, 2, 3, 3)
        Flat storage index of dC_(row + i) / d angle_k of side s's body: [p, s, k, i].
    dot_body, dot_h, dot_row, dot_idx : ndarray
        Dot-product constraints (A_m h_m).(A_n h_n) = 0: bodies (n_dot, 2), unit vectors (n_dot, 2, 3),
        row (n_dot,), storage index of d / d angle_k of either side's body (n_dot, 2, 3).
    ang_row, ang_coord, ang_value : ndarray
        Angle constraints q[ang_coord] - ang_value = 0 (rad).
    J0 : ndarray, shape (1539,)
        The constant entries (+/-1 of R columns and angle rows) in the flat storage, zero elsewhere.
    C_qi : ndarray, shape (63, 3)
        The constant independent block (the platform position's columns).
    chain_rows : ndarray of int, shape (3, 19)
        Paper row of each local row of chain i.
    chain_cols : ndarray of int, shape (3, 18)
        Position among the 63 dependent coordinates of each local column of chain i.
    platform_cols : ndarray of int, shape (3,)
        Positions of the platform's angles among the dependent coordinates.
    dependent : ndarray of int, shape (63,)
        q index of each dependent coordinate (``model.DEPENDENT``).
    ground_rows : ndarray of int, shape (3, n_g)
        Local rows of chain i with terms on the ground's coordinates (its revolute rows).
    arms : ndarray of int, shape (3,)
        Body of each chain's arm.
    arm_direction : ndarray, shape (3, 3)
        Unit vector from joint to tip of each arm, body coordinates (``model.arm_direction``).
    e_r, e_t : ndarray, shape (3, 3)
        Radial and tangential unit vectors of the chains (the robot's).
    row_end, u_struct, u_struct_count : ndarray of int
        Structural bounds of the eliminations (``_symbolic_elimination``).
    """

    axes: np.ndarray
    pt_body: np.ndarray
    pt_u: np.ndarray
    pt_row: np.ndarray
    pt_idx: np.ndarray
    dot_body: np.ndarray
    dot_h: np.ndarray
    dot_row: np.ndarray
    dot_idx: np.ndarray
    ang_row: np.ndarray
    ang_coord: np.ndarray
    ang_value: np.ndarray
    J0: np.ndarray
    C_qi: np.ndarray
    chain_rows: np.ndarray
    chain_cols: np.ndarray
    platform_cols: np.ndarray
    dependent: np.ndarray
    ground_rows: np.ndarray
    arms: np.ndarray
    arm_direction: np.ndarray
    e_r: np.ndarray
    e_t: np.ndarray
    row_end: np.ndarray
    u_struct: np.ndarray
    u_struct_count: np.ndarray

    def arrays(self) -> tuple:
        """The arrays in the kernels' order (a plain tuple: what numba passes fastest)."""
        return (self.axes, self.pt_body, self.pt_u, self.pt_row, self.pt_idx, self.dot_body, self.dot_h,
                self.dot_row, self.dot_idx, self.ang_row, self.ang_coord, self.ang_value, self.J0, self.C_qi,
                self.chain_rows, self.chain_cols, self.platform_cols, self.dependent, self.ground_rows,
                self.row_end, self.u_struct, self.u_struct_count)

    def arm_arrays(self) -> tuple:
        """(arms, arm_direction, e_r, e_t) for the kernels' reading of theta, omega, alpha."""
        return (self.arms, self.arm_direction, self.e_r, self.e_t)


def check_supported(model: Model, position: str = "newton") -> None:
    """VariantError unless the model is the one the block structure is written for."""
    # ``jacobian`` (a diagnostic variant of the model on the main line) has to be the exact one
    got = {"orientation": model.orientation, "flarm": model.flarm, "position": position,
           "jacobian": getattr(model, "jacobian", "exact")}
    if got != SUPPORTED:
        wanted = variant_label(SUPPORTED)
        given = variant_label({k: v for k, v in got.items() if SUPPORTED[k] != v})
        raise VariantError(f"solver=block solves only {wanted} (got {given}); solver=lu, lstsq or linsolve "
                           "solve every variant")


def _chain_of_body(body: int) -> int:
    """Chain (0..2) of an arm or forearm; -1 for the ground, -2 for the platform."""
    if body == 0:
        return -1
    if body == PLATFORM:
        return -2
    return body - 1 if body <= 3 else (body - 4) // 2


#: The block structure of each model topology met in this process (``_block_structure``), by
#: ``_structure_key``: it depends on which bodies every row couples, not on the geometry, so every robot and
#: start point of one variant shares it (the layout's index work is ~1.5 ms a model, its numbers ~0.1 ms).
_STRUCTURES: dict[tuple, dict] = {}


def _structure_key(model: Model) -> tuple:
    """What the block structure depends on: the bodies' rotation sequences and the model's index arrays."""
    arrays = (model.pt_rows, model.att_body, model.dot_a1, model.dot_a2, model.dot_rows, model.ang_rows,
              model.ang_coord)
    return (tuple(model.sequences),) + tuple((a.dtype.str, a.shape, a.tobytes()) for a in map(np.asarray, arrays))


def block_layout(model: Model) -> BlockLayout:
    """Read the geometry off ``model`` and lay out the block structure (computed once per topology,
    ``_STRUCTURES``); AssertionError if the model's rows do not have it (a change in ``model.py`` the block
    solver does not know about)."""
    key = _structure_key(model)
    if key not in _STRUCTURES:
        _STRUCTURES[key] = _block_structure(model)
    att_u = model.att_u
    n_pt = len(model.pt_rows)
    # copies: a layout is the caller's to keep (a few microseconds; the index work is what is saved)
    return BlockLayout(**{name: value.copy() for name, value in _STRUCTURES[key].items()},
                       pt_u=att_u[: 2 * n_pt].reshape(n_pt, 2, 3).astype(float),
                       dot_h=np.stack([att_u[model.dot_a1], att_u[model.dot_a2]], axis=1).astype(float),
                       ang_value=model.ang_value.astype(float),
                       arm_direction=np.ascontiguousarray(model.arm_direction, dtype=float),
                       e_r=np.ascontiguousarray(model.robot.e_r), e_t=np.ascontiguousarray(model.robot.e_t))


def _block_structure(model: Model) -> dict:
    """The fields of ``BlockLayout`` that depend on the model's topology only (every field but the
    geometry: pt_u, dot_h, ang_value, arm_direction, e_r, e_t), read off its index arrays."""
    m = N_CONSTRAINTS
    n_pt = len(model.pt_rows)
    att_body = model.att_body
    pt_body = att_body[: 2 * n_pt].reshape(n_pt, 2).astype(np.int64)
    dot_body = np.stack([att_body[model.dot_a1], att_body[model.dot_a2]], axis=1).astype(np.int64)
    # bodies touched by every row (C_f rows: the ground, handled apart)
    row_bodies: list[set[int]] = [set() for _ in range(m)]
    for p, row in enumerate(model.pt_rows):
        for i in range(3):
            row_bodies[row + i].update(int(b) for b in pt_body[p])
    for d, row in enumerate(model.dot_rows):
        row_bodies[row].update(int(b) for b in dot_body[d])
    for row, coord in zip(model.ang_rows, model.ang_coord):
        row_bodies[row].add(int(coord) // 6)
    fixed_rows = [r for r in range(m) if not row_bodies[r]]
    if fixed_rows != list(range(N_GROUND)):
        raise AssertionError(f"expected C_f in rows 0-5, rows without constraint terms: {fixed_rows}")
    chain_rows: list[list[int]] = [[] for _ in range(N_CHAINS)]
    for row in range(N_GROUND, m):
        chains = {_chain_of_body(b) for b in row_bodies[row]} - {-1, -2}
        if len(chains) != 1:
            raise AssertionError(f"row {row} couples chains {sorted(chains)}: no block structure")
        chain_rows[chains.pop()].append(row)
    if any(len(rows) != BLOCK_ROWS for rows in chain_rows):
        raise AssertionError(f"chain blocks of {[len(r) for r in chain_rows]} rows, expected {BLOCK_ROWS}")
    # Rows grouped by the first of the chain's bodies they touch in the elimination order (forearm 1,
    # forearm 2, arm; stable in the paper's order): each forearm's 7 rows, then the 5 revolute rows. The
    # pivot search for a column then runs over its group only (see _symbolic_elimination).
    slot_of = {}
    for c in range(N_CHAINS):
        for slot, body in enumerate([forearm_body(c, 0), forearm_body(c, 1), arm_body(c)]):
            slot_of[body] = slot
    chain_rows = [sorted(rows, key=lambda r: min(slot_of.get(b, 3) for b in row_bodies[r]))
                  for rows in chain_rows]
    row_chain, row_local = np.full(m, -1), np.full(m, -1)
    for c, rows in enumerate(chain_rows):
        row_chain[rows], row_local[rows] = c, np.arange(BLOCK_ROWS)
    # column classes of the 66 q coordinates: ground, chain c local column, platform angle, independent
    dep_position = np.full(N_COORDINATES, -1)
    dep_position[DEPENDENT] = np.arange(len(DEPENDENT))
    chain_cols = np.empty((N_CHAINS, CHAIN_COLS), dtype=np.int64)
    col_local = np.full(N_COORDINATES, -1)
    for c in range(N_CHAINS):
        # forearms first, then the arm: elimination in this column order is nested (see _factorize)
        for slot, body in enumerate([forearm_body(c, 0), forearm_body(c, 1), arm_body(c)]):
            coords = 6 * body + np.arange(6)
            chain_cols[c, 6 * slot: 6 * slot + 6] = dep_position[coords]
            col_local[coords] = 6 * slot + np.arange(6)
    platform_angles = 6 * PLATFORM + 3 + np.arange(N_PLATFORM_ANGLES)
    col_local[platform_angles] = CHAIN_COLS + np.arange(N_PLATFORM_ANGLES)
    col_local[:N_GROUND] = np.arange(N_GROUND)
    if not np.array_equal(dep_position[:N_GROUND], np.arange(N_GROUND)):
        raise AssertionError("the ground's coordinates are not the first dependent coordinates")
    independent = set(int(c) for c in INDEPENDENT)

    def index(row: int, col: int) -> int:
        """Flat storage index of entry (row, q column); -1 for an independent column."""
        if col in independent:
            return -1
        c, local = row_chain[row], row_local[row]
        body_chain = _chain_of_body(col // 6)
        if body_chain == -1:
            return _B_SIZE + (c * BLOCK_ROWS + local) * N_GROUND + col_local[col]
        if body_chain in (c, -2):
            return (c * BLOCK_ROWS + local) * BLOCK_COLS + col_local[col]
        raise AssertionError(f"row {row} (chain {c}) has a term in column {col} of chain {body_chain}")

    J0 = np.zeros(_B_SIZE + _G_SIZE)
    C_qi = np.zeros((m, len(INDEPENDENT)))
    written: set[int] = set()

    def claim(flat: int) -> int:
        if flat in written:
            raise AssertionError("two constraint terms share one Jacobian entry")
        written.add(flat)
        return flat

    pt_idx = np.empty((n_pt, 2, 3, 3), dtype=np.int64)
    for p, row in enumerate(model.pt_rows):
        for side, sign in ((0, 1.0), (1, -1.0)):
            body = pt_body[p, side]
            for i in range(3):
                flat = index(row + i, 6 * body + i)
                if flat < 0:
                    C_qi[row + i, i] += sign
                else:
                    J0[claim(flat)] += sign
                for k in range(3):
                    pt_idx[p, side, k, i] = claim(index(row + i, 6 * body + 3 + k))
    dot_idx = np.empty((len(model.dot_rows), 2, 3), dtype=np.int64)
    for d, row in enumerate(model.dot_rows):
        for side in range(2):
            for k in range(3):
                dot_idx[d, side, k] = claim(index(row, 6 * dot_body[d, side] + 3 + k))
    for row, coord in zip(model.ang_rows, model.ang_coord):
        J0[claim(index(row, int(coord)))] = 1.0
    axes = np.array([SEQUENCES[s] for s in model.sequences], dtype=np.int64)
    pattern = np.zeros(_B_SIZE, dtype=bool)
    pattern[[f for f in written if f < _B_SIZE]] = True
    row_end, u_struct, u_struct_count = _symbolic_elimination(pattern.reshape(N_CHAINS, BLOCK_ROWS, BLOCK_COLS))
    ground_rows = [[row_local[r] for r in rows if 0 in row_bodies[r]] for rows in chain_rows]
    if len({len(rows) for rows in ground_rows}) != 1:
        raise AssertionError(f"chains with {[len(r) for r in ground_rows]} rows on the ground")
    return dict(axes=axes, pt_body=pt_body, pt_row=model.pt_rows.astype(np.int64), pt_idx=pt_idx,
                dot_body=dot_body, dot_row=model.dot_rows.astype(np.int64), dot_idx=dot_idx,
                ang_row=model.ang_rows.astype(np.int64), ang_coord=model.ang_coord.astype(np.int64),
                J0=J0, C_qi=C_qi, chain_rows=np.array(chain_rows, dtype=np.int64), chain_cols=chain_cols,
                platform_cols=dep_position[platform_angles].astype(np.int64),
                dependent=DEPENDENT.astype(np.int64), ground_rows=np.array(ground_rows, dtype=np.int64),
                arms=np.array([arm_body(i) for i in range(N_CHAINS)], dtype=np.int64),
                row_end=row_end, u_struct=u_struct, u_struct_count=u_struct_count)


def _symbolic_elimination(pattern: np.ndarray):
    """Structural bounds of the chain eliminations, conservative for any choice of pivots.

    For column j of chain block b (pattern (3, 19, 21): the entries the assembly writes), the rows that can
    hold a non-zero in column j at step j are j..row_end[b, j] (those below are exactly zero whatever
    partial pivoting chose before), and the pivot row's non-zeros right of j lie in
    u_struct[b, j, :u_struct_count[b, j]]. Every row that may take part in step j (the candidates and row
    j, which a swap moves to a candidate's place) is given the union of their patterns: an upper bound of
    the fill-in. AssertionError if a column has no structural candidate (a structurally singular block).
    """
    row_end = np.empty((N_CHAINS, CHAIN_COLS), dtype=np.int64)
    u_struct = np.zeros((N_CHAINS, CHAIN_COLS, BLOCK_COLS), dtype=np.int64)
    u_struct_count = np.zeros((N_CHAINS, CHAIN_COLS), dtype=np.int64)
    for b in range(N_CHAINS):
        P = pattern[b].copy()
        for j in range(CHAIN_COLS):
            candidates = [r for r in range(j, BLOCK_ROWS) if P[r, j]]
            if not candidates:
                raise AssertionError(f"chain {b}: column {j} is structurally zero below row {j}")
            row_end[b, j] = max(candidates)
            group = sorted(set(candidates) | {j})
            union = P[group].any(axis=0)
            right = [c for c in range(j + 1, BLOCK_COLS) if union[c]]
            u_struct[b, j, : len(right)] = right
            u_struct_count[b, j] = len(right)
            P[np.ix_(group, range(j, BLOCK_COLS))] |= union[j:]
    return row_end, u_struct, u_struct_count


# ---------------------------------------------------------------------------------------------------
# Compiled kernels. Work arrays are allocated once per call and passed down; nothing allocates per sample.
# ---------------------------------------------------------------------------------------------------

@njit(cache=True)
def _elementary(axis, angle, E, D, F):
    """Rotation about base axis ``axis`` by ``angle``: E, dE/d angle (D) and d2E/d angle2 (F), each 3 x 3.

    With (i, j) the two other axes in cyclic order, E[i, i] = E[j, j] = cos, E[j, i] = sin, E[i, j] = -sin
    (the right-hand rule for x, y and z alike), E[axis, axis] = 1; D and F differentiate the entries.
    """
    c, s = math.cos(angle), math.sin(angle)
    for r in range(3):
        for k in range(3):
            E[r, k] = 0.0
            D[r, k] = 0.0
            F[r, k] = 0.0
    i, j = (axis + 1) % 3, (axis + 2) % 3
    E[axis, axis] = 1.0
    E[i, i] = c
    E[j, j] = c
    E[j, i] = s
    E[i, j] = -s
    D[i, i] = -s
    D[j, j] = -s
    D[j, i] = c
    D[i, j] = -c
    F[i, i] = -c
    F[j, j] = -c
    F[j, i] = -s
    F[i, j] = s


@njit(cache=True)
def _mm(X, Y, out):
    """out = X Y (3 x 3)."""
    for r in range(3):
        x0, x1, x2 = X[r, 0], X[r, 1], X[r, 2]
        for k in range(3):
            out[r, k] = x0 * Y[0, k] + x1 * Y[1, k] + x2 * Y[2, k]


@njit(cache=True)
def _mm_add(X, Y, w, out):
    """out += w X Y (3 x 3)."""
    for r in range(3):
        x0, x1, x2 = X[r, 0], X[r, 1], X[r, 2]
        for k in range(3):
            out[r, k] += w * (x0 * Y[0, k] + x1 * Y[1, k] + x2 * Y[2, k])


@njit(cache=True)
def _times_rotation(X, axis, c, s, out):
    """out = X E (3 x 3) for E the rotation about base axis ``axis`` with cos c, sin s: E turns only the
    columns i, j (the other two axes, cyclic), so the product is 12 multiplications (E as in _elementary)."""
    i, j = (axis + 1) % 3, (axis + 2) % 3
    for r in range(3):
        xi, xj = X[r, i], X[r, j]
        out[r, axis] = X[r, axis]
        out[r, i] = c * xi + s * xj
        out[r, j] = c * xj - s * xi


@njit(cache=True)
def _times_rotation_derivative(X, axis, c, s, out):
    """out = X dE/d angle (3 x 3): columns i, j as in _times_rotation differentiated, column ``axis`` 0."""
    i, j = (axis + 1) % 3, (axis + 2) % 3
    for r in range(3):
        xi, xj = X[r, i], X[r, j]
        out[r, axis] = 0.0
        out[r, i] = c * xj - s * xi
        out[r, j] = -c * xi - s * xj


@njit(cache=True)
def _rotations(q, axes, derivatives, A, dA, frames, E, D, F, T, T2):
    """A (11, 3, 3) of every body at q (66,) and, if ``derivatives``, dA / d angle_k (11, 3 k, 3, 3) and
    the base-frame axes of the second and third rotation, E_1 e_(axis 2) and E_1 E_2 e_(axis 3)
    (frames, 11 x 2 x 3: the directions of the angular velocity's terms, for gamma).

    A = E_1 E_2 E_3 as E_1 followed by two column rotations; dA/da = E_1' E_2 E_3, dA/db = E_1 E_2' E_3,
    dA/dc = E_1 E_2 E_3' the same way. E, D, F: (3, 3, 3) work; T, T2: (3, 3) work.
    """
    for b in range(axes.shape[0]):
        a1, a2, a3 = axes[b, 0], axes[b, 1], axes[b, 2]
        x1, x2, x3 = q[6 * b + 3], q[6 * b + 4], q[6 * b + 5]
        c2, s2, c3, s3 = math.cos(x2), math.sin(x2), math.cos(x3), math.sin(x3)
        _elementary(a1, x1, E[0], D[0], F[0])
        _times_rotation(E[0], a2, c2, s2, T)            # E_1 E_2
        _times_rotation(T, a3, c3, s3, A[b])
        if derivatives:
            for i in range(3):
                frames[b, 0, i] = E[0, i, a2]
                frames[b, 1, i] = T[i, a3]
            _times_rotation_derivative(T, a3, c3, s3, dA[b, 2])
            _times_rotation(D[0], a2, c2, s2, T2)
            _times_rotation(T2, a3, c3, s3, dA[b, 0])
            _times_rotation_derivative(E[0], a2, c2, s2, T2)
            _times_rotation(T2, a3, c3, s3, dA[b, 1])


@njit(cache=True)
def _rotation_rates(q, qdot, axes, b, A, Ad, Add, E, D, F, Q, Qd, Qdd, Ed, Edd):
    """A, dA/dt and d2A/dt2 at zero angular accelerations (3 x 3 each) of body b (Leibniz, module doc)."""
    for slot in range(3):
        rate = qdot[6 * b + 3 + slot]
        _elementary(axes[b, slot], q[6 * b + 3 + slot], E[slot], D[slot], F[slot])
        for r in range(3):
            for k in range(3):
                Ed[slot, r, k] = D[slot, r, k] * rate
                Edd[slot, r, k] = F[slot, r, k] * rate * rate
    _mm(E[0], E[1], Q)
    _mm(Ed[0], E[1], Qd)
    _mm_add(E[0], Ed[1], 1.0, Qd)
    _mm(Edd[0], E[1], Qdd)
    _mm_add(Ed[0], Ed[1], 2.0, Qdd)
    _mm_add(E[0], Edd[1], 1.0, Qdd)
    _mm(Q, E[2], A)
    _mm(Qd, E[2], Ad)
    _mm_add(Q, Ed[2], 1.0, Ad)
    _mm(Qdd, E[2], Add)
    _mm_add(Qd, Ed[2], 2.0, Add)
    _mm_add(Q, Edd[2], 1.0, Add)


@njit(cache=True)
def _constraint_values(q, A, geo, C):
    """C (63,) at q from the rotation matrices A (11, 3, 3); returns max |C_i|."""
    (axes, pt_body, pt_u, pt_row, pt_idx, dot_body, dot_h, dot_row, dot_idx, ang_row, ang_coord,
     ang_value, J0, C_qi, chain_rows, chain_cols, platform_cols, dependent, ground_rows, row_end, u_struct,
     u_struct_count) = geo
    for r in range(N_GROUND):
        C[r] = q[r]                                   # C_f: q_0 = 0
    for p in range(pt_row.shape[0]):
        m, n, row = pt_body[p, 0], pt_body[p, 1], pt_row[p]
        for i in range(3):
            s = q[6 * m + i] - q[6 * n + i]
            for c in range(3):
                s += A[m, i, c] * pt_u[p, 0, c] + A[n, i, c] * pt_u[p, 1, c]
            C[row + i] = s
    for d in range(dot_row.shape[0]):
        m, n = dot_body[d, 0], dot_body[d, 1]
        s = 0.0
        for i in range(3):
            hm = A[m, i, 0] * dot_h[d, 0, 0] + A[m, i, 1] * dot_h[d, 0, 1] + A[m, i, 2] * dot_h[d, 0, 2]
            hn = A[n, i, 0] * dot_h[d, 1, 0] + A[n, i, 1] * dot_h[d, 1, 1] + A[n, i, 2] * dot_h[d, 1, 2]
            s += hm * hn
        C[dot_row[d]] = s
    for a in range(ang_row.shape[0]):
        C[ang_row[a]] = q[ang_coord[a]] - ang_value[a]
    worst = 0.0
    for r in range(C.shape[0]):
        v = abs(C[r])
        if v > worst or v != v:                       # NaN propagates as the worst
            worst = v
    return worst


@njit(cache=True)
def _jacobian_entries(A, dA, geo, J, hm, hn):
    """The flat block storage J of C_qd at the rotations A, dA (constant entries from J0)."""
    (axes, pt_body, pt_u, pt_row, pt_idx, dot_body, dot_h, dot_row, dot_idx, ang_row, ang_coord,
     ang_value, J0, C_qi, chain_rows, chain_cols, platform_cols, dependent, ground_rows, row_end, u_struct,
     u_struct_count) = geo
    J[:] = J0
    for p in range(pt_row.shape[0]):
        for side in range(2):
            b = pt_body[p, side]
            u0, u1, u2 = pt_u[p, side, 0], pt_u[p, side, 1], pt_u[p, side, 2]
            for k in range(3):
                for i in range(3):
                    J[pt_idx[p, side, k, i]] = dA[b, k, i, 0] * u0 + dA[b, k, i, 1] * u1 + dA[b, k, i, 2] * u2
    for d in range(dot_row.shape[0]):
        m, n = dot_body[d, 0], dot_body[d, 1]
        for i in range(3):
            hm[i] = A[m, i, 0] * dot_h[d, 0, 0] + A[m, i, 1] * dot_h[d, 0, 1] + A[m, i, 2] * dot_h[d, 0, 2]
            hn[i] = A[n, i, 0] * dot_h[d, 1, 0] + A[n, i, 1] * dot_h[d, 1, 1] + A[n, i, 2] * dot_h[d, 1, 2]
        for k in range(3):
            s_m, s_n = 0.0, 0.0
            for i in range(3):
                s_m += (dA[m, k, i, 0] * dot_h[d, 0, 0] + dA[m, k, i, 1] * dot_h[d, 0, 1]
                        + dA[m, k, i, 2] * dot_h[d, 0, 2]) * hn[i]
                s_n += (dA[n, k, i, 0] * dot_h[d, 1, 0] + dA[n, k, i, 1] * dot_h[d, 1, 1]
                        + dA[n, k, i, 2] * dot_h[d, 1, 2]) * hm[i]
            J[dot_idx[d, 0, k]] = s_m
            J[dot_idx[d, 1, k]] = s_n


@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def _body_rates(qdot, axes, frames, omega, alpha0, w1, w2, w3, t):
    """Base-frame angular velocity omega (11, 3) of every body, and its rate at zero angle accelerations
    alpha0 (11, 3) (module doc): omega = w1 + w2 + w3 with w1 = a' e_1, w2 = b' E_1 e_2, w3 = c' E_1 E_2 e_3,
    alpha0 = w1 x w2 + (w1 + w2) x w3 (E_1 e_2 turns with w1, E_1 E_2 e_3 with w1 + w2)."""
    for b in range(axes.shape[0]):
        for i in range(3):
            w1[i] = 0.0
            w2[i] = qdot[6 * b + 4] * frames[b, 0, i]
            w3[i] = qdot[6 * b + 5] * frames[b, 1, i]
        w1[axes[b, 0]] = qdot[6 * b + 3]
        _cross(w1, w2, alpha0[b])
        for i in range(3):
            omega[b, i] = w1[i] + w2[i] + w3[i]
            w1[i] += w2[i]
        _cross(w1, w3, t)
        for i in range(3):
            alpha0[b, i] += t[i]


@njit(cache=True)
def _vector_rates(A, omega, alpha0, b, u, r, rd, rdd, t):
    """r = A_b u, its rate rd = omega x r and its second rate at zero angle accelerations
    rdd = alpha0 x r + omega x (omega x r), for a body-fixed vector u (3,)."""
    for i in range(3):
        r[i] = A[b, i, 0] * u[0] + A[b, i, 1] * u[1] + A[b, i, 2] * u[2]
    _cross(omega[b], r, rd)
    _cross(alpha0[b], r, rdd)
    _cross(omega[b], rd, t)
    for i in range(3):
        rdd[i] += t[i]


@njit(cache=True)
def _gamma(qdot, geo, A, frames, gamma, omega, alpha0, vec):
    """gamma = -(C_q qdot)_q qdot (63,) (m/s^2 for point rows, 1/s^2 for dot rows), from the rotations
    A and frames at q (``_rotations`` with derivatives) and the rates qdot. vec: (10, 3) work."""
    (axes, pt_body, pt_u, pt_row, pt_idx, dot_body, dot_h, dot_row, dot_idx, ang_row, ang_coord,
     ang_value, J0, C_qi, chain_rows, chain_cols, platform_cols, dependent, ground_rows, row_end, u_struct,
     u_struct_count) = geo
    _body_rates(qdot, axes, frames, omega, alpha0, vec[0], vec[1], vec[2], vec[3])
    rm, rmd, rmdd, rn, rnd, rndd, t = vec[0], vec[1], vec[2], vec[4], vec[5], vec[6], vec[3]
    gamma[:] = 0.0                                    # C_f and the FLARM rows are linear in q
    for p in range(pt_row.shape[0]):
        row = pt_row[p]
        _vector_rates(A, omega, alpha0, pt_body[p, 0], pt_u[p, 0], rm, rmd, rmdd, t)
        _vector_rates(A, omega, alpha0, pt_body[p, 1], pt_u[p, 1], rn, rnd, rndd, t)
        for i in range(3):
            gamma[row + i] = -(rmdd[i] + rndd[i])
    for d in range(dot_row.shape[0]):
        _vector_rates(A, omega, alpha0, dot_body[d, 0], dot_h[d, 0], rm, rmd, rmdd, t)
        _vector_rates(A, omega, alpha0, dot_body[d, 1], dot_h[d, 1], rn, rnd, rndd, t)
        s = 0.0
        for i in range(3):
            s += rmdd[i] * rn[i] + 2.0 * rmd[i] * rnd[i] + rm[i] * rndd[i]
        gamma[dot_row[d]] = -s


@njit(cache=True)
def _pair_rates(x, y, axes, frames, ox, oy, axy, w):
    """Per body, the angular 'velocities' of the angle increments x and y (66,), ox = omega(x) and
    oy = omega(y) (11, 3), and the symmetric bilinear part of alpha0, axy = 1/2 [w1(x) x w2(y) +
    w1(y) x w2(x) + (w1(x) + w2(x)) x w3(y) + (w1(y) + w2(y)) x w3(x)] (the polarization of alpha0, so that
    axy = alpha0 for x = y). w: (8, 3) work."""
    w1x, w2x, w3x, w1y, w2y, w3y, t, u = w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]
    for b in range(axes.shape[0]):
        for i in range(3):
            w1x[i], w1y[i] = 0.0, 0.0
            w2x[i] = x[6 * b + 4] * frames[b, 0, i]
            w3x[i] = x[6 * b + 5] * frames[b, 1, i]
            w2y[i] = y[6 * b + 4] * frames[b, 0, i]
            w3y[i] = y[6 * b + 5] * frames[b, 1, i]
        w1x[axes[b, 0]] = x[6 * b + 3]
        w1y[axes[b, 0]] = y[6 * b + 3]
        _cross(w1x, w2y, t)
        _cross(w1y, w2x, u)
        for i in range(3):
            ox[b, i] = w1x[i] + w2x[i] + w3x[i]
            oy[b, i] = w1y[i] + w2y[i] + w3y[i]
            axy[b, i] = t[i] + u[i]
            w1x[i] += w2x[i]
            w1y[i] += w2y[i]
        _cross(w1x, w3y, t)
        _cross(w1y, w3x, u)
        for i in range(3):
            axy[b, i] = 0.5 * (axy[b, i] + t[i] + u[i])


@njit(cache=True)
def _attachment_vectors(A, geo, rp, rd):
    """r = A_b u of every point attachment (rp, n_pt x 2 x 3) and dot-product direction (rd, n_dot x 2 x 3)."""
    pt_body, pt_u, dot_body, dot_h = geo[1], geo[2], geo[5], geo[6]
    for p in range(pt_body.shape[0]):
        for side in range(2):
            b = pt_body[p, side]
            for i in range(3):
                rp[p, side, i] = A[b, i, 0] * pt_u[p, side, 0] + A[b, i, 1] * pt_u[p, side, 1] \
                    + A[b, i, 2] * pt_u[p, side, 2]
    for d in range(dot_body.shape[0]):
        for side in range(2):
            b = dot_body[d, side]
            for i in range(3):
                rd[d, side, i] = A[b, i, 0] * dot_h[d, side, 0] + A[b, i, 1] * dot_h[d, side, 1] \
                    + A[b, i, 2] * dot_h[d, side, 2]


@njit(cache=True)
def _pair_second(ox, oy, axy, oxy, b, r, rxy):
    """rxy = axy x r + 1/2 [omega(x) x (omega(y) x r) + omega(y) x (omega(x) x r)] of the vector r of body b,
    with a x (b x r) + b x (a x r) = b (a . r) + a (b . r) - 2 (a . b) r."""
    xr = ox[b, 0] * r[0] + ox[b, 1] * r[1] + ox[b, 2] * r[2]
    yr = oy[b, 0] * r[0] + oy[b, 1] * r[1] + oy[b, 2] * r[2]
    a0, a1, a2 = axy[b, 0], axy[b, 1], axy[b, 2]
    rxy[0] = a1 * r[2] - a2 * r[1] + 0.5 * (oy[b, 0] * xr + ox[b, 0] * yr) - oxy[b] * r[0]
    rxy[1] = a2 * r[0] - a0 * r[2] + 0.5 * (oy[b, 1] * xr + ox[b, 1] * yr) - oxy[b] * r[1]
    rxy[2] = a0 * r[1] - a1 * r[0] + 0.5 * (oy[b, 2] * xr + ox[b, 2] * yr) - oxy[b] * r[2]


@njit(cache=True)
def _second_variation(x, y, geo, frames, rp, rd, out, ox, oy, axy, oxy, vec):
    """B(x, y) = (C_q x)_q y (63,), the symmetric bilinear second variation of C at the q of frames and
    of the attachment vectors rp, rd (``_rotations`` with derivatives, ``_attachment_vectors``), for
    increments or rates x, y (66,): point rows the sum of the two attachments' r_xy, dot rows
    r_m,xy . r_n + r_m,x . r_n,y + r_m,y . r_n,x + r_m . r_n,xy (r_x = omega(x) x r), the linear rows 0.
    B(qdot, qdot) = -gamma. oxy (11,): work; vec: (12, 3) work."""
    axes, pt_body, pt_row, dot_body, dot_row = geo[0], geo[1], geo[3], geo[5], geo[7]
    _pair_rates(x, y, axes, frames, ox, oy, axy, vec[:8])
    for b in range(axes.shape[0]):
        oxy[b] = ox[b, 0] * oy[b, 0] + ox[b, 1] * oy[b, 1] + ox[b, 2] * oy[b, 2]
    rm, rn, rmx, rmy = vec[8], vec[9], vec[10], vec[11]
    out[:] = 0.0
    for p in range(pt_row.shape[0]):
        row = pt_row[p]
        _pair_second(ox, oy, axy, oxy, pt_body[p, 0], rp[p, 0], rm)
        _pair_second(ox, oy, axy, oxy, pt_body[p, 1], rp[p, 1], rn)
        for i in range(3):
            out[row + i] = rm[i] + rn[i]
    for d in range(dot_row.shape[0]):
        m, n = dot_body[d, 0], dot_body[d, 1]
        hm, hn = rd[d, 0], rd[d, 1]
        _pair_second(ox, oy, axy, oxy, m, hm, rm)
        _pair_second(ox, oy, axy, oxy, n, hn, rn)
        s = 0.0
        for i in range(3):
            s += rm[i] * hn[i] + hm[i] * rn[i]
        _cross(ox[m], hm, rmx)                        # r_m,x . r_n,y + r_m,y . r_n,x
        _cross(oy[n], hn, rmy)
        for i in range(3):
            s += rmx[i] * rmy[i]
        _cross(oy[m], hm, rmx)
        _cross(ox[n], hn, rmy)
        for i in range(3):
            s += rmx[i] * rmy[i]
        out[dot_row[d]] = s


@njit(cache=True)
def _arm_outputs(geo_arm, A, frames, omega, alpha0, qddot, axes, out, vec):
    """theta, omega, alpha of the three arms (out: 3 quantities x 3 chains) from the body rates: d = A u,
    d' = omega x d, d'' = alpha x d + omega x (omega x d) with alpha = alpha0 + sum_k angle_ddot_k e_k
    (base-frame rotation axes); theta = atan2(-d_z, d . e_r), omega = e_t . (d x d'), alpha = e_t . (d x d'')
    (d' x d' = 0)."""
    arms, u_dir, e_r, e_t = geo_arm
    d, dd, ddd, al, t, c = vec[0], vec[1], vec[2], vec[3], vec[4], vec[5]
    for a in range(arms.shape[0]):
        b = arms[a]
        for i in range(3):
            al[i] = alpha0[b, i] + qddot[6 * b + 4] * frames[b, 0, i] + qddot[6 * b + 5] * frames[b, 1, i]
        al[axes[b, 0]] += qddot[6 * b + 3]
        for i in range(3):
            d[i] = A[b, i, 0] * u_dir[a, 0] + A[b, i, 1] * u_dir[a, 1] + A[b, i, 2] * u_dir[a, 2]
        _cross(omega[b], d, dd)
        _cross(al, d, ddd)
        _cross(omega[b], dd, t)
        for i in range(3):
            ddd[i] += t[i]
        out[0, a] = math.atan2(-d[2], d[0] * e_r[a, 0] + d[1] * e_r[a, 1] + d[2] * e_r[a, 2])
        _cross(d, dd, c)
        out[1, a] = c[0] * e_t[a, 0] + c[1] * e_t[a, 1] + c[2] * e_t[a, 2]
        _cross(d, ddd, c)
        out[2, a] = c[0] * e_t[a, 0] + c[1] * e_t[a, 1] + c[2] * e_t[a, 2]


@njit(cache=True)
def _factorize(fac, geo):
    """Block LU of C_qd in place in the factor storage ``fac`` (module doc); returns (||C_qd||_1, ok), ok
    False on an exactly zero pivot (then C_qd is singular).

    The chain's columns are ordered forearm 1, forearm 2, arm: a forearm's coordinates appear only in its
    own 7 rows (upper and lower spherical joint, FLARM), so partial pivoting on its columns stays within
    them and leaves one row on the arm and platform columns; the arm's columns then meet the 5 revolute
    rows and the two left-over rows. The elimination is nested by itself. Only non-zeros are touched: the
    rows below a pivot with a non-zero entry (recorded as L's pattern, l_rows[b, j, :l_count[b, j]]) are
    updated on the pivot row's non-zero columns (U's pattern, u_cols[b, j, :u_count[b, j]]); skipping
    exact zeros changes no number. The solves use the same patterns and the pivots' reciprocals.
    """
    J, M, G, perm, S, perm_S, l_rows, l_count, W, r3, u_cols, u_count, inv_diag = fac
    row_end, u_struct, u_struct_count = geo[19], geo[20], geo[21]
    # ||C_qd||_1: the largest column sum; ground columns carry C_f's 1 and the G blocks, platform angle
    # columns the E blocks of all three chains
    anorm = 0.0
    for c in range(N_GROUND):
        s = 1.0
        for b in range(N_CHAINS):
            for r in range(BLOCK_ROWS):
                s += abs(G[b, r, c])
        anorm = max(anorm, s)
    for k in range(N_PLATFORM_ANGLES):
        s = 0.0
        for b in range(N_CHAINS):
            for r in range(BLOCK_ROWS):
                s += abs(M[b, r, CHAIN_COLS + k])
        anorm = max(anorm, s)
    for b in range(N_CHAINS):
        for c in range(CHAIN_COLS):
            s = 0.0
            for r in range(BLOCK_ROWS):
                s += abs(M[b, r, c])
            anorm = max(anorm, s)
    # Gaussian elimination with partial pivoting of the 18 chain columns, within the chain's 19 rows
    for b in range(N_CHAINS):
        for j in range(CHAIN_COLS):
            last = row_end[b, j]                      # rows below are structurally zero in column j
            p, big = j, abs(M[b, j, j])
            for r in range(j + 1, last + 1):
                v = abs(M[b, r, j])
                if v > big:
                    p, big = r, v
            perm[b, j] = p
            if big == 0.0:
                return anorm, False
            if p != j:
                # column j and the structurally non-zero columns right of it: the multipliers of earlier
                # steps stay at the rows they were computed for (recorded in l_rows), so the solves apply
                # swap j and step j in turn
                M[b, j, j], M[b, p, j] = M[b, p, j], M[b, j, j]
                for i in range(u_struct_count[b, j]):
                    c = u_struct[b, j, i]
                    M[b, j, c], M[b, p, c] = M[b, p, c], M[b, j, c]
            n_u = 0
            for i in range(u_struct_count[b, j]):
                c = u_struct[b, j, i]
                if M[b, j, c] != 0.0:
                    u_cols[b, j, n_u] = c
                    n_u += 1
            u_count[b, j] = n_u
            inv = 1.0 / M[b, j, j]
            inv_diag[b, j] = inv
            n_l = 0
            for r in range(j + 1, last + 1):
                if M[b, r, j] != 0.0:
                    l = M[b, r, j] * inv
                    M[b, r, j] = l
                    l_rows[b, j, n_l] = r
                    n_l += 1
                    for i in range(n_u):
                        c = u_cols[b, j, i]
                        M[b, r, c] -= l * M[b, j, c]
            l_count[b, j] = n_l
        for k in range(N_PLATFORM_ANGLES):
            S[b, k] = M[b, CHAIN_COLS, CHAIN_COLS + k]
    # the 3 x 3 system of the platform angles, partial pivoting
    for j in range(N_PLATFORM_ANGLES):
        p, big = j, abs(S[j, j])
        for r in range(j + 1, N_PLATFORM_ANGLES):
            if abs(S[r, j]) > big:
                p, big = r, abs(S[r, j])
        perm_S[j] = p
        if big == 0.0:
            return anorm, False
        if p != j:
            for c in range(N_PLATFORM_ANGLES):
                S[j, c], S[p, c] = S[p, c], S[j, c]
        for r in range(j + 1, N_PLATFORM_ANGLES):
            S[r, j] /= S[j, j]
            for c in range(j + 1, N_PLATFORM_ANGLES):
                S[r, c] -= S[r, j] * S[j, c]
    return anorm, True


@njit(cache=True)
def _solve(fac, geo, b, x):
    """x = C_qd^-1 b: b (63,) in row order, x (63,) in dependent-coordinate order."""
    J, M, G, perm, S, perm_S, l_rows, l_count, W, r3, u_cols, u_count, inv_diag = fac
    chain_rows, chain_cols, platform_cols, ground_rows = geo[14], geo[15], geo[16], geo[18]
    for c in range(N_GROUND):
        x[c] = b[c]                                   # C_f: the ground's unknowns directly
    for blk in range(N_CHAINS):
        for r in range(BLOCK_ROWS):
            W[blk, r] = b[chain_rows[blk, r]]
        for i in range(ground_rows.shape[1]):        # only the revolute rows touch the ground
            r = ground_rows[blk, i]
            s = W[blk, r]
            for c in range(N_GROUND):
                s -= G[blk, r, c] * x[c]
            W[blk, r] = s
        for j in range(CHAIN_COLS):                  # L^-1 P: swap j, then step j
            p = perm[blk, j]
            if p != j:
                W[blk, j], W[blk, p] = W[blk, p], W[blk, j]
            wj = W[blk, j]
            if wj != 0.0:
                for i in range(l_count[blk, j]):
                    r = l_rows[blk, j, i]
                    W[blk, r] -= M[blk, r, j] * wj
        r3[blk] = W[blk, CHAIN_COLS]
    for j in range(N_PLATFORM_ANGLES):
        p = perm_S[j]
        if p != j:
            r3[j], r3[p] = r3[p], r3[j]
    for j in range(N_PLATFORM_ANGLES):
        for r in range(j + 1, N_PLATFORM_ANGLES):
            r3[r] -= S[r, j] * r3[j]
    for j in range(N_PLATFORM_ANGLES - 1, -1, -1):
        s = r3[j]
        for c in range(j + 1, N_PLATFORM_ANGLES):
            s -= S[j, c] * r3[c]
        r3[j] = s / S[j, j]
    for k in range(N_PLATFORM_ANGLES):
        x[platform_cols[k]] = r3[k]
    for blk in range(N_CHAINS):                      # U x = y - F x_platform, on U's non-zeros
        for k in range(N_PLATFORM_ANGLES):
            W[blk, CHAIN_COLS + k] = r3[k]
        for j in range(CHAIN_COLS - 1, -1, -1):
            s = W[blk, j]
            for i in range(u_count[blk, j]):
                c = u_cols[blk, j, i]
                s -= M[blk, j, c] * W[blk, c]
            W[blk, j] = s * inv_diag[blk, j]
            x[chain_cols[blk, j]] = W[blk, j]


@njit(cache=True)
def _solve_transposed(fac, geo, b, y):
    """y = C_qd^-T b: b (63,) in dependent-coordinate order, y (63,) in row order.

    With P_i [B_i E_i] = L_i [[U_i, F_i], [0, s_i^T]] and z_i = L_i^T P_i y_i: U_i^T z_i[:18] = b_i, then
    S^T z[18] = b_platform - sum_i F_i^T z_i[:18], y_i = P_i^T L_i^-T z_i, and the ground rows
    y_f = b_ground - sum_i G_i^T y_i. U^T and F^T are applied by rows of [U F] (their non-zeros).
    """
    J, M, G, perm, S, perm_S, l_rows, l_count, W, r3, u_cols, u_count, inv_diag = fac
    chain_rows, chain_cols, platform_cols, ground_rows = geo[14], geo[15], geo[16], geo[18]
    for k in range(N_PLATFORM_ANGLES):
        r3[k] = b[platform_cols[k]]
    for blk in range(N_CHAINS):
        for j in range(CHAIN_COLS):
            W[blk, j] = b[chain_cols[blk, j]]
        for k in range(N_PLATFORM_ANGLES):
            W[blk, CHAIN_COLS + k] = 0.0
        for j in range(CHAIN_COLS):                  # z_j, then its column of U^T (row j of [U F]) out
            zj = W[blk, j] * inv_diag[blk, j]
            W[blk, j] = zj
            if zj != 0.0:
                for i in range(u_count[blk, j]):
                    c = u_cols[blk, j, i]
                    W[blk, c] -= M[blk, j, c] * zj
        for k in range(N_PLATFORM_ANGLES):
            r3[k] += W[blk, CHAIN_COLS + k]               # - F^T z
    # S^T v = t with Pi S = L U: U^T a = t, L^T c = a, v = Pi^T c
    for j in range(N_PLATFORM_ANGLES):
        s = r3[j]
        for r in range(j):
            s -= S[r, j] * r3[r]
        r3[j] = s / S[j, j]
    for j in range(N_PLATFORM_ANGLES - 1, -1, -1):
        s = r3[j]
        for r in range(j + 1, N_PLATFORM_ANGLES):
            s -= S[r, j] * r3[r]
        r3[j] = s
    for j in range(N_PLATFORM_ANGLES - 1, -1, -1):
        p = perm_S[j]
        if p != j:
            r3[j], r3[p] = r3[p], r3[j]
    for blk in range(N_CHAINS):
        W[blk, CHAIN_COLS] = r3[blk]
        for j in range(CHAIN_COLS - 1, -1, -1):      # (L^-1 P)^T: step j transposed, then swap j
            s = W[blk, j]
            for i in range(l_count[blk, j]):
                r = l_rows[blk, j, i]
                s -= M[blk, r, j] * W[blk, r]
            W[blk, j] = s
            p = perm[blk, j]
            if p != j:
                W[blk, j], W[blk, p] = W[blk, p], W[blk, j]
        for r in range(BLOCK_ROWS):
            y[chain_rows[blk, r]] = W[blk, r]
    for c in range(N_GROUND):
        y[c] = b[c]
    for blk in range(N_CHAINS):
        for i in range(ground_rows.shape[1]):
            r = ground_rows[blk, i]
            for c in range(N_GROUND):
                y[c] -= G[blk, r, c] * W[blk, r]


@njit(cache=True)
def _sign(value):
    return 1 if value >= 0.0 else -1


@njit(cache=True)
def _first_max_abs(v):
    j = 0
    for i in range(1, v.shape[0]):
        if abs(v[i]) > abs(v[j]):
            j = i
    return j


@njit(cache=True)
def _inverse_norm_estimate(fac, geo, x, v, isgn):
    """Higham's (1988) Algorithm 4.1 estimate of ||C_qd^-1||_1 (a lower bound, usually exact) from the
    block factors: Hager's iteration on sign vectors with at most ESTIMATOR_ITERATIONS steps, then the
    alternating-sign test vector x_i = (-1)^i (1 + i / (n - 1)), whose 2 ||C_qd^-1 x||_1 / (3 n) is kept if
    larger. x, v (n,) and isgn (n,) are work arrays."""
    n = x.shape[0]
    for i in range(n):
        x[i] = 1.0 / n
    _solve(fac, geo, x, v)
    est = 0.0
    for i in range(n):
        est += abs(v[i])
        isgn[i] = _sign(v[i])
        x[i] = isgn[i]
    _solve_transposed(fac, geo, x, v)
    j = _first_max_abs(v)
    iteration = 2
    while True:
        for i in range(n):
            x[i] = 0.0
        x[j] = 1.0
        _solve(fac, geo, x, v)
        est_old = est
        est = 0.0
        repeated = True
        for i in range(n):
            est += abs(v[i])
            if _sign(v[i]) != isgn[i]:
                repeated = False
        # a repeated sign vector: converged; no increase: cycling (est keeps the new, smaller value, as
        # Higham's algorithm and dlacn2 do: it is a lower bound all the same, witnessed by v)
        if repeated or est <= est_old:
            break
        for i in range(n):
            isgn[i] = _sign(v[i])
            x[i] = isgn[i]
        _solve_transposed(fac, geo, x, v)
        j_last = j
        j = _first_max_abs(v)
        if v[j_last] == abs(v[j]) or iteration >= ESTIMATOR_ITERATIONS:
            break
        iteration += 1
    sign = 1.0
    for i in range(n):
        x[i] = sign * (1.0 + i / (n - 1.0))
        sign = -sign
    _solve(fac, geo, x, v)
    total = 0.0
    for i in range(n):
        total += abs(v[i])
    return max(est, 2.0 * total / (3.0 * n))


@njit(cache=True)
def _work():
    """Work arrays of one computation (allocated once per call of a kernel): rotations, vectors, and the
    factor storage ``fac`` = (J, M, G, perm, S, perm_S, l_rows, l_count, W, r3, u_cols, u_count, inv_diag)."""
    n = N_CONSTRAINTS
    J = np.empty(_B_SIZE + _G_SIZE)
    # the chain blocks and the ground blocks as 3-d views of J, made once (views made per call cost
    # reference counting in the solves)
    fac = (J, J[:_B_SIZE].reshape((N_CHAINS, BLOCK_ROWS, BLOCK_COLS)),
           J[_B_SIZE:].reshape((N_CHAINS, BLOCK_ROWS, N_GROUND)), np.empty((N_CHAINS, CHAIN_COLS), dtype=np.int64),
           np.empty((N_PLATFORM_ANGLES, N_PLATFORM_ANGLES)), np.empty(N_PLATFORM_ANGLES, dtype=np.int64),
           np.empty((N_CHAINS, CHAIN_COLS, BLOCK_ROWS), dtype=np.int64),
           np.zeros((N_CHAINS, CHAIN_COLS), dtype=np.int64),
           np.empty((N_CHAINS, BLOCK_COLS)), np.empty(N_PLATFORM_ANGLES),
           np.empty((N_CHAINS, CHAIN_COLS, BLOCK_COLS), dtype=np.int64),
           np.zeros((N_CHAINS, CHAIN_COLS), dtype=np.int64), np.empty((N_CHAINS, CHAIN_COLS)))
    return (np.empty((N_BODIES, 3, 3)), np.empty((N_BODIES, 3, 3, 3)),            # A, dA
            np.empty((3, 3, 3)), np.empty((3, 3, 3)), np.empty((3, 3, 3)),         # E, D, F per slot
            np.empty((3, 3)), np.empty((3, 3)),                                    # T, T2
            np.empty(n), np.empty(n), np.empty(n), np.empty(n),                    # C, step, x, v
            np.empty(n, dtype=np.int64),                                           # isgn
            np.empty(3), np.empty(3),                                              # hm, hn
            np.empty((N_BODIES, 2, 3)), np.empty((N_BODIES, 3)), np.empty((N_BODIES, 3)),  # frames, omega, alpha0
            np.empty((10, 3)),                                                     # vec
            fac)


@njit(cache=True)
def _evaluate_and_factorize(q, geo, ws, max_cond):
    """C, C_qd at q, C_qd factorized and its condition estimated: returns (max |C|, cond, accepted)."""
    A, dA, E, D, F, T, T2, C, step, x, v, isgn, hm, hn, frames, omega, alpha0, vec, fac = ws
    _rotations(q, geo[0], True, A, dA, frames, E, D, F, T, T2)
    r = _constraint_values(q, A, geo, C)
    _jacobian_entries(A, dA, geo, fac[0], hm, hn)
    anorm, ok = _factorize(fac, geo)
    if not ok:
        return r, math.inf, False                    # an exactly zero pivot: singular
    cond = anorm * _inverse_norm_estimate(fac, geo, x, v, isgn)
    return r, cond, cond <= max_cond                  # NaN is refused too


NEWTON_CONVERGED, NEWTON_FAILED, NEWTON_SINGULAR = 0, 1, 2


@njit(cache=True)
def _newton(q, geo, ws, opts, counts, cond_box):
    """``solver._newton`` under lu, on the block factors in ``ws`` (renewed in place): updates q's
    dependent coordinates; returns NEWTON_CONVERGED, NEWTON_FAILED or NEWTON_SINGULAR (a renewal refused,
    its estimate in cond_box[0])."""
    A, dA, E, D, F, T, T2, C, step, x, v, isgn, hm, hn, frames, omega, alpha0, vec, fac = ws
    dependent = geo[17]
    tol, tol_estimate, tol_step = opts[0], opts[1], opts[2]
    max_iterations, frozen_limit = int(opts[3]), int(opts[4])
    min_contraction, max_cond = opts[5], opts[6]
    s_prev, frozen = math.inf, 0
    for it in range(max_iterations + 1):
        _rotations(q, geo[0], False, A, dA, frames, E, D, F, T, T2)
        if _constraint_values(q, A, geo, C) <= tol:
            return NEWTON_CONVERGED
        if it == max_iterations:
            return NEWTON_FAILED
        _solve(fac, geo, C, step)
        s = _max_abs(step)
        if frozen >= frozen_limit or (frozen > 0 and s > min_contraction * s_prev):
            # the frozen factorization contracts too slowly: renew it at the current q (C is unchanged)
            _, cond, ok = _evaluate_and_factorize(q, geo, ws, max_cond)
            counts[1] += 1
            if not ok:
                cond_box[0] = cond
                return NEWTON_SINGULAR
            frozen = 0
            _solve(fac, geo, C, step)
            s = _max_abs(step)
        for i in range(dependent.shape[0]):
            q[dependent[i]] -= step[i]
        counts[0] += 1
        frozen += 1
        if s <= tol_step and frozen == 1:
            return NEWTON_CONVERGED
        if s_prev < math.inf:                         # a contraction estimate needs two steps
            rho = s / s_prev
            if rho < 0.5 and rho / (1.0 - rho) * s <= tol_estimate:
                return NEWTON_CONVERGED
        s_prev = s
    return NEWTON_FAILED


@njit(cache=True)
def _max_abs(x):
    worst = 0.0
    for i in range(x.shape[0]):
        v = abs(x[i])
        if v > worst or v != v:
            worst = v
    return worst


@njit(cache=True)
def _trajectory(geo, geo_arm, q0, t, P, V, Acc, opts, q_out, qdot_out, qddot_out, arm_out, errors_out,
                residual, cond_out, iterations, factorizations):
    """The per-sample loop of ``solver.solve_trajectory`` (lu, newton) with the acceleration solve.

    Returns (outcome, sample, value): OK; BAD_ASSEMBLY (value: max |C| at q0); NOT_AT_START; SINGULAR
    (value: the refused estimate; q_out[sample] the configuration); NOT_CONVERGED (value: max |C|;
    iterations[sample] the iterations made).
    """
    ws = _work()
    A, dA, E, D, F, T, T2, C, step, x, v, isgn, hm, hn, frames, omega, alpha0, vec, fac = ws
    axes, C_qi, dependent = geo[0], geo[13], geo[17]
    tol, max_cond, init_tolerance = opts[0], opts[6], opts[7]
    n_dep, n_ind = dependent.shape[0], C_qi.shape[1]
    first_ind = 6 * PLATFORM
    g, rhs = np.empty(n_dep), np.empty(n_dep)
    # error estimates: dq, dqdot, dqddot (66,) and the second variations' work
    dq, dqdot, dqddot = np.zeros(q0.shape[0]), np.zeros(q0.shape[0]), np.zeros(q0.shape[0])
    B1, B2 = np.empty(n_dep), np.empty(n_dep)
    ox, oy, axy, oxy = np.empty((N_BODIES, 3)), np.empty((N_BODIES, 3)), np.empty((N_BODIES, 3)), np.empty(N_BODIES)
    rp, rd = np.empty((geo[3].shape[0], 2, 3)), np.empty((geo[7].shape[0], 2, 3))
    vec12 = np.empty((12, 3))
    counts = np.zeros(2, dtype=np.int64)
    cond_box = np.zeros(1)
    q = q0.copy()
    _rotations(q, axes, False, A, dA, frames, E, D, F, T, T2)
    initial = _constraint_values(q, A, geo, C)
    if not initial <= init_tolerance:
        return BAD_ASSEMBLY, 0, initial
    for i in range(n_ind):
        if not abs(q[first_ind + i] - P[0, i]) <= init_tolerance:
            return NOT_AT_START, 0, abs(q[first_ind + i] - P[0, i])
    qdot = np.zeros(q.shape[0])
    qddot = np.zeros(q.shape[0])
    have_factor = False
    for k in range(t.shape[0]):
        counts[0] = 0
        counts[1] = 0
        if k > 0:
            dt = t[k] - t[k - 1]
            for i in range(q.shape[0]):
                q[i] = q[i] + dt * qdot[i]            # predictor, O(dt^2) accurate
        for i in range(n_ind):
            q[first_ind + i] = P[k, i]                # C_in solved exactly
        if not have_factor:
            _, cond, ok = _evaluate_and_factorize(q, geo, ws, max_cond)
            counts[1] += 1
            if not ok:
                q_out[k] = q
                return SINGULAR, k, cond
            have_factor = True
        status = _newton(q, geo, ws, opts, counts, cond_box)
        if status == NEWTON_SINGULAR:
            q_out[k] = q
            return SINGULAR, k, cond_box[0]
        converged = status == NEWTON_CONVERGED
        r = math.inf
        for attempt in range(2):
            r, cond, ok = _evaluate_and_factorize(q, geo, ws, max_cond)
            counts[1] += 1
            if not ok:
                q_out[k] = q
                return SINGULAR, k, cond
            if not converged or r <= tol or attempt == 1:
                break
            # accepted on the contraction estimate but the residual is not met: go on from the fresh factors
            status = _newton(q, geo, ws, opts, counts, cond_box)
            if status == NEWTON_SINGULAR:
                q_out[k] = q
                return SINGULAR, k, cond_box[0]
            converged = status == NEWTON_CONVERGED
        if not (converged and r <= tol):
            iterations[k] = counts[0]
            q_out[k] = q
            return NOT_CONVERGED, k, r
        # velocities: C_qd qdot_d = -C_qi v (C_t = 0 for the non-driving rows)
        for i in range(n_dep):
            s = 0.0
            for j in range(n_ind):
                s -= C_qi[i, j] * V[k, j]
            rhs[i] = s
        _solve(fac, geo, rhs, x)
        for i in range(n_dep):
            qdot[dependent[i]] = x[i]
        for i in range(n_ind):
            qdot[first_ind + i] = V[k, i]
        # accelerations with the same factors: C_qd qddot_d = gamma - C_qi a_P (A and frames are those
        # of the last evaluation, at this q)
        _gamma(qdot, geo, A, frames, g, omega, alpha0, vec)
        for i in range(n_dep):
            s = g[i]
            for j in range(n_ind):
                s -= C_qi[i, j] * Acc[k, j]
            rhs[i] = s
        _solve(fac, geo, rhs, x)
        for i in range(n_dep):
            qddot[dependent[i]] = x[i]
        for i in range(n_ind):
            qddot[first_ind + i] = Acc[k, i]
        # first-order error estimates, the same factors (solver.accelerations_and_estimates): the Newton
        # correction left over dq = C_qd^-1 C(q), dqdot = -C_qd^-1 B(qdot, dq),
        # dqddot = -C_qd^-1 [B(qddot, dq) + 2 B(qdot, dqdot)]
        _solve(fac, geo, C, x)
        for i in range(n_dep):
            dq[dependent[i]] = x[i]
        _attachment_vectors(A, geo, rp, rd)
        _second_variation(qdot, dq, geo, frames, rp, rd, B1, ox, oy, axy, oxy, vec12)
        _solve(fac, geo, B1, x)
        for i in range(n_dep):
            dqdot[dependent[i]] = -x[i]
        _second_variation(qddot, dq, geo, frames, rp, rd, B1, ox, oy, axy, oxy, vec12)
        _second_variation(qdot, dqdot, geo, frames, rp, rd, B2, ox, oy, axy, oxy, vec12)
        for i in range(n_dep):
            B1[i] += 2.0 * B2[i]
        _solve(fac, geo, B1, x)
        for i in range(n_dep):
            dqddot[dependent[i]] = -x[i]
        errors_out[0, k] = dq
        errors_out[1, k] = dqdot
        errors_out[2, k] = dqddot
        _arm_outputs(geo_arm, A, frames, omega, alpha0, qddot, axes, arm_out[k], vec)
        q_out[k] = q
        qdot_out[k] = qdot
        qddot_out[k] = qddot
        residual[k] = r
        cond_out[k] = cond
        iterations[k] = counts[0]
        factorizations[k] = counts[1]
    return OK, t.shape[0], 0.0


# ---- small kernels behind the Python helpers (tests, diagnostics) ----

@njit(cache=True)
def _evaluate_blocks(geo, q, C):
    """C (63,) into ``C`` and the flat block storage of C_qd at q (returned)."""
    ws = _work()
    A, dA, E, D, F, T, T2, Cw, step, x, v, isgn, hm, hn, frames, omega, alpha0, vec, fac = ws
    _rotations(q, geo[0], True, A, dA, frames, E, D, F, T, T2)
    _constraint_values(q, A, geo, C)
    _jacobian_entries(A, dA, geo, fac[0], hm, hn)
    return fac[0].copy()


@njit(cache=True)
def _gamma_at(geo, q, qdot, g):
    ws = _work()
    A, dA, E, D, F, T, T2, C, step, x, v, isgn, hm, hn, frames, omega, alpha0, vec, fac = ws
    _rotations(q, geo[0], True, A, dA, frames, E, D, F, T, T2)
    _gamma(qdot, geo, A, frames, g, omega, alpha0, vec)


@njit(cache=True)
def _second_variation_at(geo, q, a, b, out):
    ws = _work()
    A, dA, E, D, F, T, T2, C, step, x, v, isgn, hm, hn, frames, omega, alpha0, vec, fac = ws
    _rotations(q, geo[0], True, A, dA, frames, E, D, F, T, T2)
    rp, rd = np.empty((geo[3].shape[0], 2, 3)), np.empty((geo[7].shape[0], 2, 3))
    _attachment_vectors(A, geo, rp, rd)
    _second_variation(a, b, geo, frames, rp, rd, out, np.empty((N_BODIES, 3)), np.empty((N_BODIES, 3)),
                      np.empty((N_BODIES, 3)), np.empty(N_BODIES), np.empty((12, 3)))


@njit(cache=True)
def _factor_at(geo, q, max_cond, B, X, XT):
    """Factorize C_qd at q; solve C_qd X[:, j] = B[:, j] and C_qd^T XT[:, j] = B[:, j]; (cond, ok)."""
    ws = _work()
    A, dA, E, D, F, T, T2, C, step, x, v, isgn, hm, hn, frames, omega, alpha0, vec, fac = ws
    r, cond, ok = _evaluate_and_factorize(q, geo, ws, max_cond)
    if cond < math.inf:
        b = np.empty(B.shape[0])
        for j in range(B.shape[1]):
            b[:] = B[:, j]
            _solve(fac, geo, b, x)
            X[:, j] = x
            _solve_transposed(fac, geo, b, v)
            XT[:, j] = v
    return cond, ok


@njit(cache=True)
def _arm_motion(axes, arms, u_dir, e_r, e_t, q, qdot, qddot, out):
    """theta, omega, alpha (out[:, 0..2, chain]) of the arms from q, qdot, qddot (n, 66).

    d = A u (u the body-fixed unit vector from joint to tip): theta = atan2(-d_z, d . e_r); for a rotation
    about e_t, omega = e_t . (d x d') and alpha = e_t . (d x d'') (d' x d' = 0), with
    d' = sum_k dA/d angle_k angle_dot_k u and d'' = sum_k dA/d angle_k angle_ddot_k u + A'' u.
    """
    E, D, F, Ed, Edd = (np.empty((3, 3, 3)), np.empty((3, 3, 3)), np.empty((3, 3, 3)), np.empty((3, 3, 3)),
                        np.empty((3, 3, 3)))
    Q, Qd, Qdd = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    A, Ad, Add = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    dA, T, T2 = np.empty((1, 3, 3, 3)), np.empty((3, 3)), np.empty((3, 3))
    A1 = np.empty((1, 3, 3))
    qb, d, dd, ddd = np.empty(6), np.empty(3), np.empty(3), np.empty(3)
    one = np.zeros((1, 3), dtype=np.int64)
    for s in range(q.shape[0]):
        for a in range(arms.shape[0]):
            b = arms[a]
            _rotation_rates(q[s], qdot[s], axes, b, A, Ad, Add, E, D, F, Q, Qd, Qdd, Ed, Edd)
            for slot in range(3):
                qb[3 + slot] = q[s, 6 * b + 3 + slot]
                one[0, slot] = axes[b, slot]
            _rotations(qb, one, True, A1, dA, np.empty((1, 2, 3)), E, D, F, T, T2)
            for i in range(3):
                d[i], dd[i], ddd[i] = 0.0, 0.0, 0.0
                for c in range(3):
                    d[i] += A[i, c] * u_dir[a, c]
                    dd[i] += Ad[i, c] * u_dir[a, c]
                    acc = Add[i, c]
                    for k in range(3):
                        acc += dA[0, k, i, c] * qddot[s, 6 * b + 3 + k]
                    ddd[i] += acc * u_dir[a, c]
            out[s, 0, a] = math.atan2(-d[2], d[0] * e_r[a, 0] + d[1] * e_r[a, 1] + d[2] * e_r[a, 2])
            w, al = 0.0, 0.0
            for i in range(3):
                i1, i2 = (i + 1) % 3, (i + 2) % 3
                w += e_t[a, i] * (d[i1] * dd[i2] - d[i2] * dd[i1])
                al += e_t[a, i] * (d[i1] * ddd[i2] - d[i2] * ddd[i1])
            out[s, 1, a] = w
            out[s, 2, a] = al


@njit(cache=True)
def _arm_readout(axes, arms, u_dir, e_t, q, dx, out):
    """e_t . (d x d'(dx_m)) (out[m, s, chain]) for every increment dx[m] (n, 66) at q (n, 66): the arm-rate
    readout of ``_arm_motion``, linear in the increment (d = A u; d' = sum_k dA/d angle_k dx_k u), with A
    and its derivatives evaluated once per sample for every increment."""
    E, D, F = np.empty((3, 3, 3)), np.empty((3, 3, 3)), np.empty((3, 3, 3))
    dA, T, T2 = np.empty((1, 3, 3, 3)), np.empty((3, 3)), np.empty((3, 3))
    A1, frames = np.empty((1, 3, 3)), np.empty((1, 2, 3))
    qb, d, w = np.empty(6), np.empty(3), np.empty((3, 3))
    one = np.zeros((1, 3), dtype=np.int64)
    for s in range(q.shape[0]):
        for a in range(arms.shape[0]):
            b = arms[a]
            for slot in range(3):
                qb[3 + slot] = q[s, 6 * b + 3 + slot]
                one[0, slot] = axes[b, slot]
            _rotations(qb, one, True, A1, dA, frames, E, D, F, T, T2)
            for i in range(3):
                d[i] = 0.0
                for k in range(3):
                    w[k, i] = 0.0
                for c in range(3):
                    d[i] += A1[0, i, c] * u_dir[a, c]
                    for k in range(3):
                        w[k, i] += dA[0, k, i, c] * u_dir[a, c]
            for m in range(dx.shape[0]):
                total = 0.0
                for i in range(3):
                    i1, i2 = (i + 1) % 3, (i + 2) % 3
                    v1, v2 = 0.0, 0.0
                    for k in range(3):
                        v1 += w[k, i1] * dx[m, s, 6 * b + 3 + k]
                        v2 += w[k, i2] * dx[m, s, 6 * b + 3 + k]
                    total += e_t[a, i] * (d[i1] * v2 - d[i2] * v1)
                out[m, s, a] = total


# ---------------------------------------------------------------------------------------------------
# Python face
# ---------------------------------------------------------------------------------------------------

#: First call of the trajectory kernel in this process: seconds and whether numba compiled it or loaded
#: it from its on-disk cache (``None`` until the first solve).
FIRST_CALL: dict | None = None


def _options_array(options: Options) -> np.ndarray:
    return np.array([options.tol_residual, options.tol_estimate, options.tol_step, options.max_iterations,
                     options.max_frozen_iterations, options.min_contraction, options.max_cond,
                     options.init_tolerance], dtype=float)


def _run_kernel(geo: tuple, geo_arm: tuple, q0: np.ndarray, trajectory: Trajectory, opts: np.ndarray,
                n: int):
    t = np.ascontiguousarray(trajectory.t[:n], dtype=float)
    P = np.ascontiguousarray(trajectory.position[:n], dtype=float)
    V = np.ascontiguousarray(trajectory.velocity[:n], dtype=float)
    Acc = np.ascontiguousarray(trajectory.acceleration[:n], dtype=float)
    out = (np.zeros((n, N_COORDINATES)), np.zeros((n, N_COORDINATES)), np.zeros((n, N_COORDINATES)),
           np.zeros((n, 3, 3)), np.zeros((3, n, N_COORDINATES)), np.zeros(n), np.zeros(n),
           np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64))
    outcome = _trajectory(geo, geo_arm, q0, t, P, V, Acc, opts, *out)
    return outcome, out


def _cache_counts() -> tuple[int, int]:
    stats = getattr(_trajectory, "stats", None)
    if stats is None:
        return 0, 0
    return sum(stats.cache_hits.values()), sum(stats.cache_misses.values())


def ensure_compiled(layout: BlockLayout, q0: np.ndarray, trajectory: Trajectory, opts: np.ndarray) -> dict:
    """Compile (or load from numba's disk cache) the trajectory kernel before the timed loop, on the first
    sample of the trajectory; recorded once per process in ``FIRST_CALL``."""
    global FIRST_CALL
    if FIRST_CALL is None:
        hits, misses = _cache_counts()
        start = time.perf_counter()
        _run_kernel(layout.arrays(), layout.arm_arrays(), q0, trajectory, opts, 1)
        seconds = time.perf_counter() - start
        hits2, misses2 = _cache_counts()
        source = "disk cache" if hits2 > hits else ("compiled" if misses2 > misses else "unknown")
        FIRST_CALL = {"seconds": seconds, "source": source}
    return FIRST_CALL


@dataclass
class BlockSolution(TrajectorySolution):
    """``TrajectorySolution`` (its fields, ``qddot`` filled) and the arms' motion read in the same
    compiled loop (so that the pipeline need not read it back from q in Python).

    Attributes
    ----------
    theta, omega, alpha : ndarray, shape (n, 3)
        Arm angles (rad, positive down), rates (rad/s) and accelerations (rad/s^2) of chains 1..3.
    q_error, qdot_error, qddot_error : ndarray, shape (n, 66)
        First-order error estimates dq, dqdot, dqddot (module doc; zero in the independent coordinates):
        fields of ``TrajectorySolution`` where the solver module defines them, attributes otherwise.
    """

    theta: np.ndarray | None = None
    omega: np.ndarray | None = None
    alpha: np.ndarray | None = None


def solve_trajectory(model: Model, trajectory: Trajectory, options: Options = Options(),
                     position: str = "newton", label: str = "", hint: str = "",
                     velocity_jacobian: bool = False) -> BlockSolution:
    """``solver.solve_trajectory(model, trajectory, options, solver="lu", position="newton")`` on the block
    factors, compiled, plus the acceleration solve (``qddot``) and the arms' theta, omega, alpha.

    ``velocity_jacobian=True`` also gives X = dq_d/dv = -C_qd^-1 C_qi per sample (the torques of
    ``study.pipelines.simplified.dynamics``), from a block factorization at each converged q (C_qi is constant: the platform
    position enters the lower spherical rows linearly), included in ``seconds``.

    ``seconds`` is the wall time of the compiled per-sample loop including the error estimates and the
    reading of the arms; the
    layout (index arrays, ~0.6 ms) is set-up and not included, and neither is the first call's compile
    (``FIRST_CALL``).

    Raises
    ------
    VariantError
        A model other than orientation=hybrid, flarm=spin, or position other than newton.
    SolverError
        As under lu: a singular C_qd ("singular": an exactly zero pivot or a condition estimate above
        ``max_cond``), Newton not converging, or a bad initial assembly; the same messages.
    """
    check_supported(model, position)
    layout = block_layout(model)
    opts = _options_array(options)
    q0 = np.ascontiguousarray(model.q0, dtype=float)
    ensure_compiled(layout, q0, trajectory, opts)
    suffix = f" ({label})" if label else ""
    start = time.perf_counter()
    (outcome, k, value), (q, qdot, qddot, arm, errors, residual, cond, iterations, factorizations) = _run_kernel(
        layout.arrays(), layout.arm_arrays(), q0, trajectory, opts, trajectory.n)
    seconds = time.perf_counter() - start
    if outcome == BAD_ASSEMBLY:
        raise SolverError(f"the loop-closure assembly violates the constraints by {value:.3g} "
                          f"(> {options.init_tolerance:g}){suffix}")
    if outcome == NOT_AT_START:
        raise SolverError("the model was not assembled at the trajectory's first sample")
    if outcome == SINGULAR:
        _, C_q = evaluate(layout, q[k])
        rank, cond2 = svd_rank(C_q[:, DEPENDENT], options.rank_rtol)
        hint_text = f"; {hint}" if hint else ""
        raise SolverError(
            f"singular dependent Jacobian C_qd at t = {trajectory.t[k]:.4f} s{suffix}: rank {rank} of "
            f"{len(DEPENDENT)}, cond {cond2:.3g} (block LU refuses cond > {options.max_cond:.0e}){hint_text}")
    if outcome == NOT_CONVERGED:
        raise SolverError(f"Newton-Raphson did not converge at t = {trajectory.t[k]:.4f} s: max |C| = "
                          f"{value:.3g} after {iterations[k]} iterations (tol {options.tol_residual:g}){suffix}")
    n = trajectory.n
    jacobians = None
    if velocity_jacobian:
        start = time.perf_counter()
        arrays, B = layout.arrays(), np.ascontiguousarray(-layout.C_qi[:N_CONSTRAINTS])
        jacobians = np.empty((n, len(DEPENDENT), B.shape[1]))
        X, XT = np.empty(B.shape), np.empty(B.shape)
        for k in range(n):
            _factor_at(arrays, np.ascontiguousarray(q[k]), np.inf, B, X, XT)
            jacobians[k] = X
        seconds += time.perf_counter() - start
    fields = dict(q=q, qdot=qdot, qddot=qddot, q_error=errors[0], qdot_error=errors[1], qddot_error=errors[2],
                  residual=residual, cond=cond, rank=np.full(n, len(DEPENDENT), dtype=int), linear_residual=None,
                  iterations=iterations.astype(int), factorizations=factorizations.astype(int),
                  converged=np.ones(n, dtype=bool), seconds=seconds,
                  theta=arm[:, 0].copy(), omega=arm[:, 1].copy(), alpha=arm[:, 2].copy(),
                  velocity_jacobian=jacobians)
    # TrajectorySolution's fields as the solver module defines them (the error estimates are fields of it
    # where the numpy solver computes them too): every field the class has is filled
    known = {f.name for f in dataclasses.fields(BlockSolution)}
    solution = BlockSolution(**{name: value for name, value in fields.items() if name in known})
    if "q_error" not in known:
        solution.q_error, solution.qdot_error, solution.qddot_error = errors[0], errors[1], errors[2]
    return solution


def evaluate(layout: BlockLayout, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """C (63,) and the dense C_q (63, 66), columns in the order of q, by the compiled evaluation (for
    tests and the refusal message; the solver itself never forms the dense matrix)."""
    q = np.ascontiguousarray(q, dtype=float)
    C = np.empty(N_CONSTRAINTS)
    J = _evaluate_blocks(layout.arrays(), q, C)
    M = J[:_B_SIZE].reshape(N_CHAINS, BLOCK_ROWS, BLOCK_COLS)
    G = J[_B_SIZE:].reshape(N_CHAINS, BLOCK_ROWS, N_GROUND)
    C_qd = np.zeros((N_CONSTRAINTS, len(DEPENDENT)))
    C_qd[np.arange(N_GROUND), np.arange(N_GROUND)] = 1.0          # C_f
    for c in range(N_CHAINS):
        rows = layout.chain_rows[c]
        C_qd[np.ix_(rows, layout.chain_cols[c])] = M[c, :, :CHAIN_COLS]
        C_qd[np.ix_(rows, layout.platform_cols)] = M[c, :, CHAIN_COLS:]
        C_qd[np.ix_(rows, np.arange(N_GROUND))] = G[c]
    C_q = np.zeros((N_CONSTRAINTS, N_COORDINATES))
    C_q[:, DEPENDENT] = C_qd
    C_q[:, INDEPENDENT] = layout.C_qi
    return C, C_q


def gamma(layout: BlockLayout, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """gamma = -(C_q qdot)_q qdot (63,) at (q, qdot), the right-hand side of the acceleration equation
    C_q qddot = gamma (rows in the paper's order; m/s^2, and 1/s^2 for the dot-product rows)."""
    g = np.empty(N_CONSTRAINTS)
    _gamma_at(layout.arrays(), np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(qdot, dtype=float), g)
    return g


def second_variation(layout: BlockLayout, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """B(a, b) = (C_q a)_q b (63,) at q for a, b (66,), by the compiled kernel (-B(qdot, qdot) = gamma)."""
    out = np.empty(N_CONSTRAINTS)
    _second_variation_at(layout.arrays(), *(np.ascontiguousarray(v, dtype=float) for v in (q, a, b)), out)
    return out


@dataclass
class BlockFactorCheck:
    """The block factorization of C_qd at one q, for tests: its condition estimate and solves.

    Attributes
    ----------
    cond : float
        ||C_qd||_1 times the estimate of ||C_qd^-1||_1 (inf on an exactly zero pivot).
    accepted : bool
        cond <= max_cond (the refusal rule).
    X, XT : ndarray, shape (63, m)
        C_qd^-1 B and C_qd^-T B for the right-hand sides B (63, m).
    """

    cond: float
    accepted: bool
    X: np.ndarray
    XT: np.ndarray


def factor_check(layout: BlockLayout, q: np.ndarray, B: np.ndarray,
                 max_cond: float = Options().max_cond) -> BlockFactorCheck:
    """Factorize C_qd at q with the block elimination and solve with it (tests and diagnostics)."""
    B = np.ascontiguousarray(np.atleast_2d(np.asarray(B, dtype=float).T).T)
    X, XT = np.full(B.shape, np.nan), np.full(B.shape, np.nan)
    cond, ok = _factor_at(layout.arrays(), np.ascontiguousarray(q, dtype=float), max_cond, B, X, XT)
    return BlockFactorCheck(float(cond), bool(ok), X, XT)


@dataclass
class ArmMotion:
    """Arm angles, rates and accelerations of chains 1..3.

    Attributes
    ----------
    theta, omega, alpha : ndarray, shape (n, 3)
        rad (positive down), rad/s, rad/s^2.
    """

    theta: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray


def arm_motion(model: Model, q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray) -> ArmMotion:
    """theta, omega and alpha of the arms from q, qdot, qddot (n, 66), compiled (works for any rotation
    sequence; the same formulas as ``model.arm_angles`` for theta and omega)."""
    q, qdot, qddot = (np.ascontiguousarray(np.atleast_2d(a), dtype=float) for a in (q, qdot, qddot))
    arms = np.array([arm_body(i) for i in range(3)], dtype=np.int64)
    axes = np.array([SEQUENCES[s] for s in model.sequences], dtype=np.int64)
    out = np.empty((len(q), 3, 3))
    _arm_motion(axes, arms, np.ascontiguousarray(model.arm_direction, dtype=float),
                np.ascontiguousarray(model.robot.e_r), np.ascontiguousarray(model.robot.e_t), q, qdot, qddot, out)
    return ArmMotion(out[:, 0].copy(), out[:, 1].copy(), out[:, 2].copy())


def arm_readout(model: Model, q: np.ndarray, increments: np.ndarray) -> np.ndarray:
    """The arm-rate readout omega = e_t . (d x d') of ``model.arm_angles`` applied to each increment, compiled:
    ``increments`` (m, n, 66) of coordinate rates (or errors, the readout being linear in them) at ``q``
    (n, 66); returns (m, n, 3) (any rotation sequence)."""
    q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
    increments = np.ascontiguousarray(increments, dtype=float)
    if increments.ndim != 3 or increments.shape[1:] != q.shape:
        raise ValueError(f"increments of shape {increments.shape} for q of shape {q.shape}")
    arms = np.array([arm_body(i) for i in range(3)], dtype=np.int64)
    axes = np.array([SEQUENCES[s] for s in model.sequences], dtype=np.int64)
    out = np.empty((len(increments), len(q), 3))
    _arm_readout(axes, arms, np.ascontiguousarray(model.arm_direction, dtype=float),
                 np.ascontiguousarray(model.robot.e_t), q, increments, out)
    return out
