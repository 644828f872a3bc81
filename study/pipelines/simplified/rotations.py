"""Rotation matrices from three orientation angles, their angle derivatives, and the inverse maps.

Two sequences of body-fixed (intrinsic) rotations are used, both written ``A = R_1(a) R_2(b) R_3(c)``:

- ``euler313``: the paper's 3-1-3 Euler angles (phi, theta, psi), ``A = Rz(phi) Rx(theta) Rz(psi)``
  (Shabana, *Computational Dynamics*, ch. 7). Singular at theta = 0 or pi, where the first and third
  rotations turn about the same axis.
- ``bryant123``: 1-2-3 Bryant (Cardan) angles, ``A = Rx(a) Ry(b) Rz(c)``; singular at b = +/- pi/2.

``A`` maps body-frame vectors to the base frame: ``r = R + A u``. In both sequences the third rotation is
about the body's own z axis, so for a body whose z axis is its longitudinal axis the third angle is the
spin about that axis.

The batched evaluator :class:`RotationBatch` serves the solver: every body's elementary rotation about
axis e is ``E(x) = e e^T + cos(x) (I - e e^T) + sin(x) [e]x`` and its derivative
``E'(x) = cos(x) [e]x - sin(x) (I - e e^T)``, so the constant tensors e e^T, I - e e^T and [e]x are prepared
once per body and each evaluation is a handful of array operations for all bodies together.
"""

from __future__ import annotations

import math

import numpy as np

#: Axis index (0 = x, 1 = y, 2 = z) of the first, second and third rotation of each sequence.
SEQUENCES: dict[str, tuple[int, int, int]] = {"euler313": (2, 0, 2), "bryant123": (0, 1, 2)}


def _skew(e: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])


def elementary(axis: int, angle: float) -> np.ndarray:
    """Rotation matrix about base axis ``axis`` (0, 1, 2) by ``angle`` (rad), shape (3, 3)."""
    c, s = math.cos(angle), math.sin(angle)
    i, j = [k for k in range(3) if k != axis]
    out = np.eye(3)
    out[i, i], out[i, j], out[j, i], out[j, j] = c, -s, s, c
    if axis == 1:  # Ry: the (z, x) ordering keeps the right-hand rule
        out[i, j], out[j, i] = s, -s
    return out


def matrix_from_angles(sequence: str, angles: np.ndarray) -> np.ndarray:
    """Rotation matrix A (3, 3) of the three ``angles`` (rad) of ``sequence``."""
    axes = SEQUENCES[sequence]
    return elementary(axes[0], angles[0]) @ elementary(axes[1], angles[1]) @ elementary(axes[2], angles[2])


