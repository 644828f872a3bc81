"""``delta-study bench``: cost per trajectory sample of each pipeline, measured in one run.

Method. Every case (a pipeline, or a pipeline with variant overrides, ``simplified:solver=lu``)
is run once untimed first: that run's wall time, including building the model and, for ``solver=block``,
loading or compiling the numba kernels, is reported apart as ``first_run_s``. Then ``repeats`` rounds
run every case once each, the order rotated from round to round, with the bare ``numpy.linalg.solve`` of a
66 x 66 system (the yardstick) timed in every round too, as a loop over as many solves as the path has
samples (the way a pipeline's loop is timed) and as single calls; the smaller of the two is the
yardstick, so that the ratios err against the pipelines. Slow phases of a shared machine fall on all
cases alike. A case's figure is the median over the rounds of solve_seconds / n_samples (the
per-sample loop of the pipeline, model set-up excluded), with the interquartile range of the rounds;
ratios are of medians. BLAS runs one thread (threadpoolctl) for the whole measurement: numbers of a
single-threaded solve, not of two threads fighting over two shared cores. The compile of the block
solver's kernels from an empty cache is measured in a subprocess (``cold_compile``), since in this
process they are usually loaded from numba's on-disk cache. Beyond the price per sample, the same run adds the
sections of ``study.experiments.bench_growth`` (``PARTS``): forward dynamics and the closed loop per simulated
second, memory per sample against the sample limit, and the growth with samples and cases.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from study.blas import one_thread, threads_text
from study.errors import StudyError, VariantError
from study.experiments.cases import PipelineChoice
from study.experiments.design import BENCH_SOLVERS, BENCH_TOPOLOGIES
from study.delta.robot import Robot
from study.pipelines import parse_variant_args, run_pipeline
from study.delta.trajectory import Trajectory

#: Single calls of the bare solve per round for ``median_call_us``: the median is stable to ~1 % at this
#: count (~5 ms per round).
BARE_SOLVE_CALLS = 200

_COLD_COMPILE_SCRIPT = """
import time
start = time.perf_counter()
from study.delta.robot import load_robot
from study.delta.trajectory import straight_line
from study.pipelines import run_pipeline
robot = load_robot()
run_pipeline("simplified", robot, straight_line(robot).head(3), {"solver": "block"})
print(time.perf_counter() - start)
"""


def bare_solve_us(n: int = 66, repeats: int = BARE_SOLVE_CALLS, seed: int = 0) -> float:
    """Median microseconds of one ``numpy.linalg.solve`` of a random well-conditioned n x n system."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) + n * np.eye(n)
    b = rng.standard_normal(n)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        np.linalg.solve(A, b)
        times.append(time.perf_counter() - start)
    return 1e6 * statistics.median(times)


def bare_solve_loop_us(calls: int, n: int = 66, seed: int = 0) -> float:
    """Microseconds per call of ``calls`` back-to-back ``numpy.linalg.solve`` of an n x n system, timed as
    one loop: measured the way a pipeline's per-sample loop is (a loop over the samples, interruptions
    included), so that the ratio compares like with like on a loaded machine (the median of single calls,
    ``bare_solve_us``, leaves the interruptions out)."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) + n * np.eye(n)
    b = rng.standard_normal(n)
    start = time.perf_counter()
    for _ in range(calls):
        np.linalg.solve(A, b)
    return 1e6 * (time.perf_counter() - start) / calls


def cold_compile_seconds() -> float:
    """Wall time of a fresh process that compiles the block solver's kernels from an empty numba cache
    (a temporary NUMBA_CACHE_DIR) and solves three samples: the first run on a fresh clone."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        done = subprocess.run([sys.executable, "-c", _COLD_COMPILE_SCRIPT], env=env, capture_output=True,
                              text=True, check=True)
    return float(done.stdout.strip().splitlines()[-1])


