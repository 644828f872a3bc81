"""The registry of pipelines: one name -> one module with the same face.

A pipeline module defines

- ``VARIANTS: dict[str, tuple[str, ...]]``: each variant key and its allowed values, the default first;
- ``run(robot, trajectory, variant) -> PipelineResult``;
- ``describe(robot, variant) -> dict``: the model's own counts (bodies, coordinates, joints by kind,
  constraints by category, dof, redundant).

Modules are imported on first use, so a pipeline whose engine is missing fails only when it is asked for.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType

from study.errors import VariantError
from study.loop_closure import check_reachable
from study.params import Robot
from study.result import PipelineResult
from study.trajectory import Trajectory


@dataclass(frozen=True)
class PipelineSpec:
    name: str
    module: str
    summary: str


REGISTRY: dict[str, PipelineSpec] = {spec.name: spec for spec in (
    PipelineSpec("loop-closure", "study.loop_closure", "closed-form inverse kinematics (the reference)"),
    PipelineSpec("simplified", "study.mbs.pipeline",
                 "the paper's simplified absolute-coordinate MBS model, our own solver"),
    PipelineSpec("exudyn", "study.engines.exudyn_delta", "the typical model with connecting rods, in Exudyn"),
    PipelineSpec("mujoco", "study.engines.mujoco_delta", "an MJCF Delta with equality constraints, in MuJoCo"),
)}

REFERENCE = "loop-closure"


def pipeline_names() -> list[str]:
    return list(REGISTRY)


def get_module(name: str) -> ModuleType:
    """The module of pipeline ``name``; VariantError for an unknown name."""
    try:
        spec = REGISTRY[name]
    except KeyError:
        raise VariantError(f"unknown pipeline {name!r}; known: {', '.join(REGISTRY)}") from None
    return importlib.import_module(spec.module)


def parse_variant_args(items: list[str] | None) -> dict[str, str]:
    """``["flarm=spin", "solver=lu"]`` -> dict; VariantError for an item without ``=``."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise VariantError(f"variant must be KEY=VALUE, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def resolve_variant(name: str, overrides: dict[str, str] | None = None) -> dict[str, str]:
    """Defaults of pipeline ``name`` updated with ``overrides``; unknown keys or values are errors."""
    variants: dict[str, tuple[str, ...]] = get_module(name).VARIANTS
    overrides = dict(overrides or {})
    for key, value in overrides.items():
        if key not in variants:
            known = ", ".join(variants) or "none"
            raise VariantError(f"pipeline {name!r} has no variant key {key!r}; known keys: {known}")
        if value not in variants[key]:
            raise VariantError(
                f"pipeline {name!r}: variant {key}={value!r} unknown; allowed: {', '.join(variants[key])}")
    return {key: overrides.get(key, values[0]) for key, values in variants.items()}


def run_pipeline(name: str, robot: Robot, trajectory: Trajectory,
                 variant: dict[str, str] | None = None) -> PipelineResult:
    """Check the path is reachable, resolve the variant, run the pipeline."""
    module = get_module(name)
    resolved = resolve_variant(name, variant)
    check_reachable(robot, trajectory)
    return module.run(robot, trajectory, resolved)


def describe_pipeline(name: str, robot: Robot, variant: dict[str, str] | None = None) -> dict:
    module = get_module(name)
    resolved = resolve_variant(name, variant)
    out = module.describe(robot, resolved)
    out.setdefault("pipeline", name)
    out["variant"] = resolved
    return out
