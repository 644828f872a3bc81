"""Trajectories of the platform centre P: small objects holding times, positions, velocities, accelerations.

The paper's path (section 9): a straight line from home, plan angle 45 deg, elevation 45 deg (upward),
0.8 m/s for 0.25 s (20 cm), sampled every 1 ms.

Paths made here, each with analytic position, velocity and acceleration of P:

- ``line`` under a motion law: ``constant`` (full speed from t = 0, the paper's path, ``straight_line``) or
  a rest-to-rest law over a distance D in a duration T. A rest-to-rest law is a normalised profile
  s(tau), tau = t / T in [0, 1], s(0) = 0, s(1) = 1, s'(0) = s'(1) = 0, and
  P(t) = P0 + D s(tau) u,  dP/dt = (D / T) s'(tau) u,  d2P/dt2 = (D / T^2) s''(tau) u  (u the unit direction).
  The profiles are the classical cam laws (e.g. Biagiotti & Melchiorri, *Trajectory Planning for Automatic
  Machines and Robots*, Springer 2008, sections 2.1-2.3):

  ``cycloidal``  s = tau - sin(2 pi tau) / (2 pi)
  ``poly345``    s = 10 tau^3 - 15 tau^4 + 6 tau^5
  ``poly4567``   s = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7
  ``trapezoid``  constant acceleration for a fraction f of the time, constant speed, constant deceleration
                 for the last fraction f (trapezoidal velocity; acceleration jumps at the corners).

- ``cycle``: the pick-and-place test cycle used to rate Delta robots (up, across, down, and back), six
  rest-to-rest segments under one law, the time split so that every segment has the same peak acceleration.
- ``csv``: a user's samples (t, x, y, z), resampled through a not-a-knot cubic spline.

Every path is sampled at t_k = k dt, k = 0..N, with N dt the duration (``sample_times``: a bounded number of
samples, and a duration that is a whole number of steps).
"""

from __future__ import annotations

import csv as _csv
import io
import math
from dataclasses import dataclass, field

import numpy as np

from study.errors import ParameterError
from study.delta.robot import Robot

PAPER_PLAN_DEG = 45.0
PAPER_ELEVATION_DEG = 45.0
PAPER_SPEED = 0.8  # m/s
PAPER_DURATION = 0.25  # s
PAPER_DT = 1e-3  # s

#: Most samples a path may have unless the caller raises the limit deliberately. 200 000 samples are 200 s
#: of motion at the paper's 1 ms, far beyond any test cycle (the standard cycle takes < 1 s), yet bound the
#: memory of the heaviest pipeline: the simplified model keeps ~66 coordinates, their rates and a few
#: per-sample diagnostics (about 2 kB a sample, 0.4 GB at the limit). ``run --dt 1e-9`` would ask for 2.5e8.
MAX_SAMPLES = 200_000
#: Relative slack on "the duration is a whole number of dt steps": decimal inputs such as 0.25 / 1e-3 are
#: off from an integer by a few units in the last place (here 250.00000000000003); 1e-9 of a step accepts
#: those and refuses every real mismatch (``dt 0.3 duration 0.5`` is 0.67 steps off).
WHOLE_STEP_RTOL = 1e-9
#: Largest CSV path file read (bytes). A row "t,x,y,z" of full-precision floats is ~80 bytes, so 32 MiB
#: holds ~400 000 rows, twice ``MAX_SAMPLES``; the limit keeps ``--path csv:/dev/zero`` from growing forever.
CSV_MAX_BYTES = 32 * 2**20
#: Fewest CSV rows: the not-a-knot cubic spline needs 4 points to be a true cubic (SciPy falls back to a
#: parabola or a line below that, whose acceleration is constant or zero: not the user's motion).
CSV_MIN_ROWS = 4
#: The columns a CSV path must have (header row), in s and m.
CSV_COLUMNS = ("t", "x", "y", "z")