def angles_from_matrix(sequence: str, A: np.ndarray) -> np.ndarray:
    """The three angles (rad) of ``sequence`` for rotation matrix ``A`` (3, 3).

    euler313: theta in [0, pi]; bryant123: b in [-pi/2, pi/2]. At a singular orientation the split between
    the first and third angle is arbitrary: the first is set to 0.
    """
    A = np.asarray(A, dtype=float)
    if sequence == "euler313":
        theta = math.acos(max(-1.0, min(1.0, A[2, 2])))
        if math.sin(theta) < 1e-12:
            return np.array([0.0, theta, math.atan2(A[1, 0], A[0, 0]) * (1.0 if A[2, 2] > 0 else -1.0)])
        return np.array([math.atan2(A[0, 2], -A[1, 2]), theta, math.atan2(A[2, 0], A[2, 1])])
    if sequence == "bryant123":
        b = math.asin(max(-1.0, min(1.0, A[0, 2])))
        if math.cos(b) < 1e-12:
            return np.array([0.0, b, math.atan2(A[1, 0], A[1, 1])])
        return np.array([math.atan2(-A[1, 2], A[2, 2]), b, math.atan2(-A[0, 1], A[0, 0])])
    raise ValueError(f"unknown rotation sequence {sequence!r}; known: {', '.join(SEQUENCES)}")


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: rotation by ``angle`` (rad) about the unit vector ``axis`` (3,), shape (3, 3)."""
    e = np.asarray(axis, dtype=float)
    e = e / np.linalg.norm(e)
    return np.outer(e, e) + math.cos(angle) * (np.eye(3) - np.outer(e, e)) + math.sin(angle) * _skew(e)


class RotationBatch:
    """Rotation matrices and their angle derivatives for a fixed list of bodies, evaluated together.

    Parameters
    ----------
    sequences : list of str
        Rotation sequence of each body (``"euler313"`` or ``"bryant123"``), length n_bodies.
    """

    def __init__(self, sequences: list[str]):
        n = len(sequences)
        eye = np.eye(3)
        P = np.empty((n, 3, 3, 3))
        Q = np.empty((n, 3, 3, 3))
        K = np.empty((n, 3, 3, 3))
        for b, name in enumerate(sequences):
            for slot, axis in enumerate(SEQUENCES[name]):
                e = eye[axis]
                P[b, slot] = np.outer(e, e)
                Q[b, slot] = eye - P[b, slot]
                K[b, slot] = _skew(e)
        self.sequences = list(sequences)
        self._P, self._Q, self._K = P, Q, K
        # [rotation, derivative] per slot: E = P + c Q + s K, E' = c K - s Q.
        self._P2 = np.stack([P, np.zeros_like(P)], axis=2)          # (n, 3 slots, 2, 3, 3)
        self._Cc = np.stack([Q, K], axis=2)
        self._Cs = np.stack([K, -Q], axis=2)
        # Factors of [A, dA/da, dA/db, dA/dc]: slot s takes its derivative only in product s + 1.
        self._pick = [np.array([0, 1, 0, 0]), np.array([0, 0, 1, 0]), np.array([0, 0, 0, 1])]

    def matrices(self, angles: np.ndarray) -> np.ndarray:
        """A of every body, shape (..., n_bodies, 3, 3), for ``angles`` (..., n_bodies, 3) rad."""
        c = np.cos(angles)[..., None, None]
        s = np.sin(angles)[..., None, None]
        E = self._P + c * self._Q + s * self._K
        return E[..., 0, :, :] @ E[..., 1, :, :] @ E[..., 2, :, :]

    def matrices_and_derivatives(self, angles: np.ndarray) -> np.ndarray:
        """[A, dA/d angle_1, dA/d angle_2, dA/d angle_3] of every body, shape (..., n_bodies, 4, 3, 3), for
        ``angles`` (..., n_bodies, 3) rad."""
        c = np.cos(angles)[..., None, None, None]
        s = np.sin(angles)[..., None, None, None]
        E = self._P2 + c * self._Cc + s * self._Cs                   # (..., n, 3, 2, 3, 3)
        return (E[..., 0, self._pick[0], :, :] @ E[..., 1, self._pick[1], :, :]
                @ E[..., 2, self._pick[2], :, :])

    def variations(self, angles: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """A and its directional derivatives along angle increments ``a`` and ``b``, up to second order.

        With A_k = dA/d angle_k and A_kl = d2A/(d angle_k d angle_l), returns for every body the stack
        [A, A_a, A_b, A_ab] with A_a = sum_k A_k a_k, A_b = sum_k A_k b_k and
        A_ab = sum_kl A_kl a_k b_l. With a = b = the angle rates, A_a is dA/dt and A_ab the part of
        d2A/dt2 that is quadratic in the rates (the rest is sum_k A_k angle_ddot_k): the acceleration
        equation's gamma (Shabana, *Computational Dynamics*, sec. 3.5) needs exactly A_ab u.

        Each elementary factor carries [E, a_s E', b_s E', a_s b_s E''] with E'' = -(sin K + cos Q)
        (the second derivative of E = P + cos Q + sin K); two factors X, Y combine by the product rule
        [XY, X_a Y + X Y_a, X_b Y + X Y_b, X_ab Y + X_a Y_b + X_b Y_a + X Y_ab].

        Parameters
        ----------
        angles : ndarray, shape (..., n_bodies, 3)
            rad.
        a, b : ndarray, shape broadcastable with ``angles``
            Angle increments or rates (rad or rad/s) of every body.

        Returns
        -------
        ndarray, shape (..., n_bodies, 4, 3, 3)
        """
        angles, a, b = np.broadcast_arrays(angles, a, b)
        c = np.cos(angles)[..., None, None]
        s = np.sin(angles)[..., None, None]
        a, b = a[..., None, None], b[..., None, None]
        E = self._P + c * self._Q + s * self._K                        # (..., n, 3 slots, 3, 3)
        dE = c * self._K - s * self._Q
        factors = np.stack([E, a * dE, b * dE, -(a * b) * (s * self._K + c * self._Q)], axis=-3)
        out = factors[..., 0, :, :, :]                                  # (..., n, 4, 3, 3)
        for slot in (1, 2):
            out = _combine(out, factors[..., slot, :, :, :])
        return out


def _combine(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Product rule for [M, M_a, M_b, M_ab] stacks (axis -3): the stack of X Y."""
    X0, Xa, Xb, Xab = (X[..., k, :, :] for k in range(4))
    Y0, Ya, Yb, Yab = (Y[..., k, :, :] for k in range(4))
    return np.stack([X0 @ Y0, Xa @ Y0 + X0 @ Ya, Xb @ Y0 + X0 @ Yb,
                     Xab @ Y0 + Xa @ Yb + Xb @ Ya + X0 @ Yab], axis=-3)


