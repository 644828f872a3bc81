"""Closed-loop control of the Delta: a sampled controller built on one of the study's dynamic models,
driving the exact robot (the reference forward dynamics) along a path.

The loop (``simulate``)
-----------------------
- **Plant** (``PLANTS``): the reference forward dynamics ``study.delta.forward`` (M(theta) alpha +
  h(theta, omega) = tau, the exact mass model), integrated between controller ticks by its own RK4 at
  ``plant_step`` with its step-halving error estimate; or Pinocchio's constrained dynamics of the tree
  closed by six ball joints (a second formulation of the same mass model, RK4 at 1e-4 s on its manifold).
  The plant's robot may carry a payload the controller does not know.
- **Controller**: at ``rate`` (1 kHz) it reads the plant's arm angles and rates (exactly, no noise) at
  tick t_k and holds one torque until t_k+1 (zero-order hold). Its model (``MODELS``) is evaluated on the
  controller's own robot, which may differ from the plant's on purpose (``model_error``: any mass of
  ``[inertia]`` scaled).
- **Laws** (``LAWS``), with e = theta_d - theta, e' = omega_d - omega and gains from a natural frequency
  omega_n = 2 pi ``bandwidth`` and a damping ratio zeta: Kp = omega_n^2, Kd = 2 zeta omega_n (1/s^2, 1/s):

  - ``computed-torque``: tau = ID(theta, omega, alpha_c), alpha_c = alpha_d + Kd e' + Kp e: the model's
    inverse dynamics at the measured state with the commanded acceleration. With the exact model the
    error obeys e'' + Kd e' + Kp e = 0 between ticks up to the hold's error.
  - ``feedforward``: tau = ID(theta_d, omega_d, alpha_d) + M0 (Kd e' + Kp e): the model's torques along
    the desired path (computed once for the whole path, the industrial default) plus a PD whose gains are
    scaled by M0, the diagonal of the controller's reference mass matrix at the path's start (a constant:
    the inertia the gains were tuned on).

  Models without an inertia term (``gravity``, ``none``) have nothing to multiply alpha_c by: under either
  law they give tau = g(theta) (or 0) + M0 (Kd e' + Kp e) (+ M0 alpha_d is not added: their inverse
  dynamics has no acceleration term).

The hold
--------
The torque is computed from the state at t_k but acts over [t_k, t_k + T]. Evaluating the desired motion
at t_k (``hold="start"``) makes the mean acceleration lag the desired one by about jerk T/2; the closed
loop turns that into an error of order (jerk T / 2) / Kp. ``hold="midpoint"`` (the default) evaluates the
desired motion at t_k + T/2 and predicts the measured state to it (theta + omega T/2 + alpha_prev T^2/8,
omega + alpha_prev T/2 with alpha_prev the acceleration the controller commanded at the previous tick,
alpha_c under computed torque, alpha_d otherwise): the held torque is then the one the interval's middle needs, and the residual error is of the
order of the torque's rate times T^2 (``tests/experiments/test_control.py`` measures both).

Statuses (``ControlResult.status``)
-----------------------------------
``ok``; ``plant-inaccurate`` (the plant's accumulated step-halving estimate exceeds ``plant_tolerance``,
or Pinocchio's ball-joint gap its ``gap_limit``: the plant left its forward-dynamics promise); ``plant-failed`` (the forward dynamics stopped: the state left
the workspace); ``unstable`` (an arm-angle error beyond ``unstable_bound``: the run stops there);
``saturated`` (a torque above ``torque_limit`` was clipped). The first that applies, one line in
``message``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import pandas as pd

from study.delta import forward as fwd
from study.delta.dynamics import platform_jacobian, require_inertia
from study.delta.kinematics import forearm_vectors
from study.delta.robot import E_Z, Robot
from study.delta.trajectory import Trajectory
from study.errors import ParameterError, StudyError, UnreachableError, VariantError

#: Control laws.
LAWS = ("computed-torque", "feedforward")
#: Controller models and their variants (the first value of each is the default).
MODELS: dict[str, dict[str, tuple[str, ...]]] = {
    "reference": {},
    "simplified": {"rod_mass": ("lumped", "ignored")},
    "lumped-mass": {"split": ("half", "two-thirds")},
    "gravity": {},
    "none": {},
}
#: Plants: the reference forward dynamics (closed form, RK4), and Pinocchio's constrained dynamics of the
#: tree closed by six ball joints (``study.pipelines.pinocchio``, RK4 on its configuration manifold).
PLANTS = ("reference", "pinocchio")
#: How the held torque is timed (module docstring).
HOLDS = ("midpoint", "start")
#: The masses of ``[inertia]`` a model error may scale (gravity is not a mass, arm_com not one either).
MASS_KEYS = ("arm_mass", "arm_inertia", "forearm_mass", "rod_mass", "platform_mass")


def _positive(name: str, value, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ParameterError(f"{name} must be a positive finite number in {unit}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ControlOptions:
    """Settings of the closed loop (SI units; written into the result).

    Attributes
    ----------
    rate : float
        Controller sampling rate (Hz). 1 kHz: the usual servo rate of an industrial Delta drive.
    bandwidth : float
        Natural frequency of the error dynamics (Hz). 20 Hz: at 1 kHz the controller samples 50 times per
        period (omega_n T = 0.126 rad; the hold's half-sample delay costs 3.6 deg of phase at omega_n), and
        it lies below the first structural modes of a carbon-forearm Delta (several tens of Hz), which a
        rigid model cannot see.
    damping : float
        Damping ratio zeta. 1.0: critical damping, no overshoot at a pick or place point.
    hold : str
        ``midpoint`` or ``start`` (module docstring).
    plant_step : float
        RK4 step of the plant (s), dividing the tick; 2.5e-4 s is the forward dynamics' own default (its
        step-halving estimate below 1e-12 rad on the 0.5 s cycle).
    plant_tolerance : float
        Largest accumulated step-halving estimate of the plant's arm angles (rad) an ``ok`` run allows.
    unstable_bound : float
        Arm-angle error (rad) beyond which the loop is declared unstable and stopped: 0.05 rad (3 deg,
        about 18 mm at the arm tip of the D3S-800) is far above any tracking error of a working loop
        (micrometres to a millimetre) and well inside the workspace.
    torque_limit : float or None
        |tau| limit per arm (N m); torques beyond it are clipped (status ``saturated``). None: no limit.
    """

    rate: float = 1000.0
    bandwidth: float = 20.0
    damping: float = 1.0
    hold: str = "midpoint"
    plant_step: float = 2.5e-4
    plant_tolerance: float = 1e-9
    unstable_bound: float = 0.05
    torque_limit: float | None = None

    def __post_init__(self) -> None:
        _positive("controller rate", self.rate, "Hz")
        _positive("bandwidth", self.bandwidth, "Hz")
        _positive("damping", self.damping, "(ratio)")
        _positive("plant step", self.plant_step, "s")
        _positive("plant tolerance", self.plant_tolerance, "rad")
        _positive("unstable bound", self.unstable_bound, "rad")
        if self.torque_limit is not None:
            _positive("torque limit", self.torque_limit, "N m")
        if self.hold not in HOLDS:
            raise ParameterError(f"hold must be one of {', '.join(HOLDS)}, got {self.hold!r}")
        if self.bandwidth >= 0.5 * self.rate:
            raise ParameterError(f"bandwidth {self.bandwidth:g} Hz must lie below half the controller rate "
                                 f"({0.5 * self.rate:g} Hz, Nyquist)")

    @property
    def gains(self) -> tuple[float, float]:
        """(Kp, Kd) = (omega_n^2, 2 zeta omega_n) (1/s^2, 1/s)."""
        omega_n = 2.0 * math.pi * self.bandwidth
        return omega_n**2, 2.0 * self.damping * omega_n


# ---------------------------------------------------------------------------------------------------------
# Model choice and model error
# ---------------------------------------------------------------------------------------------------------
def parse_model(text: str) -> tuple[str, dict[str, str]]:
    """``"simplified:rod_mass=ignored"`` -> ("simplified", {"rod_mass": "ignored"}), defaults filled in;
    VariantError naming the input for an unknown model, key or value."""
    name, _, rest = str(text).partition(":")
    if name not in MODELS:
        raise VariantError(f"unknown controller model {name!r}; known: {', '.join(MODELS)}")
    keys = MODELS[name]
    variant = {k: v[0] for k, v in keys.items()}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, sep, value = item.partition("=")
        if not sep or key not in keys:
            raise VariantError(f"controller model {name!r}: unknown variant {item!r}"
                               + (f"; keys: {', '.join(keys)}" if keys else "; it has no variants"))
        if value not in keys[key]:
            raise VariantError(f"controller model {name!r}: {key}={value!r} unknown; allowed: {', '.join(keys[key])}")
        variant[key] = value
    return name, variant


def model_label(name: str, variant: dict) -> str:
    return name + "".join(f":{k}={v}" for k, v in variant.items())


def parse_model_error(items: list[str] | None) -> dict[str, float]:
    """``["forearm_mass=+20%", "rod_mass=-0.5"]`` -> {"forearm_mass": 0.2, "rod_mass": -0.5}: relative
    changes (``+20%`` and ``+0.2`` alike). ParameterError naming the item for an unknown key, a bad number,
    or a change that would make the mass negative."""
    out: dict[str, float] = {}
    for item in items or []:
        key, sep, value = str(item).partition("=")
        key, value = key.strip(), value.strip()
        if not sep or key not in MASS_KEYS:
            raise ParameterError(f"model error must be KEY=+20% with KEY one of {', '.join(MASS_KEYS)}, got {item!r}")
        percent = value.endswith("%")
        try:
            number = float(value[:-1] if percent else value)
        except ValueError:
            number = math.nan
        number = number / 100.0 if percent else number
        if not math.isfinite(number) or number <= -1.0:
            raise ParameterError(f"model error {item!r}: the change must be a finite fraction above -100 %")
        out[key] = number
    return out


def with_model_error(robot: Robot, model_error: dict[str, float] | None) -> Robot:
    """The robot as the controller believes it: each mass of ``model_error`` scaled by (1 + change).
    ParameterError for an unknown key or a change of -100 % or less."""
    if not model_error:
        return robot
    inertia = require_inertia(robot)
    changes = {}
    for key, change in model_error.items():
        if key not in MASS_KEYS:
            raise ParameterError(f"model error key {key!r} unknown; allowed: {', '.join(MASS_KEYS)}")
        if isinstance(change, bool) or not isinstance(change, (int, float)) or not math.isfinite(change) \
                or change <= -1.0:
            raise ParameterError(f"model error {key}: the change must be a finite fraction above -1, got {change!r}")
        changes[key] = getattr(inertia, key) * (1.0 + float(change))
    # an arm mass raised alone can break the parallel-axis bound of arm_inertia: the Inertia check says so
    return replace(robot, inertia=replace(inertia, **changes))


# ---------------------------------------------------------------------------------------------------------
# Per-state inverse dynamics of each model
# ---------------------------------------------------------------------------------------------------------
def platform_motion(robot: Robot, theta: np.ndarray, omega: np.ndarray, alpha: np.ndarray):
    """P, V, A (3,) of the platform for an arm state theta, omega, alpha (3,) in closed form.

    P by forward kinematics; V = G omega (``dynamics.platform_jacobian``); A from the second derivative of
    the forearm lengths, d_i . A = J_theta,i alpha_i + w_i with w_i = omega_i^2 d_i . d2b_i
    + |db_i omega_i - V|^2 (``study.delta.dynamics``), solved for A.
    """
    theta, omega, alpha = (np.asarray(x, dtype=float).reshape(3) for x in (theta, omega, alpha))
    P = fwd.platform_positions(robot, theta[None])
    if not np.isfinite(P).all():
        raise UnreachableError(f"arm angles ({', '.join(f'{x:.4f}' for x in np.degrees(theta))}) deg have no "
                               "assembly")
    d = forearm_vectors(robot, P, theta[None])[0]
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    db = robot.L * (-s * robot.e_r - c * E_Z)
    d2b = robot.L * (-c * robot.e_r + s * E_Z)
    V = platform_jacobian(robot, P, theta[None])[0] @ omega
    rel = db * omega[:, None] - V
    w = omega**2 * np.einsum("ij,ij->i", d, d2b) + np.einsum("ij,ij->i", rel, rel)
    J_theta = np.einsum("ij,ij->i", d, db)
    A = np.linalg.solve(d, J_theta * alpha + w)
    return P[0], V, A


class _Model:
    """A controller model: ``torque(theta, omega, alpha)`` (3,) at one state, ``has_inertia``."""

    has_inertia = True

    def __init__(self, robot: Robot):
        self.robot = robot


class _Reference(_Model):
    """The exact model: tau = M(theta) alpha + h(theta, omega) (``study.delta.forward``)."""

    def torque(self, theta, omega, alpha):
        M = fwd.mass_matrix(self.robot, theta[None])[0]
        return M @ alpha + fwd.bias(self.robot, theta[None], omega[None])[0]


class _Gravity(_Model):
    """Gravity compensation only: g(theta) = h(theta, 0)."""

    has_inertia = False

    def torque(self, theta, omega, alpha):
        return fwd.bias(self.robot, theta[None], np.zeros((1, 3)))[0]


class _NoModel(_Model):
    has_inertia = False

    def torque(self, theta, omega, alpha):
        return np.zeros(3)


class _Lumped(_Model):
    """The lumped-mass model's own formula (``lumped_mass.lumped_torques``) at one state."""

    def __init__(self, robot: Robot, split: str):
        from study.pipelines.lumped_mass import SPLITS
        super().__init__(robot)
        self.share = SPLITS[split]

    def torque(self, theta, omega, alpha):
        from study.pipelines.lumped_mass import lumped_torques
        P, _, A = platform_motion(self.robot, theta, omega, alpha)
        return lumped_torques(self.robot, P[None], A[None], theta[None], alpha[None], self.share)[0]


