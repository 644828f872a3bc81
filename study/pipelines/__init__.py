"""The registry of pipelines: one name -> one ``PipelineSpec`` (``study.pipelines.spec``), exported as ``SPEC`` by the
pipeline's own module.

Built-in pipelines are listed by module and imported on first use, so a pipeline whose engine is missing
fails only when it is asked for. ``register(spec)`` adds one more (a user's own pipeline, or a test's).
Pipelines never import this module: they receive a resolved variant and their options through the one face
``run_pipeline(name, robot, trajectory, variant, options)``.
"""

from __future__ import annotations

import importlib
import json

import numpy as np

from study.delta import kinematics
from study.errors import VariantError
from study.delta.kinematics import PathConditioning, check_reachable
from study.memo import Recent
from study.delta.robot import Robot
from study.pipelines.result import PipelineResult
from study.pipelines.spec import PipelineSpec
from study.delta.trajectory import Trajectory

#: Built-in pipelines: name -> module exporting ``SPEC`` (the order is the study's display order).
BUILTIN = {
    "loop-closure": "study.pipelines.loop_closure",
    "simplified": "study.pipelines.simplified.pipeline",
    "exudyn": "study.pipelines.exudyn.pipeline",
    "mujoco": "study.pipelines.mujoco.pipeline",
    "lumped-mass": "study.pipelines.lumped_mass",
    "pinocchio": "study.pipelines.pinocchio.pipeline",
}

#: The reference every other pipeline is measured against.
REFERENCE = "loop-closure"

_REGISTERED: dict[str, PipelineSpec] = {}


def register(spec: PipelineSpec) -> PipelineSpec:
    """Add a pipeline (or replace a registered one of the same name); returns ``spec``."""
    if spec.name in BUILTIN:
        raise VariantError(f"pipeline name {spec.name!r} is a built-in pipeline")
    _REGISTERED[spec.name] = spec
    return spec


def unregister(name: str) -> None:
    _REGISTERED.pop(name, None)


def pipeline_names() -> list[str]:
    return [*BUILTIN, *_REGISTERED]


def study_packages() -> tuple[str, ...]:
    """What a result of the study depends on: the core packages, matplotlib (figures) and every registered
    pipeline's engines (for ``study.provenance.provenance``)."""
    from study.provenance import CORE_PACKAGES

    engines = [p for name in pipeline_names() for p in get_spec(name).packages]
    return tuple(dict.fromkeys([*CORE_PACKAGES, "matplotlib", *engines]))


def get_spec(name: str) -> PipelineSpec:
    """The spec of pipeline ``name``; VariantError for an unknown name."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    try:
        module = BUILTIN[name]
    except KeyError:
        raise VariantError(f"unknown pipeline {name!r}; known: {', '.join(pipeline_names())}") from None
    return importlib.import_module(module).SPEC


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
    return get_spec(name).resolve(overrides)


def run_pipeline(name: str, robot: Robot, trajectory: Trajectory, variant: dict[str, str] | None = None,
                 options=None) -> PipelineResult:
    """Check the path is reachable, resolve the variant, run the pipeline with ``options`` (its own options
    object; None for its defaults).

    The status rule's common part: a path whose velocity problem is worse conditioned than
    ``kinematics.COND_LIMIT`` is refused (UnreachableError) for every pipeline, and one above
    ``kinematics.COND_FLAG`` gives every pipeline but the closed-form reference the status
    ``ill-conditioned`` (when it would otherwise say ``ok``): beyond it no pipeline's stated accuracy was
    measured to hold. The per-sample condition is in ``extra["path_cond"]``.
    """
    spec = get_spec(name)
    resolved = spec.resolve(variant)
    conditioning = _conditioning(robot, trajectory)
    result = spec.run(robot, trajectory, resolved, options)
    result.extra.setdefault("path_cond", conditioning.cond.copy())
    _refuse_non_finite_ok(result)
    if conditioning.flagged and not spec.reference and result.status == "ok":
        result.status = "ill-conditioned"
        result.message = "; ".join(m for m in (result.message, conditioning.message) if m)
    return result


#: The conditioning of the last few paths checked (``_conditioning``): every pipeline of a sweep's path,
#: the reference first, runs on the same trajectory, and ``check_reachable`` costs ~2 ms a 251-sample path.
_CONDITIONING = Recent(8)


def _conditioning(robot: Robot, trajectory: Trajectory) -> PathConditioning:
    """``check_reachable(robot, trajectory)``, remembered by the content of what it reads (the robot's
    parameters, the samples' times, positions and velocities, the limits): a refusal is raised anew each
    time (nothing is remembered of it)."""
    key = (json.dumps(robot.to_dict(), sort_keys=True, default=str), kinematics.COND_LIMIT, kinematics.COND_FLAG,
           *((a.shape, a.tobytes()) for a in map(np.ascontiguousarray, (trajectory.t, trajectory.position,
                                                                        trajectory.velocity))))
    return _CONDITIONING.get(key, lambda: check_reachable(robot, trajectory))


def forget_conditioning() -> None:
    """Forget the remembered paths' conditioning (``_conditioning``): the next run of any path checks it
    anew, as a path run alone would (the bench's measures of one run)."""
    _CONDITIONING.clear()


def _refuse_non_finite_ok(result: PipelineResult) -> None:
    """No result says ``ok`` with a non-finite number: a NaN or infinity in a quantity it returns (theta,
    omega, alpha, tau, the platform) turns the status into ``non-finite`` with one line naming the first."""
    if result.status != "ok":
        return
    for name in ("theta", "omega", "alpha", "tau", "platform"):
        values = getattr(result, name)
        if values is None:
            continue
        bad = ~np.isfinite(np.asarray(values, dtype=float))
        if bad.any():
            k, i = np.argwhere(bad.reshape(len(bad), -1))[0]
            where = f"coordinate {'xyz'[i]}" if name == "platform" else f"chain {i + 1}"
            result.status = "non-finite"
            result.message = (f"{result.pipeline}: non-finite {name} ({values[k].reshape(-1)[i]!r}) on {where} "
                              f"at t = {result.t[k]:.4f} s")
            return


def describe_pipeline(name: str, robot: Robot, variant: dict[str, str] | None = None) -> dict:
    spec = get_spec(name)
    resolved = spec.resolve(variant)
    if spec.describe is None:
        return {"pipeline": name, "variant": resolved, "note": "this pipeline describes no model"}
    out = spec.describe(robot, resolved)
    out.setdefault("pipeline", name)
    out["variant"] = resolved
    return out