@dataclass(frozen=True)
class Trajectory:
    """Platform-centre motion sampled at ``t``.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times (s), t_k = k dt.
    position, velocity, acceleration : ndarray, shape (n, 3)
        P(t) (m), dP/dt (m/s), d2P/dt2 (m/s^2) in the base frame.
    label : dict
        What generated the path (kind and its parameters, plan/elevation in rad), for provenance.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    label: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.t)

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if self.n > 1 else 0.0

    def head(self, n_samples: int) -> "Trajectory":
        """The first ``n_samples`` samples (for short tests and benchmarks)."""
        s = slice(0, n_samples)
        return Trajectory(self.t[s], self.position[s], self.velocity[s], self.acceleration[s],
                          dict(self.label, head=n_samples))


def _is_number(value) -> bool:
    """A real number (bool is an int in Python, and is refused: ``true`` is not a duration)."""
    return isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, (bool, np.bool_))


def _positive(name: str, value, unit: str) -> float:
    if not (_is_number(value) and math.isfinite(value) and value > 0):
        raise ParameterError(f"{name} must be a positive number of {unit}, got {value!r}")
    return float(value)


def _finite(name: str, value, unit: str) -> float:
    if not (_is_number(value) and math.isfinite(value)):
        raise ParameterError(f"{name} must be a finite number of {unit}, got {value!r}")
    return float(value)


def sample_times(duration: float, dt: float, max_samples: int = MAX_SAMPLES) -> np.ndarray:
    """t_k = k dt for k = 0..N inclusive, N = duration / dt.

    Parameters
    ----------
    duration, dt : float
        s, finite and positive; the duration must be a whole number N of steps (to ``WHOLE_STEP_RTOL``).
    max_samples : int
        Refuse more than this many samples (N + 1); raise it deliberately for a long run.

    Returns
    -------
    t : ndarray, shape (N + 1,)
        s.
    """
    duration = _positive("duration", duration, "seconds")
    dt = _positive("dt", dt, "seconds")
    if dt > duration * (1.0 + WHOLE_STEP_RTOL):
        raise ParameterError(f"dt = {dt:g} s is longer than the duration {duration:g} s")
    steps = duration / dt
    if not math.isfinite(steps):
        raise ParameterError(f"duration {duration:g} s / dt {dt:g} s overflows: not a countable number of samples")
    if steps + 1 > max_samples:
        raise ParameterError(
            f"duration {duration:g} s at dt {dt:g} s is {steps + 1:.3g} samples, more than the limit of "
            f"{max_samples} (raise the sample limit deliberately for a longer run)")
    n_steps = int(round(steps))
    if abs(steps - n_steps) > WHOLE_STEP_RTOL * max(n_steps, 1):
        raise ParameterError(
            f"duration {duration:g} s is not a whole number of dt = {dt:g} s steps ({steps:.6g}); choose a "
            f"duration of {n_steps * dt:g} s or a dt that divides it")
    return dt * np.arange(n_steps + 1)


def direction(plan: float, elevation: float) -> np.ndarray:
    """Unit vector at plan angle ``plan`` from the base x axis and ``elevation`` above the base plane (rad)."""
    return np.array([math.cos(elevation) * math.cos(plan), math.cos(elevation) * math.sin(plan),
                     math.sin(elevation)])


def _start_point(robot: Robot, start) -> np.ndarray:
    if start is None:
        return robot.home
    try:
        p0 = np.asarray(start, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"start must be three coordinates x,y,z in m, got {start!r}") from None
    if p0.shape != (3,) or not np.isfinite(p0).all():
        raise ParameterError(f"start must be three finite coordinates x,y,z in m, got {start!r}")
    return p0


def _check_finite_path(position: np.ndarray, what: str) -> None:
    """Refuse positions that overflowed (``--speed 1e308``): one line, no RuntimeWarning left behind."""
    if not np.isfinite(position).all():
        raise ParameterError(f"{what} gives non-finite positions (overflow): not a path of P")


def straight_line(robot: Robot, plan: float = math.radians(PAPER_PLAN_DEG),
                  elevation: float = math.radians(PAPER_ELEVATION_DEG), speed: float = PAPER_SPEED,
                  duration: float = PAPER_DURATION, dt: float = PAPER_DT,
                  start: np.ndarray | None = None, max_samples: int = MAX_SAMPLES) -> Trajectory:
    """A straight line at constant speed from ``start`` (default: the robot's home): the law ``constant``.

    Parameters
    ----------
    plan, elevation : float
        Direction of travel (rad): plan angle from the base x axis, elevation positive upward.
    speed : float
        m/s, >= 0.
    duration, dt : float
        s; samples at k dt, k = 0..duration/dt (``sample_times``).
    start : array_like, shape (3,), optional
        P(0) (m); default the robot's home.
    max_samples : int
        Sample limit (``MAX_SAMPLES``).
    """
    plan = _finite("plan angle", plan, "rad")
    elevation = _finite("elevation angle", elevation, "rad")
    if not (_is_number(speed) and math.isfinite(speed) and speed >= 0):
        raise ParameterError(f"speed must be a non-negative number of m/s, got {speed!r}")
    t = sample_times(duration, dt, max_samples)
    p0 = _start_point(robot, start)
    v = speed * direction(plan, elevation)
    with np.errstate(over="ignore", invalid="ignore"):
        position = p0 + t[:, None] * v
    _check_finite_path(position, f"speed {speed:g} m/s over {duration:g} s")
    velocity = np.broadcast_to(v, position.shape).copy()
    label = {"kind": "straight_line", "plan": plan, "elevation": elevation, "speed": speed,
             "duration": duration, "dt": dt, "start": p0.tolist()}
    return Trajectory(t, position, velocity, np.zeros_like(position), label)


#: Motion laws along a straight line: ``constant`` (full speed from t = 0, the paper's path) and the
#: rest-to-rest laws over a distance in the path's duration.
LAWS = ("constant", "cycloidal", "poly345", "poly4567", "trapezoid")
#: The rest-to-rest laws (``LAWS`` without ``constant``).
REST_TO_REST_LAWS = LAWS[1:]
#: Kinds of path: a straight line under a law, the pick-and-place test cycle, a user's CSV file.
PATH_KINDS = ("line", "cycle", "csv")
#: Default fraction of the time a trapezoidal-velocity move spends accelerating (and as much decelerating).
TRAPEZOID_ACCEL_FRACTION = 1.0 / 3.0


def _check_law(law: str, accel_fraction: float) -> None:
    if law not in REST_TO_REST_LAWS:
        if law == "constant":
            raise ParameterError("law 'constant' is not rest-to-rest: it needs a speed, not a distance "
                                 f"(rest-to-rest laws: {', '.join(REST_TO_REST_LAWS)})")
        raise ParameterError(f"unknown motion law {law!r}; known: {', '.join(LAWS)}")
    if law == "trapezoid":
        if not (_is_number(accel_fraction) and 0.0 < accel_fraction <= 0.5):
            raise ParameterError(f"accel fraction of the trapezoid law must lie in (0, 0.5], got {accel_fraction!r}")


def motion_law(law: str, tau: np.ndarray, accel_fraction: float = TRAPEZOID_ACCEL_FRACTION):
    """Normalised rest-to-rest profile s(tau) and its first two derivatives.

    Parameters
    ----------
    law : str
        One of ``REST_TO_REST_LAWS``.
    tau : ndarray, shape (n,)
        Normalised time t / T, clipped to [0, 1] (at rest before and after).
    accel_fraction : float
        Law ``trapezoid``: fraction f in (0, 1/2] of the time accelerating.

    Returns
    -------
    s, ds, dds : ndarray, shape (n,)
        s in [0, 1], ds/dtau, d2s/dtau2 (dimensionless).
    """
    _check_law(law, accel_fraction)
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    if law == "cycloidal":
        w = 2.0 * math.pi
        return tau - np.sin(w * tau) / w, 1.0 - np.cos(w * tau), w * np.sin(w * tau)
    if law == "poly345":
        return (tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau)),
                30.0 * tau**2 * (1.0 - tau) ** 2,
                60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau))
    if law == "poly4567":
        return (tau**4 * (35.0 + tau * (-84.0 + tau * (70.0 - 20.0 * tau))),
                140.0 * tau**3 * (1.0 - tau) ** 3,
                420.0 * tau**2 * (1.0 - tau) ** 2 * (1.0 - 2.0 * tau))
    # trapezoid: acceleration a on [0, f], cruise at v_max on [f, 1 - f], -a on [1 - f, 1];
    # s(1) = v_max (1 - f) = 1 gives v_max = 1 / (1 - f), a = v_max / f.
    f = float(accel_fraction)
    v_max = 1.0 / (1.0 - f)
    a = v_max / f
    rise, fall = tau < f, tau > 1.0 - f
    back = 1.0 - tau
    s = np.where(rise, 0.5 * a * tau**2, np.where(fall, 1.0 - 0.5 * a * back**2, 0.5 * a * f**2 + v_max * (tau - f)))
    ds = np.where(rise, a * tau, np.where(fall, a * back, v_max))
    dds = np.where(rise, a, np.where(fall, -a, 0.0))
    return s, ds, dds


def peak_acceleration(law: str, accel_fraction: float = TRAPEZOID_ACCEL_FRACTION) -> float:
    """max |d2s/dtau2| of a rest-to-rest law, in closed form (a move of D in T peaks at this times D / T^2).

    cycloidal: 2 pi at tau = 1/4. poly345: s'' = 60 tau (1 - tau)(1 - 2 tau) peaks where s''' = 0,
    tau = (3 - sqrt 3)/6, at 10 / sqrt 3. poly4567: s''' = 840 tau (1 - tau)(5 tau^2 - 5 tau + 1) = 0 at
    tau = (5 - sqrt 5)/10. trapezoid: 1 / (f (1 - f)).
    """
    _check_law(law, accel_fraction)
    if law == "cycloidal":
        return 2.0 * math.pi
    if law == "poly345":
        return 10.0 / math.sqrt(3.0)
    if law == "poly4567":
        tau = (5.0 - math.sqrt(5.0)) / 10.0
        return 420.0 * tau**2 * (1.0 - tau) ** 2 * (1.0 - 2.0 * tau)
    f = float(accel_fraction)
    return 1.0 / (f * (1.0 - f))


def line(robot: Robot, law: str = "constant", plan: float = math.radians(PAPER_PLAN_DEG),
         elevation: float = math.radians(PAPER_ELEVATION_DEG), speed: float = PAPER_SPEED,
         distance: float = 0.2, duration: float = PAPER_DURATION, dt: float = PAPER_DT,
         start: np.ndarray | None = None, accel_fraction: float = TRAPEZOID_ACCEL_FRACTION,
         max_samples: int = MAX_SAMPLES) -> Trajectory:
    """A straight line under a motion law.

    Parameters
    ----------
    law : str
        ``constant``: ``straight_line`` at ``speed`` (``distance`` unused). A rest-to-rest law
        (``REST_TO_REST_LAWS``): ``distance`` in ``duration``, at rest at both ends (``speed`` unused).
    plan, elevation : float
        Direction of travel (rad).
    speed : float
        m/s, law ``constant``.
    distance : float
        m, > 0, rest-to-rest laws.
    duration, dt : float
        s.
    start : array_like, shape (3,), optional
        P(0) (m); default home.
    accel_fraction : float
        Law ``trapezoid``: fraction of the time accelerating, in (0, 1/2].

    Returns
    -------
    Trajectory
        Label ``kind="line"`` with the law and its parameters (``straight_line``'s label for ``constant``).
    """
    if law == "constant":
        return straight_line(robot, plan=plan, elevation=elevation, speed=speed, duration=duration, dt=dt,
                             start=start, max_samples=max_samples)
    _check_law(law, accel_fraction)
    plan = _finite("plan angle", plan, "rad")
    elevation = _finite("elevation angle", elevation, "rad")
    distance = _positive("distance", distance, "m")
    t = sample_times(duration, dt, max_samples)
    p0 = _start_point(robot, start)
    u = direction(plan, elevation)
    s, ds, dds = motion_law(law, t / duration, accel_fraction)
    with np.errstate(over="ignore", invalid="ignore"):
        position = p0 + (distance * s)[:, None] * u
        velocity = (distance / duration * ds)[:, None] * u
        acceleration = (distance / duration**2 * dds)[:, None] * u
    for name, series in (("positions", position), ("velocities", velocity), ("accelerations", acceleration)):
        if not np.isfinite(series).all():
            raise ParameterError(f"distance {distance:g} m in {duration:g} s gives non-finite {name} (overflow)")
    label = {"kind": "line", "law": law, "plan": plan, "elevation": elevation, "distance": distance,
             "duration": duration, "dt": dt, "start": p0.tolist()}
    if law == "trapezoid":
        label["accel_fraction"] = float(accel_fraction)
    return Trajectory(t, position, velocity, acceleration, label)


def pick_and_place_cycle(robot: Robot, law: str = "cycloidal", plan: float = 0.0, height: float = 0.025,
                         width: float = 0.305, duration: float = 1.0, dt: float = PAPER_DT,
                         start: np.ndarray | None = None, accel_fraction: float = TRAPEZOID_ACCEL_FRACTION,
                         max_samples: int = MAX_SAMPLES) -> Trajectory:
    """The pick-and-place test cycle: up ``height``, across ``width`` at plan angle ``plan``, down, and back.

    Six rest-to-rest segments under ``law``: +h e_z, +w u, -h e_z, +h e_z, -w u, -h e_z with
    u = (cos plan, sin plan, 0), from ``start`` (default home) back to it. Under one law a segment of
    length D_k in time T_k peaks at c D_k / T_k^2 (c = ``peak_acceleration(law)``), so the same peak in every
    segment needs T_k proportional to sqrt(D_k): T_k = duration sqrt(D_k) / sum_j sqrt(D_j).

    Parameters
    ----------
    law : str
        Rest-to-rest law of every segment (``REST_TO_REST_LAWS``).
    plan : float
        Direction of the traverse (rad).
    height, width : float
        m, > 0 (the rating cycle: 0.025 up and down, 0.305 across).
    duration, dt : float
        s: the whole cycle, and the sample interval (segment ends need not fall on samples).
    start : array_like, shape (3,), optional
        P(0) (m); default home.

    Returns
    -------
    Trajectory
        Label ``kind="cycle"`` with the segment times ``segment_durations`` (s) and the common peak
        acceleration ``peak_acceleration`` (m/s^2).
    """
    _check_law(law, accel_fraction)
    plan = _finite("plan angle", plan, "rad")
    height = _positive("cycle height", height, "m")
    width = _positive("cycle width", width, "m")
    t = sample_times(duration, dt, max_samples)
    p0 = _start_point(robot, start)
    u = np.array([math.cos(plan), math.sin(plan), 0.0])
    e_z = np.array([0.0, 0.0, 1.0])
    moves = np.array([height * e_z, width * u, -height * e_z, height * e_z, -width * u, -height * e_z])
    lengths = np.array([height, width, height, height, width, height])
    roots = np.sqrt(lengths)
    seg_T = duration * roots / roots.sum()
    seg_start = np.concatenate([[0.0], np.cumsum(seg_T)[:-1]])
    corners = p0 + np.concatenate([np.zeros((1, 3)), np.cumsum(moves, axis=0)[:-1]])
    # Segment of each sample: the last segment whose start is <= t (t = duration falls in segment 6).
    k = np.clip(np.searchsorted(seg_start, t, side="right") - 1, 0, 5)
    with np.errstate(over="ignore", invalid="ignore"):
        s, ds, dds = motion_law(law, (t - seg_start[k]) / seg_T[k], accel_fraction)
        unit = moves[k] / lengths[k, None]
        position = corners[k] + (lengths[k] * s)[:, None] * unit
        velocity = (lengths[k] / seg_T[k] * ds)[:, None] * unit
        acceleration = (lengths[k] / seg_T[k] ** 2 * dds)[:, None] * unit
    for name, series in (("positions", position), ("velocities", velocity), ("accelerations", acceleration)):
        if not np.isfinite(series).all():
            raise ParameterError(f"cycle of {width:g} m across in {duration:g} s gives non-finite {name} (overflow)")
    peak = peak_acceleration(law, accel_fraction) * lengths[0] / seg_T[0] ** 2
    label = {"kind": "cycle", "law": law, "plan": plan, "cycle_height": height, "cycle_width": width,
             "duration": duration, "dt": dt, "start": p0.tolist(),
             "segment_durations": seg_T.tolist(), "peak_acceleration": float(peak)}
    if law == "trapezoid":
        label["accel_fraction"] = float(accel_fraction)
    return Trajectory(t, position, velocity, acceleration, label)


def _read_csv_text(path: str, max_bytes: int) -> str:
    """The file's text, read only if it is a regular file of at most ``max_bytes`` (UTF-8, a BOM allowed)."""
    from study.io import read_bounded_text
    return read_bounded_text(path, "CSV path file", max_bytes, encoding="utf-8-sig")


def _csv_number(text: str) -> float:
    """A CSV cell as a float: decimal or exponent notation only. Python's ``float`` also reads digit
    groups (``0.0_3`` is 0.03), which no CSV writer produces: such a cell is a typing error, refused."""
    if "_" in text:
        raise ValueError(text)
    return float(text)


def read_csv_samples(path: str, max_bytes: int = CSV_MAX_BYTES) -> np.ndarray:
    """The samples of a CSV path file, checked: shape (m, 4), columns t (s), x, y, z (m).

    The file has a header row naming at least the columns t, x, y, z (any order, other columns ignored)
    and one row per sample; t strictly increasing, every value finite, at least ``CSV_MIN_ROWS`` rows.
    """
    text = _read_csv_text(path, max_bytes)
    reader = _csv.reader(io.StringIO(text))
    rows = []
    try:
        for row in reader:
            if row and any(cell.strip() for cell in row):
                rows.append(row)
    except _csv.Error as exc:  # a field over the csv module's limit (131072 characters), a stray NUL...
        raise ParameterError(f"CSV path file {path!r} line {reader.line_num} is not CSV: {exc}") from None
    if not rows:
        raise ParameterError(f"CSV path file {path!r} is empty (need a header t,x,y,z and samples)")
    header = [cell.strip().lower() for cell in rows[0]]
    missing = [name for name in CSV_COLUMNS if name not in header]
    if missing:
        raise ParameterError(f"CSV path file {path!r} lacks column(s) {', '.join(missing)} in its header "
                             f"(need {','.join(CSV_COLUMNS)}, got {','.join(header)})")
    twice = sorted({name for name in header if name and header.count(name) > 1})
    if twice:  # which of the two was meant cannot be told (the first was taken silently)
        raise ParameterError(f"CSV path file {path!r} names column {twice[0]} more than once in its header")
    columns = [header.index(name) for name in CSV_COLUMNS]
    samples = np.empty((len(rows) - 1, 4))
    for k, row in enumerate(rows[1:]):
        line_no = k + 2
        try:
            samples[k] = [_csv_number(row[j]) for j in columns]
        except IndexError:
            raise ParameterError(f"CSV path file {path!r} line {line_no} has {len(row)} fields, "
                                 f"fewer than its header's {len(header)}") from None
        except ValueError:
            raise ParameterError(f"CSV path file {path!r} line {line_no} has a value that is not a number") from None
        if not np.isfinite(samples[k]).all():
            raise ParameterError(f"CSV path file {path!r} line {line_no} has a NaN or infinite value")
    if len(samples) < CSV_MIN_ROWS:
        raise ParameterError(f"CSV path file {path!r} has {len(samples)} samples, fewer than {CSV_MIN_ROWS} "
                             "(a cubic spline needs 4)")
    steps = np.diff(samples[:, 0])
    if not (steps > 0).all():
        k = int(np.argmax(~(steps > 0)))
        raise ParameterError(f"CSV path file {path!r}: t is not strictly increasing at line {k + 3} "
                             f"(t = {samples[k + 1, 0]:g} s after {samples[k, 0]:g} s)")
    return samples


def from_csv(path: str, dt: float = PAPER_DT, max_bytes: int = CSV_MAX_BYTES,
             max_samples: int = MAX_SAMPLES) -> Trajectory:
    """A user's path from a CSV file (columns t, x, y, z in s and m), resampled at ``dt``.

    Method: one cubic spline per coordinate through the file's samples (``scipy.interpolate.CubicSpline``)
    with **not-a-knot** end conditions: the first two and the last two cubic pieces are one polynomial. No
    end velocity or acceleration is imposed, because the code cannot know whether the user's motion starts
    and ends at rest (a clamped spline with zero end velocity would invent a stop; a natural spline would
    invent zero end acceleration). Velocities and accelerations are the spline's first and second
    derivatives (accelerations are piecewise linear, continuous). A path sampled finely from a smooth motion
    is reproduced to O(h^4) in position, O(h^3) in velocity and O(h^2) in acceleration (h the file's step).

    The trajectory's time starts at the file's first t (``label["t0"]``, s): t_k = k dt for every
    k dt within the file's span, no extrapolation (the span need not be a whole number of steps; the
    sampled duration is ``label["duration"]``).

    Parameters
    ----------
    path : str
        The file; read only if it is a regular file of at most ``max_bytes`` bytes, UTF-8.
    dt : float
        Sample interval of the trajectory (s).
    """
    from scipy.interpolate import CubicSpline

    dt = _positive("dt", dt, "seconds")
    samples = read_csv_samples(path, max_bytes)
    t0 = samples[0, 0]
    span = samples[-1, 0] - t0
    if not (math.isfinite(span) and span > 0):
        raise ParameterError(f"CSV path file {path!r}: its time span {span!r} s is not a positive number")
    if dt > span:
        raise ParameterError(f"dt = {dt:g} s is longer than the CSV path's span of {span:g} s")
    steps = span / dt
    if not math.isfinite(steps) or steps + 1 > max_samples:
        raise ParameterError(f"CSV path of {span:g} s at dt {dt:g} s is more than the limit of {max_samples} "
                             "samples (raise the sample limit deliberately for a longer run)")
    n_steps = int(math.floor(steps * (1.0 + WHOLE_STEP_RTOL)))
    t = sample_times(n_steps * dt, dt, max_samples)
    spline = CubicSpline(samples[:, 0] - t0, samples[:, 1:], axis=0, bc_type="not-a-knot")
    position, velocity, acceleration = spline(t), spline(t, 1), spline(t, 2)
    label = {"kind": "csv", "csv": str(path), "rows": int(len(samples)), "t0": float(t0), "span": float(span),
             "duration": float(t[-1]), "dt": dt, "spline": "cubic, not-a-knot",
             "start": position[0].tolist()}
    return Trajectory(t, position, velocity, acceleration, label)


@dataclass(frozen=True)
class PathSpec:
    """What a path is, as the case label of a sweep (hashable, written into result tables).

    Angles are the case's labels in degrees, as given on the command line (converted to rad only when the
    trajectory is made); every other field is SI.

    Attributes
    ----------
    kind : str
        ``line``, ``cycle`` or ``csv`` (``PATH_KINDS``).
    law : str
        Motion law (``LAWS``): of the line, or of each segment of the cycle (a rest-to-rest law).
    plan, elevation : float
        Direction of the line, or of the cycle's traverse (plan only) (deg).
    speed : float
        m/s, law ``constant`` only.
    distance : float
        m, rest-to-rest laws on a line.
    duration, dt : float
        s: the whole path, and its sample interval (a ``csv`` path takes its duration from the file).
    start : tuple of 3 floats or None
        Start point P(0) (m); None is the robot's home (not used by a ``csv`` path).
    accel_fraction : float
        Law ``trapezoid``: the fraction of the time spent accelerating (and as much decelerating).
    cycle_height, cycle_width : float
        m, the pick-and-place cycle: up, across, down, and back.
    csv : str
        File of a ``csv`` path (columns t, x, y, z in s and m); empty otherwise.
    max_samples : int
        Sample limit (``MAX_SAMPLES``); raise it deliberately for a long run.
    """

    kind: str = "line"
    law: str = "constant"
    plan: float = PAPER_PLAN_DEG
    elevation: float = PAPER_ELEVATION_DEG
    speed: float = PAPER_SPEED
    distance: float = 0.2
    duration: float = PAPER_DURATION
    dt: float = PAPER_DT
    start: tuple[float, float, float] | None = None
    accel_fraction: float = TRAPEZOID_ACCEL_FRACTION
    cycle_height: float = 0.025
    cycle_width: float = 0.305
    csv: str = ""
    max_samples: int = MAX_SAMPLES

    def trajectory(self, robot: Robot) -> Trajectory:
        """The sampled trajectory of this path for ``robot`` (ParameterError for a bad path)."""
        if self.kind not in PATH_KINDS:
            raise ParameterError(f"unknown path kind {self.kind!r}; known: {', '.join(PATH_KINDS)}")
        if self.law not in LAWS:
            raise ParameterError(f"unknown motion law {self.law!r}; known: {', '.join(LAWS)}")
        if self.kind == "csv":
            if not self.csv:
                raise ParameterError("a csv path needs a file: --path csv:FILE")
            return from_csv(self.csv, dt=self.dt, max_samples=self.max_samples)
        start = None if self.start is None else _start_point(robot, self.start)
        plan = math.radians(_finite("plan angle", self.plan, "deg"))
        if self.kind == "cycle":
            if self.law == "constant":
                raise ParameterError("the pick-and-place cycle needs a rest-to-rest law "
                                     f"({', '.join(REST_TO_REST_LAWS)}), not 'constant'")
            return pick_and_place_cycle(robot, law=self.law, plan=plan, height=self.cycle_height,
                                        width=self.cycle_width, duration=self.duration, dt=self.dt, start=start,
                                        accel_fraction=self.accel_fraction, max_samples=self.max_samples)
        elevation = math.radians(_finite("elevation angle", self.elevation, "deg"))
        return line(robot, law=self.law, plan=plan, elevation=elevation, speed=self.speed,
                    distance=self.distance, duration=self.duration, dt=self.dt, start=start,
                    accel_fraction=self.accel_fraction, max_samples=self.max_samples)

    @property
    def start_label(self) -> str:
        """``home`` or ``x,y,z`` (m) for tables."""
        return "home" if self.start is None else ",".join(f"{x:g}" for x in self.start)