class _Simplified(_Model):
    """The simplified model's own inverse dynamics (``study.pipelines.simplified.dynamics.torques``) at one
    state.

    The pose is assembled in closed form (``model.configuration`` of theta and P = FK(theta): the forearms'
    spin coordinate is 0 there, the value the FLARM rows hold, so every row of C is satisfied to roundoff;
    the largest |C| is kept in ``worst_gap``). The coordinate rates and accelerations come from the
    model's own Jacobian, one LU of C_qd per state: qdot_d = X V with X = -C_qd^-1 C_qi, and
    C_qd qddot_d = gamma - C_qi A (``model.gamma``); the torques from the driving multipliers as in the
    pipeline. No Newton iteration and no trajectory: the model built once at the path's start supplies
    its frames and index arrays.
    """

    def __init__(self, robot: Robot, rods: str, P0: np.ndarray):
        from study.pipelines.simplified import dynamics as mbs_dynamics
        from study.pipelines.simplified import model as mbs
        super().__init__(robot)
        self.mbs, self.dynamics = mbs, mbs_dynamics
        self.model = mbs.build_model(robot, "hybrid", "spin", P0)
        self.masses = mbs_dynamics.build_mass_model(self.model, require_inertia(robot), rods)
        self.data = self.model.create_data()
        self.worst_gap = 0.0

    def torque(self, theta, omega, alpha):
        from scipy.linalg import lu_factor, lu_solve
        mbs, model, data = self.mbs, self.model, self.data
        P, V, A = platform_motion(self.robot, theta, omega, alpha)
        q = mbs.configuration(self.robot, model.sequences, theta, P)
        C = mbs.evaluate(model, data, q)
        self.worst_gap = max(self.worst_gap, float(np.max(np.abs(C))))
        lu = lu_factor(data.C_qd)
        X = -lu_solve(lu, data.C_qi)
        qdot = np.empty(mbs.N_COORDINATES)
        qdot[mbs.INDEPENDENT], qdot[mbs.DEPENDENT] = V, X @ V
        qddot = np.empty(mbs.N_COORDINATES)
        qddot[mbs.INDEPENDENT] = A
        qddot[mbs.DEPENDENT] = lu_solve(lu, mbs.gamma(model, q, qdot) - data.C_qi @ A)
        return self.dynamics.torques(model, self.masses, q[None], qdot[None], qddot[None], X=X[None]).tau[0]


