"""Cases: one pipeline with one resolved variant on one path of one robot, and their columns in the tables.

A case's identity columns are named once here (``CASE_KEY``); the variant is written twice over, as its
canonical text (``variant``: keys sorted, ``k=v`` joined by spaces, for people and for equality) and as one
column per key (``v_<key>``, empty where the pipeline has no such key, for every decision a module makes).
No module decides anything by searching the text of a label.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field

from study.errors import StudyError, VariantError
from study.io import VARIANT_PREFIX
from study.delta.robot import Robot
from study.pipelines import get_spec, parse_variant_args
from study.pipelines.result import variant_label
from study.delta.trajectory import CSV_MAX_BYTES, PathSpec, Trajectory, read_csv_samples
from study.io import read_bounded_bytes

#: The columns that identify a case (with ``chain``, a row of metrics.csv).
CASE_KEY = ("robot", "pipeline", "variant", "path", "payload")
#: The path's parameters as separate columns (NaN or empty where a kind of path has no such parameter).
PATH_COLUMNS = ("path_kind", "law", "plan", "elevation", "speed", "distance", "duration", "dt", "start")
#: Chains per case: every per-chain table has this many rows per case.
N_CHAINS = 3


def variant_column(key: str) -> str:
    return VARIANT_PREFIX + key


def variant_columns(frame_columns) -> list[str]:
    return sorted(c for c in frame_columns if c.startswith(VARIANT_PREFIX))


def parse_variants(items: list[str] | None, where: str = "--variant") -> dict[str, str]:
    """``KEY=VALUE`` items as a dict (``parse_variant_args``), a key given twice refused in one line naming
    it (the last one silently won)."""
    out = parse_variant_args(items)
    keys = [item.partition("=")[0].strip() for item in items or []]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise VariantError(f"variant key {twice[0]!r} is given twice in {where}")
    return out


def row_variant(row, columns, suffix: str = "") -> dict[str, str]:
    """The variant a table row's ``v_<key>{suffix}`` columns among ``columns`` give (empty values: keys the
    row's pipeline does not have)."""
    out = {}
    for c in columns:
        if c.startswith(VARIANT_PREFIX) and c.endswith(suffix):
            value = row[c]
            if isinstance(value, str) and value != "":
                out[c[len(VARIANT_PREFIX):len(c) - len(suffix)]] = value
    return out


@dataclass(frozen=True)
class PipelineChoice:
    """A pipeline and its variant overrides, e.g. ``simplified:flarm=azimuth,solver=lstsq``."""

    name: str
    overrides: tuple[tuple[str, str], ...] = ()

    @classmethod
    def parse(cls, text: str) -> "PipelineChoice":
        name, _, rest = text.partition(":")
        overrides = parse_variants([item for item in rest.split(",") if item], f"pipeline {text!r}") if rest else {}
        return cls(name.strip(), tuple(sorted(overrides.items())))

    def resolved(self) -> dict[str, str]:
        return get_spec(self.name).resolve(dict(self.overrides))

    @property
    def label(self) -> str:
        """The short label of the choice's resolved variant (as in the tables' ``label`` column)."""
        return get_spec(self.name).short_label(self.resolved())

    def __str__(self) -> str:
        return self.name + (":" + ",".join(f"{k}={v}" for k, v in self.overrides) if self.overrides else "")


def _g(x: float) -> str:
    return f"{x:.12g}"


def path_fields(path: PathSpec) -> dict:
    """The parameters that define ``path``, by kind (the others are not part of it), in a fixed order:
    kind, law, direction, the kind's own parameters, then duration, dt and start."""
    if path.kind == "csv":
        fields = {"path_kind": path.kind, "csv": path.csv}
    elif path.kind == "cycle":
        fields = {"path_kind": path.kind, "law": path.law, "plan": path.plan, "cycle_height": path.cycle_height,
                  "cycle_width": path.cycle_width}
    else:
        fields = {"path_kind": path.kind, "law": path.law, "plan": path.plan, "elevation": path.elevation}
        if path.law == "constant":
            fields["speed"] = path.speed
        else:
            fields["distance"] = path.distance
            if path.law == "trapezoid":
                fields["accel_fraction"] = path.accel_fraction
    fields.update(duration=path.duration, dt=path.dt,
                  start="home" if path.start is None else ",".join(_g(x) for x in path.start))
    return fields


def path_label(path: PathSpec) -> str:
    """Canonical text of a path: ``line constant plan=45 elevation=45 speed=0.8 duration=0.25 dt=0.001
    start=home`` (its defining parameters in a fixed order)."""
    fields = path_fields(path)
    head = [fields["path_kind"]] + ([fields["law"]] if "law" in fields else [])
    rest = [f"{k}={_g(v) if isinstance(v, float) else v}" for k, v in fields.items()
            if k not in ("path_kind", "law")]
    return " ".join(head + rest)


def path_columns(path: PathSpec) -> dict:
    """The ``PATH_COLUMNS`` of a path: its parameters, NaN (numbers) or empty (text) where it has none."""
    fields = path_fields(path)
    out = {}
    for column in PATH_COLUMNS:
        text = column in ("path_kind", "law", "start")
        out[column] = fields.get(column, "" if text else math.nan)
    return out