def cases_for(pipelines: list[str], variants: dict[str, dict[str, str]] | None = None):
    """(key, pipeline, overrides) of each case: ``NAME`` or ``NAME:key=value,key=value``; a pipeline of
    ``design.BENCH_SOLVERS`` given bare expands to its default and to each of its listed values of the key
    (the simplified model: each exact solver) that is not the default."""
    from study.pipelines import resolve_variant

    out = []
    for entry in pipelines:
        name, _, spec = entry.partition(":")
        overrides = dict((variants or {}).get(name, {}))
        overrides.update(parse_variant_args([item for item in spec.split(",") if item]))
        resolve_variant(name, overrides)  # unknown pipelines, keys, values: VariantError now
        out.append((entry, name, overrides))
        if name in BENCH_SOLVERS and not spec:
            key, values = BENCH_SOLVERS[name]
            default = resolve_variant(name, overrides)[key]
            out.extend((f"{name}:{key}={v}", name, {**overrides, key: v}) for v in values if v != default)
    keys = [key for key, _, _ in out]
    if len(set(keys)) != len(keys):
        raise VariantError(f"bench cases named twice: {', '.join(sorted(k for k in keys if keys.count(k) > 1))}")
    return out


#: The sections of the bench beyond the per-sample price (``study.experiments.bench_growth``).
PARTS = ("forward", "control", "memory", "growth")


def study_bench(robot: Robot, trajectory: Trajectory, names: list[str] | None = None, repeats: int = 5,
                cold_compile: bool = True, parts=None, max_samples: int | None = None,
                rounds: int | None = None) -> dict:
    """The bench of ``delta-study bench``: kinematics like for like, every case on the robot without its
    mass model (no torques); then, apart under ``"torques"``, the torque pipelines with it (the cost of
    each torque pipeline). ``names`` None: every pipeline and ``design.BENCH_TOPOLOGIES``. ``cold_compile``:
    also time the compiled kernels compiled afresh (``cold_compile_seconds``; the report does not use it).
    ``parts``: the sections of ``PARTS`` to add (``bench_growth``), for the bare pipelines of ``names`` (their
    default variants); None: all of them for the whole bench (``names`` None), none when ``names`` are given.
    ``max_samples``: the sample limit the memory is compared with (default ``trajectory.MAX_SAMPLES``).
    ``rounds``: the timing rounds of every part (None: each part's own; ``bench_growth.bench_parts``)."""
    from dataclasses import replace

    from study.delta.trajectory import MAX_SAMPLES
    from study.experiments.bench_growth import bench_parts
    from study.pipelines import get_spec, pipeline_names

    if not isinstance(repeats, int) or repeats < 1:
        raise StudyError(f"--repeats must be at least 1, got {repeats}")
    if rounds is not None and (not isinstance(rounds, int) or rounds < 1):
        raise StudyError(f"--rounds must be at least 1, got {rounds}")
    parts = list(PARTS if names is None else ()) if parts is None else list(parts)
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        raise StudyError(f"bench part {unknown[0]!r} unknown; known: {', '.join(PARTS)}")
    whole = names is None
    names = list(names or [*pipeline_names(), *BENCH_TOPOLOGIES])
    spec_of = {n: get_spec(PipelineChoice.parse(n).name) for n in names}
    kinematic = [n for n in names if not spec_of[n].needs_inertia]
    out = bench(replace(robot, inertia=None), trajectory, kinematic, repeats=repeats, cold_compile=cold_compile)
    torque = [n for n in names if "tau" in spec_of[n].quantities and not spec_of[n].reference]
    if robot.inertia is not None and torque:
        out["torques"] = bench(robot, trajectory, torque, repeats=repeats, cold_compile=False)
    bare = [n for n in names if ":" not in n and (robot.inertia is not None or not spec_of[n].needs_inertia)]
    out.update(bench_parts(robot, bare, None if whole else sorted({PipelineChoice.parse(n).name for n in names}), parts,
                           MAX_SAMPLES if max_samples is None else max_samples, rounds))
    return out


def _summary(runs: list[float]) -> dict:
    q1, q3 = np.percentile(runs, [25, 75])
    return {"us_per_sample": statistics.median(runs), "iqr_us": float(q3 - q1),
            "quartiles_us": [float(q1), float(q3)], "runs_us": [float(r) for r in runs]}