def controller_model(name: str, variant: dict, robot: Robot, P0: np.ndarray) -> _Model:
    """The per-state model ``name`` (``MODELS``) on ``robot`` (the controller's)."""
    if name == "reference":
        return _Reference(robot)
    if name == "simplified":
        return _Simplified(robot, variant["rod_mass"], P0)
    if name == "lumped-mass":
        return _Lumped(robot, variant["split"])
    if name == "gravity":
        return _Gravity(robot)
    if name == "none":
        return _NoModel(robot)
    raise VariantError(f"unknown controller model {name!r}; known: {', '.join(MODELS)}")


def path_torques(name: str, variant: dict, robot: Robot, trajectory: Trajectory) -> np.ndarray:
    """The model's torques along a sampled desired path (n, 3) (N m): the torque pipelines' own results
    (``run_pipeline``: loop-closure for the reference, simplified, lumped-mass), g(theta_d) for
    ``gravity``, zero for ``none``."""
    from study.pipelines import run_pipeline
    if name == "none":
        return np.zeros((trajectory.n, 3))
    if name == "gravity":
        theta, omega, _ = fwd.reference_motion(robot, trajectory.position, trajectory.velocity,
                                               trajectory.acceleration)
        return fwd.bias(robot, theta, np.zeros_like(omega))
    pipeline = {"reference": "loop-closure"}.get(name, name)
    result = run_pipeline(pipeline, robot, trajectory, variant)
    if result.status != "ok":  # the model's torques are only as good as its pipeline promises
        raise StudyError(f"feed-forward torques of {model_label(name, variant)}: {result.status}: {result.message}")
    return result.tau