@dataclass(frozen=True)
class Case:
    """One (robot, pipeline, resolved variant, path, payload).

    ``payload`` (kg) is added to the platform's mass for the torque pipelines.
    """

    pipeline: str
    variant: tuple[tuple[str, str], ...]
    path: PathSpec = field(default_factory=PathSpec)
    robot: str = ""
    payload: float = 0.0

    @property
    def variant_label(self) -> str:
        return variant_label(dict(self.variant))

    @property
    def label(self) -> str:
        return get_spec(self.pipeline).short_label(dict(self.variant))

    def columns(self) -> dict:
        """The case's columns in every table: ``CASE_KEY``, ``label``, ``v_*`` and ``PATH_COLUMNS``."""
        return {"label": self.label, "robot": self.robot, "pipeline": self.pipeline,
                "variant": self.variant_label, "path": path_label(self.path), "payload": self.payload,
                **{variant_column(k): v for k, v in self.variant}, **path_columns(self.path)}

    def key(self, robot: Robot, fingerprint: str) -> str:
        """Hash of the case, the robot's parameters and ``fingerprint`` (the code and packages the case
        runs: ``study.experiments.sweep.code_fingerprint``); a CSV path's content is hashed too."""
        payload = {"case": asdict(self), "robot": robot.to_dict(), "code": fingerprint}
        if self.path.kind == "csv":
            # read as the path itself reads it: a regular file of bounded size (a FIFO hung the sweep here,
            # /dev/zero grew to gigabytes)
            data = read_bounded_bytes(self.path.csv, "CSV path file", CSV_MAX_BYTES)
            payload["csv_sha256"] = hashlib.sha256(data).hexdigest()
        return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:20]

    def trajectory(self, robot: Robot) -> Trajectory:
        return self.path.trajectory(robot)


def check_path_file(path: PathSpec) -> None:
    """A CSV path's file is a regular file of bounded size whose samples parse (a one-line ParameterError
    otherwise), checked once before a sweep makes anything; other kinds of path have no file."""
    if path.kind == "csv":
        if not path.csv:
            raise StudyError("a csv path needs a file: --path csv:FILE")
        read_csv_samples(path.csv)


#: Most cases one sweep may hold unless the caller raises the limit (``--max-cases``): the report's study
#: is ~2e3 cases; a grid 10x larger is a day of work on 2 cores, more is almost surely a typing error.
MAX_CASES = 20_000


def check_case_count(sizes: dict[str, int], max_cases: int = MAX_CASES) -> int:
    """The number of cases of a grid (the product of its axes' ``sizes``, e.g. ``{"plans": 72, ...}``),
    refused in one line above ``max_cases`` before anything of the grid is built (a grid of 1e8 paths was
    built first and grew to gigabytes)."""
    n = math.prod(sizes.values())
    if n > max_cases:
        axes = " x ".join(f"{size} {name}" for name, size in sizes.items())
        raise StudyError(f"the sweep would have {n} cases ({axes}), more than the limit {max_cases} "
                         "(raise it with --max-cases if you mean it)")
    return n


def build_cases(choices: list[PipelineChoice], paths: list[PathSpec], robots: list[str] | tuple[str, ...] = ("",),
                payloads: tuple[float, ...] = (0.0,), max_cases: int = MAX_CASES) -> list[Case]:
    """Every choice on every path, robot and payload; variants are resolved (and so validated) and the
    size checked here, before any work is done."""
    if not (choices and paths and robots and payloads):
        raise StudyError("no cases: give at least one pipeline, path, robot and payload")
    check_case_count({"pipelines": len(choices), "paths": len(paths), "robots": len(robots),
                      "payloads": len(payloads)}, max_cases)
    cases = []
    for choice in choices:
        variant = tuple(sorted(choice.resolved().items()))
        for robot in robots:
            for payload in payloads:
                for path in paths:
                    cases.append(Case(choice.name, variant, path, robot, float(payload)))
    return list(dict.fromkeys(cases))


def line_paths(plans: list[float], elevations: list[float], **fields) -> list[PathSpec]:
    """Straight lines in every (elevation, plan) direction (deg), the other PathSpec fields as given."""
    return [PathSpec(plan=plan, elevation=elevation, **fields) for elevation in elevations for plan in plans]


#: Most values one range on the command line may expand to (a grid of 1e4 angles is already 0.036 deg).
MAX_RANGE_POINTS = 10_000


def parse_range(text: str, name: str = "angles") -> list[float]:
    """``START:STOP:STEP``, STOP inclusive when it falls on the grid; or a single number; or a comma-separated
    list. Non-finite values and ranges of more than ``MAX_RANGE_POINTS`` values are refused in one line."""
    try:
        if "_" in text:  # Python's float reads digit groups ("1_0" is 10): no one means that here
            raise ValueError
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if not all(math.isfinite(x) for x in (start, stop, step)) or step <= 0 or stop < start:
                raise ValueError
            count = (stop - start) / step
            if not math.isfinite(count) or count + 1 > MAX_RANGE_POINTS:
                raise StudyError(f"{name} {text!r} expands to more than {MAX_RANGE_POINTS} values")
            n = int(math.floor(count + 1e-9))
            return [round(start + k * step, 10) for k in range(n + 1)]
        values = [float(x) for x in text.split(",") if x.strip()]
        if not values or not all(math.isfinite(v) for v in values) or len(values) > MAX_RANGE_POINTS:
            raise ValueError
        return values
    except ValueError:
        raise StudyError(f"{name} must be START:STOP:STEP (finite, STEP > 0, STOP >= START) or a list of "
                         f"finite numbers, got {text!r}") from None