class RotationKernel:
    """The solver's fast path of :class:`RotationBatch` for exactly ``(n_bodies, 3)`` angles.

    Each elementary rotation E and its derivative E' has only the entries 1, +/- cos and +/- sin of its
    angle; they are written by one scatter into preallocated factor stacks laid out as the products
    need them, [E_1, E_1', E_1, E_1], [E_2, E_2, E_2', E_2], [E_3, E_3, E_3, E_3'], so that
    [A, dA/d1, dA/d2, dA/d3] is two batched matrix products. This costs a third of the general
    evaluator's array operations (numpy's per-call overhead, not arithmetic, dominates at this size).
    The returned arrays are internal buffers, overwritten by the next call.

    ``second_order`` does the same with ten copies per slot for A, its three first and six second
    derivatives (``SECOND_ORDER``), E'' = -(cos Q + sin K) taking the second-derivative slots.
    """

    #: Derivative order of slots 1, 2, 3 in each product of ``second_order``: A; dA/d1, d2, d3;
    #: d2A/d1^2, d2^2, d3^2; d2A/d1d2, d1d3, d2d3.
    SECOND_ORDER = ((0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (2, 0, 0), (0, 2, 0), (0, 0, 2),
                    (1, 1, 0), (1, 0, 1), (0, 1, 1))

    #: The scatter pattern of each list of sequences met in this process (``_pattern``): positions, value
    #: sources and the constant entries of the factor stacks (~2 ms of Python per pattern, built once).
    _PATTERNS: dict[tuple, tuple] = {}

    def __init__(self, sequences: list[str]):
        key = tuple(sequences)
        if key not in self._PATTERNS:
            self._PATTERNS[key] = self._pattern(key)
        factors, factors10, rotation, (self._pos4, self._src4, self._pos1, self._src1, self._pos10,
                                       self._src10) = self._PATTERNS[key]
        self.n = len(sequences)
        # value table per angle: rows cos, sin, -sin, -cos (filled per call); the stacks are this kernel's
        # own buffers, copies of the pattern's constant entries
        self._values = np.empty((4, self.n, 3))
        self._factors, self._factors10, self._rot = factors.copy(), factors10.copy(), rotation.copy()
        self._flat_factors10 = self._factors10.reshape(-1)
        self._flat_values = self._values.reshape(-1)
        self._flat_factors = self._factors.reshape(-1)
        self._flat_rot = self._rot.reshape(-1)

    @classmethod
    def _pattern(cls, sequences: tuple) -> tuple:
        """The factor stacks' constant entries (factors, factors10, rotation) and the flat scatter positions and
        value sources (pos4, src4, pos1, src1, pos10, src10) of ``sequences``."""
        n = len(sequences)
        values_shape = (4, n, 3)
        factors = np.zeros((3, n, 4, 3, 3))
        factors10 = np.zeros((3, n, len(cls.SECOND_ORDER), 3, 3))
        rotation = np.zeros((3, n, 3, 3))
        pos4, src4, pos1, src1, pos10, src10 = [], [], [], [], [], []
        COS, SIN, MSIN, MCOS = range(4)
        for b, name in enumerate(sequences):
            for slot, axis in enumerate(SEQUENCES[name]):
                i, j = [k for k in range(3) if k != axis]
                # rotation: E[i,i] = E[j,j] = cos, E[j,i] = sin, E[i,j] = -sin (Ry: the transpose pattern);
                # derivative: E'[i,i] = E'[j,j] = -sin, E'[j,i] = cos, E'[i,j] = -cos, E'[axis,axis] = 0;
                # second derivative E'' = -(E - e e^T): E''[i,i] = E''[j,j] = -cos, E''[j,i] = -sin, ...
                up, down = ((j, i), (i, j)) if axis != 1 else ((i, j), (j, i))
                rot = [((i, i), COS), ((j, j), COS), (up, SIN), (down, MSIN)]
                der = [((i, i), MSIN), ((j, j), MSIN), (up, COS), (down, MCOS)]
                der2 = [((i, i), MCOS), ((j, j), MCOS), (up, MSIN), (down, SIN)]
                for copy, orders in enumerate(cls.SECOND_ORDER):
                    if orders[slot] == 0:
                        factors10[slot, b, copy, axis, axis] = 1.0
                    for (r, c), kind in (rot, der, der2)[orders[slot]]:
                        pos10.append((slot, b, copy, r, c))
                        src10.append((kind, b, slot))
                for copy in range(4):
                    derivative = copy == slot + 1
                    if not derivative:
                        factors[slot, b, copy, axis, axis] = 1.0
                    for (r, c), kind in (der if derivative else rot):
                        pos4.append((slot, b, copy, r, c))
                        src4.append((kind, b, slot))
                rotation[slot, b, axis, axis] = 1.0
                for (r, c), kind in rot:
                    pos1.append((slot, b, r, c))
                    src1.append((kind, b, slot))
        # flat positions in the factor stacks and in the value table (one conversion per list)
        flat = lambda index, shape: np.ravel_multi_index(tuple(np.array(index).T), shape)  # noqa: E731
        return factors, factors10, rotation, (flat(pos4, factors.shape), flat(src4, values_shape),
                                              flat(pos1, rotation.shape), flat(src1, values_shape),
                                              flat(pos10, factors10.shape), flat(src10, values_shape))

    def _fill_values(self, angles: np.ndarray) -> None:
        np.cos(angles, out=self._values[0])
        np.sin(angles, out=self._values[1])
        np.negative(self._values[1::-1], out=self._values[2:])

    def matrices(self, angles: np.ndarray) -> np.ndarray:
        """A of every body, shape (n_bodies, 3, 3), for ``angles`` (n_bodies, 3) rad."""
        self._fill_values(angles)
        self._flat_rot[self._pos1] = self._flat_values[self._src1]
        return self._rot[0] @ self._rot[1] @ self._rot[2]

    def matrices_and_derivatives(self, angles: np.ndarray) -> np.ndarray:
        """[A, dA/d angle_1, dA/d angle_2, dA/d angle_3], shape (n_bodies, 4, 3, 3)."""
        self._fill_values(angles)
        self._flat_factors[self._pos4] = self._flat_values[self._src4]
        return self._factors[0] @ self._factors[1] @ self._factors[2]

    def second_order(self, angles: np.ndarray) -> np.ndarray:
        """A, its first and its second angle derivatives in the order of ``SECOND_ORDER``, shape
        (n_bodies, 10, 3, 3), for ``angles`` (n_bodies, 3) rad."""
        self._fill_values(angles)
        self._flat_factors10[self._pos10] = self._flat_values[self._src10]
        return self._factors10[0] @ self._factors10[1] @ self._factors10[2]