# ---------------------------------------------------------------------------------------------------------
# Plants
# ---------------------------------------------------------------------------------------------------------
class _ReferencePlant:
    """The reference forward dynamics (``study.delta.forward``), one integration per hold: RK4 at
    ``plant_step`` with its step-halving estimate. State: theta, omega.

    Each hold is the integration ``forward.forward`` runs (its ``_rk4`` on the same nodes, steps and
    torques, fine and coarse: the same states to the last bit), without what ``forward`` adds that the loop
    does not read (output accelerations, energy and work, the coarse run's accelerations), with the model
    reduced once per plant, not once per hold, and with the platform position and the workspace checks
    of the output states from the compiled per-state kernel (``forward._state_kernel``, the one the RK4
    stages use) instead of the vectorised ``_terms``: P then differs from ``forward``'s by roundoff only
    (the same formula in another order; the loop reads theta and omega, P only for |P - P_d|). About a
    third of the cost per hold (500 holds per cycle).
    """

    def __init__(self, robot: Robot, options: ControlOptions, theta0, omega0, P0, V0):
        self.robot = robot
        self.opts = fwd.ForwardOptions(step=options.plant_step)
        self.dynamics = fwd._Dynamics(robot, True)  # require_inertia inside: the check forward makes
        self.kernel_model = fwd._kernel_parameters(self.dynamics.model)
        self.theta, self.omega = np.array(theta0, dtype=float), np.array(omega0, dtype=float)
        self.worst_gap = 0.0  # minimal coordinates: the loops close exactly

    def _positions(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        """P (m, 3) of the states y (m, 7) at times t; UnreachableError where one leaves the workspace."""
        M, h, P = np.empty((3, 3)), np.empty(3), np.empty((len(y), 3))
        for j in range(len(y)):
            status = fwd._state_kernel(*self.kernel_model, np.ascontiguousarray(y[j, :3]),
                                       np.ascontiguousarray(y[j, 3:6]), M, h, P[j])
            if status != 0:
                raise UnreachableError(f"forward dynamics stopped at t = {t[j]:.6f} s: {fwd._WHY[status]}")
        return P

    def advance(self, tau: np.ndarray, t_eval: np.ndarray):
        """theta, omega, P at t_eval (m, 3) under the constant tau, and the hold's error estimate (rad)."""
        nodes = np.array(t_eval, dtype=float)
        if not (np.isfinite(nodes).all() and np.all(np.diff(nodes) > 0)):
            raise ParameterError(f"forward: output times must increase from {nodes[0]} to {nodes[-1]} s")
        held = lambda t: np.broadcast_to(tau, (len(t), 3))  # noqa: E731
        y0 = np.concatenate([self.theta, self.omega, [0.0]])
        steps = fwd._steps_per_piece(nodes, self.opts.step, even=True)
        y = fwd._rk4(self.dynamics, nodes, steps, y0, held)
        coarse = fwd._rk4(self.dynamics, nodes, steps // 2, y0, held)
        P = self._positions(nodes, y)
        self._positions(nodes, coarse)  # the coarse run's states: the same check forward makes
        theta, omega = y[:, :3], y[:, 3:6]
        self.theta, self.omega = theta[-1].copy(), omega[-1].copy()
        error = np.abs(y[-1, :3] - coarse[-1, :3]) / 15.0  # step halving, as forward's error_theta
        return theta, omega, P, float(np.max(error))


class _PinocchioPlant:
    """Pinocchio's ``constraintDynamics`` of the Delta tree closed by six ball joints, with classical RK4 on
    its configuration manifold at ``PinocchioOptions.step`` (1e-4 s, Baumgarte gains on the gaps) and its
    step-halving estimate, advanced hold by hold (the pipeline's own solver and integrator,
    ``study.pipelines.pinocchio.pipeline``). State: Pinocchio's q, v; the start solved by its Newton."""

    def __init__(self, robot: Robot, options: ControlOptions, theta0, omega0, P0, V0):
        from study.delta.forward import _stage_times, _steps_per_piece
        from study.pipelines.pinocchio import model as pm
        from study.pipelines.pinocchio.pipeline import PinocchioOptions, _Forward, _Solver

        self._stage_times, self._steps_per_piece = _stage_times, _steps_per_piece
        self.pin_options = PinocchioOptions()
        self.solver = _Solver(robot, True, self.pin_options)
        self.forward = _Forward(self.solver, self.pin_options)
        # position() returns (q, largest gap, ...): only the first two are used here
        solved = self.solver.position(pm.home_configuration(robot, self.solver.delta), P0)
        self.q, gap = solved[0], solved[1]
        self.v = self.solver.velocity(self.q, V0, self.solver._jacobian(self.q))
        self.worst_gap = float(gap)

    def advance(self, tau: np.ndarray, t_eval: np.ndarray):
        delta = self.solver.delta
        nodes = np.asarray(t_eval, dtype=float)
        steps = self._steps_per_piece(nodes, self.pin_options.step, even=True)
        runs = []
        for s in (steps, steps // 2):
            times = self._stage_times(nodes, s)
            taus = np.broadcast_to(tau, (len(times), 3, 3)).copy()
            qs, vs, failed_at = self.forward.run(nodes, s, times, taus, self.q, self.v)
            if qs is None:
                raise UnreachableError(f"Pinocchio's constraintDynamics returned non-finite values at "
                                       f"t = {failed_at:.6f} s")
            runs.append((qs, vs))
        (qs, vs), (qc, _) = runs
        self.q, self.v = qs[-1].copy(), vs[-1].copy()
        self.worst_gap = max(self.worst_gap, float(np.max(np.abs(self.solver._gaps(self.q)))))
        error = float(np.max(np.abs(qs[-1, delta.arm_q] - qc[-1, delta.arm_q]))) / 15.0  # RK4 step halving
        P = qs[:, delta.platform_q:delta.platform_q + 3]
        return qs[:, delta.arm_q], vs[:, delta.arm_v], P, error


#: Largest ball-joint gap (m) an ``ok`` Pinocchio plant allows (the pipeline's own gap_limit).
def _gap_limit(plant) -> float:
    return plant.pin_options.gap_limit if hasattr(plant, "pin_options") else math.inf


# ---------------------------------------------------------------------------------------------------------
# The loop
# ---------------------------------------------------------------------------------------------------------
@dataclass
class ControlResult:
    """One closed-loop run (SciPy result style).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Recorded times (s): every controller tick, the end of the run, and the path's segment ends.
    theta, omega : ndarray, shape (n, 3)
        Plant arm angles (rad) and rates (rad/s).
    theta_d, omega_d : ndarray, shape (n, 3)
        Desired arm angles and rates at t.
    tau : ndarray, shape (n, 3)
        Torque held at t (N m), after any clipping.
    P, P_d : ndarray, shape (n, 3)
        Plant and desired platform centre (m).
    is_tick : ndarray of bool, shape (n,)
        Whether t is a controller tick.
    segment_ends : ndarray, shape (k,)
        Times of the path's segment ends (the pick and place points of the cycle), the path's end included.
    status, message : str
    plant_error : float
        Accumulated step-halving estimate of the plant's arm angles (rad).
    plant_gap : float
        Largest loop-closure gap of the plant (m): 0 for the reference (minimal coordinates), Pinocchio's
        ball-joint gap otherwise.
    seconds : float
        Wall time of the run.
    plant, model, law : str
    options : dict
    """

    t: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    theta_d: np.ndarray
    omega_d: np.ndarray
    tau: np.ndarray
    P: np.ndarray
    P_d: np.ndarray
    is_tick: np.ndarray
    segment_ends: np.ndarray
    status: str
    message: str
    plant_error: float
    plant_gap: float
    seconds: float
    plant: str
    model: str
    law: str
    options: dict = field(default_factory=dict)

    @property
    def position_error(self) -> np.ndarray:
        """|P - P_d| (n,) (m)."""
        return np.linalg.norm(self.P - self.P_d, axis=1)

    @property
    def angle_error(self) -> np.ndarray:
        """theta - theta_d (n, 3) (rad)."""
        return self.theta - self.theta_d

    def segment_end_errors(self) -> np.ndarray:
        """|P - P_d| (m) at each segment end (k,), NaN where the run stopped before it."""
        out = np.full(len(self.segment_ends), np.nan)
        for k, t_end in enumerate(self.segment_ends):
            hit = np.flatnonzero(np.abs(self.t - t_end) <= 1e-12)
            if hit.size:
                out[k] = self.position_error[hit[0]]
        return out

    def summary(self) -> dict:
        """The tracking figures (SI): platform max / RMS |P - P_d| (m) and at the segment ends; per chain
        max / RMS |theta - theta_d| (rad), the max error of the arm tip |b - b_d| = 2 L sin(|dtheta| / 2)
        (m: the tip turns about the fixed arm axis), peak and RMS |tau| (N m). RMS over the ticks (equally
        spaced)."""
        tick = self.is_tick
        e = self.position_error
        de = np.abs(self.angle_error)
        return {
            "max_tip_error": np.max(2.0 * self.options["arm_length"] * np.sin(0.5 * de), axis=0).tolist(),
            "max_position_error": float(np.max(e)), "rms_position_error": float(np.sqrt(np.mean(e[tick] ** 2))),
            "segment_end_errors": self.segment_end_errors().tolist(),
            "max_angle_error": np.max(de, axis=0).tolist(),
            "rms_angle_error": np.sqrt(np.mean(de[tick] ** 2, axis=0)).tolist(),
            "peak_tau": np.max(np.abs(self.tau), axis=0).tolist(),
            "rms_tau": np.sqrt(np.mean(self.tau[tick] ** 2, axis=0)).tolist(),
        }

    def to_frame(self) -> pd.DataFrame:
        """Tidy table, one row per recorded time and chain: t, chain, theta, theta_d, omega, omega_d, tau
        (SI), the platform's x, y, z, x_d, y_d, z_d (m) and |P - P_d| (repeated on the chain rows), tick."""
        n = len(self.t)
        rows = {"t": np.repeat(self.t, 3), "chain": np.tile([1, 2, 3], n)}
        for name in ("theta", "theta_d", "omega", "omega_d", "tau"):
            rows[name] = getattr(self, name).reshape(-1)
        for k, axis in enumerate("xyz"):
            rows[axis] = np.repeat(self.P[:, k], 3)
            rows[f"{axis}_d"] = np.repeat(self.P_d[:, k], 3)
        rows["position_error"] = np.repeat(self.position_error, 3)
        rows["tick"] = np.repeat(self.is_tick, 3)
        return pd.DataFrame(rows)


def _desired(robot: Robot, motion, t: np.ndarray):
    P, V, A = motion(np.asarray(t, dtype=float))
    theta, omega, alpha = fwd.reference_motion(robot, P, V, A)
    return P, theta, omega, alpha


def segment_end_times(trajectory: Trajectory) -> np.ndarray:
    """Ends of the path's segments (s): the cycle's six (the pick and place points and the returns), a
    line's one."""
    label = trajectory.label
    if label.get("kind") == "cycle":
        return np.cumsum(np.asarray(label["segment_durations"], dtype=float))
    return np.array([float(trajectory.t[-1])])


def simulate(robot: Robot, trajectory: Trajectory, model: str = "reference", law: str = "computed-torque",
             options: ControlOptions | None = None, model_error: dict[str, float] | None = None,
             payload: float = 0.0, plant: str = "reference") -> ControlResult:
    """Run the closed loop along ``trajectory`` (module docstring).

    Parameters
    ----------
    robot : Robot
        The robot as designed (with ``[inertia]``): the controller's model is built on it (with
        ``model_error``), the plant on it with ``payload`` (kg) added to the platform.
    trajectory : Trajectory
        A line or the cycle (its law is evaluated at any time: ``forward.path_motion``).
    model : str
        ``MODELS`` name with optional variants, e.g. ``simplified:rod_mass=ignored``.
    law : str
        ``computed-torque`` or ``feedforward``.
    model_error : dict, optional
        Relative change of masses of ``[inertia]`` in the controller's robot only ({"forearm_mass": 0.2}).
    payload : float
        kg on the plant's platform the controller does not know.
    plant : str
        ``reference`` or ``pinocchio`` (``PLANTS``).
    """
    from study.delta.robot import with_payload
    started = time.perf_counter()
    options = options or ControlOptions()
    if law not in LAWS:
        raise VariantError(f"unknown control law {law!r}; known: {', '.join(LAWS)}")
    if plant not in PLANTS:
        raise VariantError(f"unknown plant {plant!r}; known: {', '.join(PLANTS)}")
    name, variant = parse_model(model)
    require_inertia(robot)
    plant_robot = with_payload(robot, payload) if payload else robot
    control_robot = with_model_error(robot, model_error)
    motion, _ = fwd.path_motion(trajectory)  # the law at any time (its breaks do not matter: tau is held)
    duration = float(trajectory.t[-1])
    T = 1.0 / options.rate
    n_ticks = int(round(duration / T))
    if n_ticks < 1 or abs(n_ticks * T - duration) > 1e-9 * max(1.0, duration):
        raise ParameterError(f"the path's duration {duration:g} s must be a whole number of controller periods "
                             f"({T:g} s)")
    ticks = np.arange(n_ticks + 1) * T
    ends = segment_end_times(trajectory)
    Kp, Kd = options.gains
    # the model, its torques along the path (feed-forward) and the nominal inertia of the PD terms
    theta_start = fwd.reference_motion(control_robot, *(x for x in motion(ticks[:1])))[0][0]
    M0 = np.diag(fwd.mass_matrix(control_robot, theta_start[None])[0])
    ctrl = controller_model(name, variant, control_robot, motion(ticks[:1])[0][0])
    hold_shift = 0.5 * T if options.hold == "midpoint" else 0.0
    t_ctrl = ticks[:-1] + hold_shift
    _, theta_c, omega_c, alpha_c = _desired(control_robot, motion, t_ctrl)
    theta_ticks = _desired(plant_robot, motion, ticks)[1]  # for the stability check
    if law == "feedforward":
        tick_path = Trajectory(t_ctrl, *motion(t_ctrl), dict(trajectory.label))
        tau_ff = path_torques(name, variant, control_robot, tick_path)

    _, theta0, omega0, _ = _desired(plant_robot, motion, ticks[:1])
    theta, omega = theta0[0].copy(), omega0[0].copy()
    P0, V0, _ = (x[0] for x in motion(ticks[:1]))
    simulator = (_PinocchioPlant if plant == "pinocchio" else _ReferencePlant)(plant_robot, options, theta, omega,
                                                                               P0, V0)
    alpha_prev = _desired(control_robot, motion, ticks[:1])[3][0]  # the path's own at t = 0 (at rest: 0)
    rec_t, rec_theta, rec_omega, rec_tau, rec_P, rec_tick = [], [], [], [], [], []
    status, message, plant_error, clipped = "ok", "", 0.0, 0
    for k in range(n_ticks):
        t0, t1 = ticks[k], ticks[k + 1]
        # the state the torque is computed for: measured at t0, predicted to the hold's time
        th = theta + omega * hold_shift + 0.5 * alpha_prev * hold_shift**2
        om = omega + alpha_prev * hold_shift
        e, de = theta_c[k] - th, omega_c[k] - om
        # the acceleration the controller expects of its torque (for the next tick's prediction)
        expected = alpha_c[k]
        if law == "computed-torque" and ctrl.has_inertia:
            expected = alpha_c[k] + Kd * de + Kp * e
            tau = ctrl.torque(th, om, expected)
        elif law == "computed-torque":
            tau = ctrl.torque(th, om, alpha_c[k]) + M0 * (Kd * de + Kp * e)
        else:
            tau = tau_ff[k] + M0 * (Kd * de + Kp * e)
        if options.torque_limit is not None and np.any(np.abs(tau) > options.torque_limit):
            clipped += 1
            tau = np.clip(tau, -options.torque_limit, options.torque_limit)
        inside = [b for b in ends if t0 + 1e-12 < b < t1 - 1e-12]
        t_eval = np.array([t0, *inside, t1])
        try:
            run_theta, run_omega, run_P, hold_error = simulator.advance(tau, t_eval)
        except UnreachableError as exc:
            status, message = "plant-failed", f"the plant stopped at t = {t0:.4f} s: {exc}"
            break
        plant_error += hold_error
        for j in range(len(t_eval) - 1):
            rec_t.append(t_eval[j])
            rec_theta.append(run_theta[j]), rec_omega.append(run_omega[j]), rec_P.append(run_P[j])
            rec_tau.append(tau), rec_tick.append(j == 0)
        theta, omega = run_theta[-1].copy(), run_omega[-1].copy()
        alpha_prev = expected
        if not np.max(np.abs(theta - theta_ticks[k + 1])) <= options.unstable_bound:
            status = "unstable"
            message = (f"arm-angle error beyond {options.unstable_bound:g} rad at t = {t1:.4f} s: the loop "
                       f"diverged (bandwidth {options.bandwidth:g} Hz, damping {options.damping:g})")
            rec_t.append(t1), rec_theta.append(theta), rec_omega.append(omega), rec_P.append(run_P[-1])
            rec_tau.append(tau), rec_tick.append(True)
            break
    else:
        rec_t.append(ticks[-1]), rec_theta.append(theta), rec_omega.append(omega), rec_P.append(run_P[-1])
        rec_tau.append(tau), rec_tick.append(True)
    t_rec = np.array(rec_t)
    P_d, theta_d, omega_d, _ = _desired(plant_robot, motion, t_rec)
    if status == "ok" and not plant_error <= options.plant_tolerance:
        status = "plant-inaccurate"
        message = (f"the plant's accumulated step-halving estimate {plant_error:.3g} rad exceeds its promise "
                   f"{options.plant_tolerance:g} rad")
    if status == "ok" and not simulator.worst_gap <= _gap_limit(simulator):
        status = "plant-inaccurate"
        message = (f"the plant's ball-joint gap reached {simulator.worst_gap:.3g} m, above its promise "
                   f"{_gap_limit(simulator):g} m")
    if status == "ok" and clipped:
        status = "saturated"
        message = f"torque clipped at {options.torque_limit:g} N m at {clipped} of {n_ticks} ticks"
    return ControlResult(t=t_rec, theta=np.array(rec_theta), omega=np.array(rec_omega), theta_d=theta_d,
                         omega_d=omega_d, tau=np.array(rec_tau), P=np.array(rec_P), P_d=P_d,
                         is_tick=np.array(rec_tick), segment_ends=ends, status=status, message=message,
                         plant_error=plant_error, seconds=time.perf_counter() - started, plant=plant,
                         plant_gap=simulator.worst_gap,
                         model=model_label(name, variant), law=law,
                         options={**asdict(options), "Kp": Kp, "Kd": Kd, "M0": M0.tolist(), "arm_length": robot.L,
                                  "model_error": dict(model_error or {}), "payload": float(payload)})


def format_summary(result: ControlResult) -> str:
    """The tracking figures as printed tables (mm and mrad, the units of the tracking claims; SI inside)."""
    s = result.summary()
    ends = np.asarray(s["segment_end_errors"]) * 1e3
    lines = [f"plant {result.plant}, model {result.model}, law {result.law}, "
             f"{result.options['bandwidth']:g} Hz / damping {result.options['damping']:g} at "
             f"{result.options['rate']:g} Hz (hold {result.options['hold']}); status {result.status}"
             + (f": {result.message}" if result.message else ""),
             f"platform: max |P - P_d| {s['max_position_error'] * 1e3:.4g} mm, RMS {s['rms_position_error'] * 1e3:.4g} mm; "
             f"at the segment ends (mm): " + ", ".join(f"{x:.4g}" for x in ends),
             f"{'chain':>5s} {'max|dtheta| mrad':>17s} {'RMS dtheta mrad':>16s} {'max|db| mm':>11s} "
             f"{'peak|tau| N m':>14s} {'RMS tau N m':>12s}"]
    for i in range(3):
        lines.append(f"{i + 1:5d} {s['max_angle_error'][i] * 1e3:17.4g} {s['rms_angle_error'][i] * 1e3:16.4g} "
                     f"{s['max_tip_error'][i] * 1e3:11.4g} {s['peak_tau'][i]:14.4g} {s['rms_tau'][i]:12.4g}")
    lines.append(f"plant error estimate {result.plant_error:.2g} rad; {result.seconds:.2f} s")
    return "\n".join(lines)


#: Controller models of the tracking table (``tracking_under_model_error``).
TRACKING_MODELS = ("reference", "simplified:rod_mass=ignored", "lumped-mass:split=half", "lumped-mass:split=two-thirds",
                   "gravity", "none")


def tracking_under_model_error(robot: Robot, trajectory: Trajectory, models=TRACKING_MODELS,
                               change: float = 0.2, payload: float = 0.0, law: str = "computed-torque",
                               options: ControlOptions | None = None, masses=MASS_KEYS) -> pd.DataFrame:
    """The tracking of each controller model with the controller's masses right and with each non-zero mass
    of ``[inertia]`` among ``masses`` off by +/- ``change`` (one at a time), and with an unknown ``payload`` (kg, plant
    only) when one is given. One row per model and case: ``mass`` (``none``, a key, or ``payload``),
    ``change``, max and RMS |P - P_d| and the largest error at a segment end (m), status."""
    rows = []
    inertia = require_inertia(robot)
    cases = [("none", 0.0, {}, 0.0)]
    cases += [(key, sign * change, {key: sign * change}, 0.0) for key in masses if getattr(inertia, key) > 0
              for sign in (1.0, -1.0)]
    if payload:
        cases.append(("payload", float(payload), {}, float(payload)))
    for model in models:
        for mass, value, error, kg in cases:
            result = simulate(robot, trajectory, model, law, options, error, kg)
            s = result.summary()
            rows.append({"model": result.model, "mass": mass, "change": value, "max_position_error":
                         s["max_position_error"], "rms_position_error": s["rms_position_error"],
                         "segment_end_error": float(np.nanmax(s["segment_end_errors"])),
                         "status": result.status})
    return pd.DataFrame(rows)