def bench(robot: Robot, trajectory: Trajectory, pipelines: list[str], repeats: int = 5,
          variants: dict[str, dict[str, str]] | None = None, cold_compile: bool = True) -> dict:
    """Median us per sample (with the interquartile range over ``repeats`` interleaved rounds), the first
    run apart, set-up ms, and the ratios to the bare 66 x 66 solve, to MuJoCo's native step and to the
    simplified pipeline's default, for every case of ``pipelines`` (see ``cases_for``).

    Returns
    -------
    dict
        Case key -> {us_per_sample, iqr_us, quartiles_us, runs_us, setup_ms, first_run_s, repeats,
        n_samples, variant, ratio_to_bare_solve_66, ratio_to_mujoco, ratio_to_simplified}, and
        ``"numpy.linalg.solve 66x66"`` -> the yardstick's us_per_sample and spread, with the BLAS threads.
        The ``simplified:solver=block`` entry adds ``compile`` (first call in this process: seconds and
        whether numba loaded the kernels from its disk cache; ``cold_s``: a fresh process from an empty
        cache).
    """
    cases = cases_for(pipelines, variants)
    out: dict[str, dict] = {}
    resolved: dict[str, dict] = {}
    with one_thread(respect_user=False):
        blas = threads_text()
        for key, name, overrides in cases:
            start = time.perf_counter()
            result = run_pipeline(name, robot, trajectory, overrides)
            out[key] = {"first_run_s": time.perf_counter() - start, "variant": result.variant_label,
                        "n_samples": trajectory.n, "repeats": repeats}
            resolved[key] = result.variant
        per_sample: dict[str, list[float]] = {key: [] for key, _, _ in cases}
        setup: dict[str, list[float]] = {key: [] for key, _, _ in cases}
        bare: list[float] = []
        bare_calls: list[float] = []
        for round_ in range(repeats):
            bare.append(bare_solve_loop_us(trajectory.n))
            bare_calls.append(bare_solve_us())
            shift = round_ % len(cases)
            for key, name, overrides in cases[shift:] + cases[:shift]:
                result = run_pipeline(name, robot, trajectory, overrides)
                per_sample[key].append(result.us_per_sample)
                setup[key].append(1e3 * result.setup_seconds)
    # The yardstick's figure is the faster of its two timings (a loop like a pipeline's, and the median of
    # single calls), so that on a loaded machine the ratios err against the pipelines, not for them.
    reference = _summary(bare)
    reference["loop_us"] = reference["us_per_sample"]
    reference["median_call_us"] = statistics.median(bare_calls)
    reference["us_per_sample"] = min(reference["loop_us"], reference["median_call_us"])
    for key, entry in out.items():
        entry.update(_summary(per_sample[key]))
        entry["setup_ms"] = statistics.median(setup[key])
    for key, entry in out.items():
        entry["ratio_to_bare_solve_66"] = entry["us_per_sample"] / reference["us_per_sample"]
        if "mujoco" in out:
            entry["ratio_to_mujoco"] = entry["us_per_sample"] / out["mujoco"]["us_per_sample"]
        if "simplified" in out:
            entry["ratio_to_simplified"] = entry["us_per_sample"] / out["simplified"]["us_per_sample"]
        if entry["variant"] and resolved[key].get("solver") == "block" and key.startswith("simplified"):
            from study.pipelines.simplified import compiled

            entry["compile"] = dict(compiled.FIRST_CALL or {})
            if cold_compile:
                entry["compile"]["cold_s"] = cold_compile_seconds()
    out["numpy.linalg.solve 66x66"] = {
        **reference, "blas_threads": blas,
        "note": f"bare solve, the yardstick: the smaller of loop_us (a loop of n_samples = {trajectory.n} "
                f"solves per round, timed like a pipeline's per-sample loop, median of the rounds; runs_us "
                f"and the quartiles are its rounds) and median_call_us (median of {BARE_SOLVE_CALLS} single "
                f"calls per round, median of the rounds)"}
    return out
