"""``delta-study compile``: the study's numba kernels compiled once, before the steps that run them.

Numba compiles a kernel on its first call and caches the machine code beside its module (``__pycache__``,
``cache=True``); a later process loads it in ~1 s. On a fresh clone nothing is cached, and every process
that calls a kernel first compiles it anew: the two workers of a sweep each spent ~45 s compiling the
simplified model's inverse kernels, the bench ~40 s on the forward ones. Compiling each group once, the
groups side by side in worker processes, costs the longest group's time (~45 s on this machine's cores)
instead of their sum, and every later step loads the cache.

``GROUPS``: each group is the smallest run that calls every kernel of its modules with the argument types
the study uses (three samples of the paper's path): the simplified model's inverse kernels
(``pipelines/simplified/compiled.py``; every variant of the study shares their signatures) and its
forward kernels (``pipelines/simplified/forward.py``), with the reference's forward dynamics
(``delta/forward.py``).
"""

from __future__ import annotations

import time

#: group -> the runs that compile it: (pipeline, overrides). The forward runs integrate 3 samples (1 ms).
GROUPS = {"simplified inverse": (("simplified", {"solver": "block"}),),
          "forward": (("simplified", {"mode": "forward"}), ("loop-closure", {"mode": "forward"}))}


def warm(group: str) -> tuple[str, float]:
    """Run the runs of ``group`` (compiling its kernels, or loading them from the cache): (group, seconds)."""
    from study.delta.library import load
    from study.delta.trajectory import PathSpec
    from study.pipelines import run_pipeline

    start = time.perf_counter()
    robot = load("d3s800")
    trajectory = PathSpec().trajectory(robot).head(3)
    for name, overrides in GROUPS[group]:
        run_pipeline(name, robot, trajectory, overrides)
    return group, time.perf_counter() - start


def compile_kernels(jobs: int = 1) -> dict[str, float]:
    """Every group of ``GROUPS`` warmed, ``jobs`` at a time (worker processes when ``jobs`` > 1): the
    seconds of each."""
    from study.experiments.workers import run_ordered

    return dict(run_ordered([(warm, (group,)) for group in GROUPS], jobs))
