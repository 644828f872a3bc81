"""The robot: one frozen dataclass read from ``models/*.toml`` and validated once.

Conventions (also in ``models/README.md``): base frame at the centre of the plane of the three arm
revolute joints, z up. Chain i lies at plan angle ``alpha_i``; ``e_r = (cos a, sin a, 0)``,
``e_t = (-sin a, cos a, 0)``. The arm angle ``theta_i`` is measured below the base plane (positive
down): arm tip ``b_i = a_i + L (cos theta_i e_r - sin theta_i e_z)`` with ``a_i = R e_r``. The two
forearms of a chain are ``Lr`` apart: ``b_ij = b_i +/- (Lr/2) e_t`` and
``c_ij = P + r (cos(alpha_i +/- delta), sin(alpha_i +/- delta), 0)``, ``sin delta = (Lr/2)/r``
(j = 1 takes the + sign).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from study.errors import ParameterError
from study.paths import DEFAULT_ROBOT

LENGTH_KEYS = ("R", "r", "L", "Lf", "Lr", "d1", "d2")
_LENGTH_UNITS = {"m": 1.0, "mm": 1e-3}
_ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
E_Z = np.array([0.0, 0.0, 1.0])
# Sane bounds on every length (m). Real Delta robots span millimetres to a few metres; outside
# [0.1 mm, 100 m] a value is a unit slip or a typo, and bounding it keeps every square and sum of squares
# the geometry forms (|P|^2, Lf^2 ~ 1e4 m^2 at most) far from overflow (lengths of 1e308 overflowed).
LENGTH_MIN = 1e-4
LENGTH_MAX = 100.0
# Chain plan angles (rad): any angle can be written within one turn, so a magnitude beyond two turns is a
# slip (degrees labelled rad: 150 "rad"), refused rather than silently reduced modulo 2 pi.
ANGLE_MAX = 4.0 * math.pi
# The shipped robot file is about 2 kB; a "robot file" above 1 MiB is a wrong path (or /dev/zero, which
# grew to gigabytes), refused before it is read.
ROBOT_FILE_MAX_BYTES = 1 << 20

#: Keys of the optional ``[inertia]`` section, each with the units it accepts (scale to SI).
INERTIA_UNITS: dict[str, dict[str, float]] = {
    "gravity": {"m/s^2": 1.0},
    "arm_mass": {"kg": 1.0},
    "arm_com": {"m": 1.0, "mm": 1e-3},
    "arm_inertia": {"kg m^2": 1.0},
    "forearm_mass": {"kg": 1.0},
    "rod_mass": {"kg": 1.0},
    "platform_mass": {"kg": 1.0},
}


#: Largest accepted value per mass-model key (SI): with masses up to 1e6 kg (a thousand times a heavy
#: industrial payload) and gravity up to 1e3 m/s^2 (about 100 g), every weight m g stays below 1e9 N, ten
#: times under MuJoCo's mjMAXVAL = 1e10 (beyond it its checks call a value "huge" and reset the
#: simulation) and far from floating-point overflow (a payload of 1e308 kg gave -inf torques).
INERTIA_MAX: dict[str, float] = {"gravity": 1e3, "arm_mass": 1e6, "arm_inertia": 1e6, "forearm_mass": 1e6,
                                 "rod_mass": 1e6, "platform_mass": 1e6}


@dataclass(frozen=True)
class Inertia:
    """The study's mass model of the Delta, SI units; frictionless joints.

    Attributes
    ----------
    gravity : float
        Magnitude of gravity, acting along -z (m/s^2).
    arm_mass : float
        Mass of each arm (kg).
    arm_com : float
        Distance of the arm's centre of mass from its revolute joint, along the arm (m).
    arm_inertia : float
        Moment of inertia of the arm about its revolute axis, motor and gear included (kg m^2); at least
        ``arm_mass * arm_com**2`` (parallel-axis theorem).
    forearm_mass : float
        Each of the six forearms, a uniform slender rod: transverse inertia m Lf^2 / 12 about its middle,
        none about its own axis (kg).
    rod_mass : float
        Each of the six connecting rods of the typical model, a uniform slender rod between the two
        forearms of its chain (kg).
    platform_mass : float
        Platform with its payload, a point mass at P (the platform does not rotate) (kg).
    source : str
        Where the numbers come from.
    """

    gravity: float
    arm_mass: float
    arm_com: float
    arm_inertia: float
    forearm_mass: float
    rod_mass: float
    platform_mass: float
    source: str = ""

    def __post_init__(self) -> None:
        check_inertia(self)


#: Keys of the optional ``[motors]`` section (the actuators as seen at the arm, gear included), with the
#: units each accepts (scale to SI).
MOTOR_UNITS: dict[str, dict[str, float]] = {
    "peak_torque": {"N m": 1.0},
    "rms_torque": {"N m": 1.0},
    "top_speed": {"rad/s": 1.0, "rpm": 2.0 * math.pi / 60.0, "deg/s": math.pi / 180.0},
}


@dataclass(frozen=True)
class Motors:
    """The actuators of the arms, at the arm (gearbox included), SI units.

    Attributes
    ----------
    peak_torque : float
        Largest |tau| the drive delivers for a short time (N m).
    rms_torque : float
        Rated continuous torque: the largest RMS torque over a repeated cycle (N m), the thermal limit.
    top_speed : float
        Largest |omega| of the arm (rad/s).
    source : str
    """

    peak_torque: float
    rms_torque: float
    top_speed: float
    source: str = ""

    def __post_init__(self) -> None:
        for key in MOTOR_UNITS:
            value = getattr(self, key)
            if not _is_number(value) or not math.isfinite(value) or value <= 0.0:
                raise ParameterError(f"motor parameter {key} must be a positive finite number in "
                                     f"{next(iter(MOTOR_UNITS[key]))}, got {value!r}")
        if self.rms_torque > self.peak_torque:
            raise ParameterError(f"motor rms_torque {self.rms_torque:g} N m exceeds peak_torque "
                                 f"{self.peak_torque:g} N m")


@dataclass(frozen=True)
class Robot:
    """Geometry of a symmetric Delta robot with paired forearms, SI units.

    Attributes
    ----------
    name : str
    R, r, L, Lf, Lr, d1, d2 : float
        Base radius, platform radius, arm, forearm, connecting rod, and the distances from the upper
        spherical joint b_ij to the rod joints s_ij and t_ij along the forearm (m).
    alpha : tuple of 3 floats
        Plan angles of the chains (rad).
    source : str
        Where the numbers come from.
    inertia : Inertia or None
        The mass model (section ``[inertia]`` of the robot file); None for a kinematics-only robot.
    motors : Motors or None
        The arms' actuators (optional section ``[motors]``); None when the file names none.
    """

    name: str
    R: float
    r: float
    L: float
    Lf: float
    Lr: float
    d1: float
    d2: float
    alpha: tuple[float, float, float]
    source: str = ""
    inertia: Inertia | None = None
    motors: Motors | None = None

    def __post_init__(self) -> None:
        check_robot(self)

    # ---- derived geometry (cheap; computed on demand) ----
    @property
    def delta(self) -> float:
        """Half the angle subtended at the platform centre by the two lower joints of a chain (rad)."""
        return math.asin(0.5 * self.Lr / self.r)

    @property
    def r_eff(self) -> float:
        """Radial distance of the chain's lower-joint midpoint from the platform centre, r cos(delta) (m)."""
        return self.r * math.cos(self.delta)

    @property
    def e_r(self) -> np.ndarray:
        """Radial unit vectors of the chains, shape (3, 3): row i is e_r of chain i+1."""
        a = np.asarray(self.alpha)
        return np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1)

    @property
    def e_t(self) -> np.ndarray:
        """Tangential unit vectors (the arm joint axes), shape (3, 3)."""
        a = np.asarray(self.alpha)
        return np.stack([-np.sin(a), np.cos(a), np.zeros(3)], axis=1)

    @property
    def a(self) -> np.ndarray:
        """Arm revolute joint positions a_i = R e_r, shape (3, 3) (m)."""
        return self.R * self.e_r

    @property
    def home(self) -> np.ndarray:
        """Platform centre P at home (all theta_i = 0), shape (3,) (m)."""
        horizontal = self.R + self.L - self.r_eff
        return np.array([0.0, 0.0, -math.sqrt(self.Lf**2 - horizontal**2)])

    def arm_tips(self, theta: np.ndarray) -> np.ndarray:
        """Arm tips b_i for arm angles ``theta`` (3,) rad, shape (3, 3) (m)."""
        theta = np.asarray(theta, dtype=float)
        return self.a + self.L * (np.cos(theta)[:, None] * self.e_r - np.sin(theta)[:, None] * E_Z)

    def upper_joints(self, theta: np.ndarray) -> np.ndarray:
        """Upper spherical joints b_ij, shape (3, 2, 3): [chain, j, xyz] (m)."""
        b = self.arm_tips(theta)
        half = 0.5 * self.Lr * self.e_t
        return np.stack([b + half, b - half], axis=1)

    def lower_joint_offsets(self) -> np.ndarray:
        """Lower spherical joints relative to P, c_ij - P, shape (3, 2, 3) (m); all on the circle r."""
        half = 0.5 * self.Lr * self.e_t
        mid = self.r_eff * self.e_r
        return np.stack([mid + half, mid - half], axis=1)

    def lower_joints(self, P: np.ndarray) -> np.ndarray:
        """Lower spherical joints c_ij for platform centre ``P`` (3,), shape (3, 2, 3) (m)."""
        return np.asarray(P, dtype=float) + self.lower_joint_offsets()

    def to_dict(self) -> dict:
        """Plain dict for manifests (SI units, alpha in rad)."""
        d = asdict(self)  # the nested Inertia becomes a plain dict (or stays None)
        d["alpha"] = list(self.alpha)
        if d["motors"] is None:  # a robot without motors keeps the dict (and the case keys) it had before
            del d["motors"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Robot":
        """The robot a manifest recorded (``to_dict``'s inverse), validated again."""
        d = dict(d)
        inertia = d.pop("inertia", None)
        motors = d.pop("motors", None)
        return cls(**{**d, "alpha": tuple(d["alpha"]),
                      "inertia": Inertia(**inertia) if inertia is not None else None,
                      "motors": Motors(**motors) if motors is not None else None})


def check_inertia(inertia: Inertia) -> None:
    """Raise ParameterError, naming the value, if the mass model is not physical."""
    for key in INERTIA_UNITS:
        value = getattr(inertia, key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or value < 0.0:
            raise ParameterError(
                f"inertia parameter {key} must be a finite number >= 0 in {next(iter(INERTIA_UNITS[key]))}, "
                f"got {value!r}")
        if key in INERTIA_MAX and value > INERTIA_MAX[key]:
            unit = next(iter(INERTIA_UNITS[key]))
            raise ParameterError(f"inertia parameter {key} = {value!r} {unit} is above {INERTIA_MAX[key]:g} {unit}: "
                                 f"the study keeps every weight m g below 1e9 N (MuJoCo calls values above 1e10 huge)")
    # Parallel-axis theorem: the inertia about the joint axis is at least that of the point mass at the
    # centre of mass; less would be a negative inertia about the centre of mass.
    if inertia.arm_inertia < inertia.arm_mass * inertia.arm_com**2:
        raise ParameterError(
            f"inertia parameter arm_inertia = {inertia.arm_inertia!r} kg m^2 is below arm_mass * arm_com^2 = "
            f"{inertia.arm_mass * inertia.arm_com**2:.6g} kg m^2 (parallel-axis theorem)")


def with_payload(robot: Robot, kg: float) -> Robot:
    """The same robot carrying ``kg`` more on its platform (the command line's ``--payload``).

    Raises
    ------
    ParameterError
        A negative or non-finite payload, or a robot without a mass model.
    """
    if isinstance(kg, bool) or not isinstance(kg, (int, float)) or not math.isfinite(kg) or kg < 0.0:
        raise ParameterError(f"payload must be a finite mass >= 0 in kg, got {kg!r}")
    if robot.inertia is None:
        raise ParameterError(f"robot {robot.name!r} has no [inertia] section: a payload needs the mass model")
    inertia = replace(robot.inertia, platform_mass=robot.inertia.platform_mass + float(kg))
    return replace(robot, inertia=inertia)


def _is_number(value) -> bool:
    """A real number: int or float, not a bool (True is an int in Python, and ran as 1 m)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_robot(robot: Robot) -> None:
    """Raise ParameterError, naming the value, if the geometry cannot form a Delta robot."""
    for key in LENGTH_KEYS:
        value = getattr(robot, key)
        if not _is_number(value) or not math.isfinite(value) or value <= 0.0:
            raise ParameterError(f"robot parameter {key} must be a positive length in m, got {value!r}")
        if not LENGTH_MIN <= value <= LENGTH_MAX:
            raise ParameterError(f"robot parameter {key} = {value!r} m is outside the accepted range "
                                 f"[{LENGTH_MIN:g}, {LENGTH_MAX:g}] m (a unit slip?)")
    alpha = robot.alpha
    if (not isinstance(alpha, (tuple, list)) or len(alpha) != 3
            or not all(_is_number(a) and math.isfinite(a) for a in alpha)):
        raise ParameterError(f"robot parameter alpha must be three finite angles, got {_short(alpha)}")
    if max(abs(a) for a in alpha) > ANGLE_MAX:
        raise ParameterError(f"robot parameter alpha = {alpha!r} rad has an angle beyond two turns "
                             f"(|alpha| <= {ANGLE_MAX:.4g} rad); degrees given as rad?")
    if robot.Lr >= 2.0 * robot.r:
        raise ParameterError(
            f"connecting rod Lr = {robot.Lr} m does not fit on the platform circle of radius r = {robot.r} m "
            "(need Lr < 2 r)")
    if not robot.d1 < robot.d2 < robot.Lf:
        raise ParameterError(
            f"rod joints must lie on the forearm in order: need d1 < d2 < Lf, got d1 = {robot.d1}, "
            f"d2 = {robot.d2}, Lf = {robot.Lf} m")
    horizontal = robot.R + robot.L - robot.r_eff
    if horizontal <= 0.0 or horizontal >= robot.Lf:
        raise ParameterError(
            f"the platform cannot reach home (all theta = 0): horizontal gap R + L - r cos(delta) = "
            f"{horizontal:.6g} m must lie in (0, Lf = {robot.Lf} m)")
    a = np.sort(np.mod(np.asarray(robot.alpha), 2 * math.pi))
    if np.min(np.diff(np.append(a, a[0] + 2 * math.pi))) < 1e-6:
        raise ParameterError(f"chain angles must be distinct, got {robot.alpha!r}")


def _quantity(table: dict, key: str, units: dict[str, float], path: Path):
    """``table[key]`` = ``{ value = ..., unit = ... }`` in SI: a float, or a tuple of floats for a list.

    The value must be a TOML number (integer or float; not a bool, not a string) or a list of numbers,
    finite; the unit a string among ``units``. Anything else is a ParameterError naming the key.
    """
    try:
        entry = table[key]
    except KeyError:
        raise ParameterError(f"{path}: missing key {key!r}") from None
    if not isinstance(entry, dict) or "value" not in entry or "unit" not in entry:
        raise ParameterError(f"{path}: {key} must be a table {{ value = ..., unit = ... }}, got {_short(entry)}")
    unit = entry["unit"]
    if not isinstance(unit, str) or unit not in units:  # a list or table unit is unhashable: check type first
        raise ParameterError(f"{path}: {key} has unit {_short(unit)}; expected one of {sorted(units)}")
    value = entry["value"]
    scale = units[unit]
    numbers = value if isinstance(value, list) else [value]
    for number in numbers:
        if not _is_number(number):
            raise ParameterError(f"{path}: {key} value must be a number (not a {type(number).__name__}), "
                                 f"got {_short(value)}")
        if not math.isfinite(number):
            raise ParameterError(f"{path}: {key} value must be finite, got {_short(value)}")
    converted = tuple(float(v) * scale for v in numbers)
    return converted if isinstance(value, list) else converted[0]


def _read_robot_text(path: Path) -> str:
    """The text of a robot file: a regular file of at most ROBOT_FILE_MAX_BYTES, UTF-8."""
    from study.io import read_bounded_text
    return read_bounded_text(path, "robot file", ROBOT_FILE_MAX_BYTES)


def _short(value, limit: int = 80) -> str:
    """``repr(value)`` cut to ``limit`` characters, so that a huge entry still gives a short error line."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _section_values(doc: dict, name: str, units: dict, path: Path) -> dict | None:
    """The optional section ``[name]`` of a robot file as {key: one number in SI} (None when the file has
    none); every key a table {value, unit}, a missing unit or a list an error naming the key."""
    if name not in doc:
        return None
    table = doc[name]
    if not isinstance(table, dict):
        raise ParameterError(f"{path}: [{name}] must be a table, got {_short(table)}")
    values = {key: _quantity(table, key, unit, path) for key, unit in units.items()}
    for key, value in values.items():
        if isinstance(value, tuple):
            raise ParameterError(f"{path}: {name}.{key} must be one number, got a list")
    return {"source": str(table.get("source", path)), **values}


def _load_inertia(doc: dict, path: Path) -> Inertia | None:
    """The optional ``[inertia]`` section as an Inertia (None when the file has none)."""
    values = _section_values(doc, "inertia", INERTIA_UNITS, path)
    return None if values is None else Inertia(**values)


def _load_motors(doc: dict, path: Path) -> Motors | None:
    """The optional ``[motors]`` section as Motors (None when the file has none)."""
    values = _section_values(doc, "motors", MOTOR_UNITS, path)
    if values is None:
        return None
    try:
        return Motors(**values)
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from None


def load_robot(path: str | Path | None = None) -> Robot:
    """Read and validate a robot parameter file (TOML, see ``models/d3s800.toml``).

    Raises
    ------
    ParameterError
        Missing file or key, wrong unit, or a geometry that cannot form the robot.
    """
    path = Path(path) if path is not None else DEFAULT_ROBOT
    text = _read_robot_text(path)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:  # tomllib parses nested arrays recursively
        raise ParameterError(f"{path}: not valid TOML (nested too deeply)") from None
    for section in ("robot", "lengths", "chains"):
        if section not in doc:
            raise ParameterError(f"{path}: missing section [{section}]")
        if not isinstance(doc[section], dict):
            raise ParameterError(f"{path}: [{section}] must be a table, got {_short(doc[section])}")
    lengths = {k: _quantity(doc["lengths"], k, _LENGTH_UNITS, path) for k in LENGTH_KEYS}
    for key, value in lengths.items():
        if isinstance(value, tuple):
            raise ParameterError(f"{path}: lengths.{key} must be one number, got a list")
    alpha = _quantity(doc["chains"], "alpha", _ANGLE_UNITS, path)
    if not isinstance(alpha, tuple) or len(alpha) != 3:
        raise ParameterError(f"{path}: chains.alpha must list three angles")
    for key in ("name", "source"):
        if not isinstance(doc["robot"].get(key, ""), str):
            raise ParameterError(f"{path}: robot.{key} must be a string, got {_short(doc['robot'][key])}")
    inertia = _load_inertia(doc, path)  # its errors name the file already
    motors = _load_motors(doc, path)
    try:
        return Robot(name=doc["robot"].get("name", path.stem), alpha=alpha,
                     source=doc["robot"].get("source", str(path)), inertia=inertia, motors=motors, **lengths)
    except ParameterError as exc:  # the geometry check names the value; add the file it came from
        raise ParameterError(f"{path}: {exc}") from None
