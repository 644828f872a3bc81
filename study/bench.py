"""``delta-study bench``: median cost per trajectory sample of each pipeline, measured in one run.

Each pipeline times its own set-up (building the model) apart from its per-sample loop; the figure
reported is the median over repeats of solve_seconds / n_samples. A bare ``numpy.linalg.solve`` of a
66 x 66 system is timed in the same run as the yardstick the simplified model is judged against
(issue: at most 5 times that).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from study.params import Robot
from study.pipelines import run_pipeline
from study.trajectory import Trajectory


def bare_solve_us(n: int = 66, repeats: int = 2000, seed: int = 0) -> float:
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


def bench(robot: Robot, trajectory: Trajectory, pipelines: list[str], repeats: int = 5,
          variants: dict[str, dict[str, str]] | None = None) -> dict:
    """Median us per sample and set-up ms of each pipeline, and the bare-solve yardstick."""
    out: dict[str, dict] = {}
    reference_us = bare_solve_us()
    for name in pipelines:
        per_sample, setup = [], []
        for _ in range(repeats):
            result = run_pipeline(name, robot, trajectory, (variants or {}).get(name))
            per_sample.append(result.us_per_sample)
            setup.append(1e3 * result.setup_seconds)
        out[name] = {"us_per_sample": statistics.median(per_sample), "setup_ms": statistics.median(setup),
                     "repeats": repeats, "n_samples": trajectory.n, "variant": result.variant_label}
    for entry in out.values():
        entry["ratio_to_bare_solve_66"] = entry["us_per_sample"] / reference_us
        if "simplified" in out:
            entry["ratio_to_simplified"] = entry["us_per_sample"] / out["simplified"]["us_per_sample"]
    out["numpy.linalg.solve 66x66"] = {"us_per_sample": reference_us, "note": "bare solve, the yardstick"}
    return out
