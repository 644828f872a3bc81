"""Executing a sweep's cases: one case against its reference (``run_case``), in process, on a local pool
of workers (one BLAS thread each, dying with their parent, ignoring Ctrl-C) or on a Dask cluster."""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from study.delta.robot import Robot
from study.errors import StudyError
from study.experiments.cases import Case
from study.experiments.compare import REFERENCE_QUANTITIES, RUN_COLUMNS, compare, reference_run
from study.experiments.metrics import METRIC_COLUMNS
from study.experiments.workers import worker_pool
from study.memo import Recent


#: Per-chain metric columns after the case's own columns (``Case.columns``) and ``chain``.
RESULT_COLUMNS = (*METRIC_COLUMNS, *RUN_COLUMNS)
#: Per-sample columns after the case's own columns.
SAMPLE_VALUES = ("t", "chain", "theta", "omega", "alpha", "tau", "theta_ref", "omega_ref", "alpha_ref",
                 "tau_ref", "residual", "cond", "rank")

@dataclass
class CaseOutput:
    metrics: pd.DataFrame
    samples: pd.DataFrame
    options: dict = field(default_factory=dict)  # the pipeline's solver settings (PipelineResult.options)


def robot_of(case: Case, robots: Mapping[str, Robot]) -> Robot:
    """The robot a case runs: its named robot, carrying the case's payload (ParameterError for a negative
    payload, or a payload on a robot without a mass model)."""
    robot = robots[case.robot]
    if case.payload:
        from study.delta.robot import with_payload  # the mass model
        robot = with_payload(robot, case.payload)
    return robot


#: Paths whose trajectory and reference run a worker keeps, most recent last: a grid's cases come path by
#: path (every pipeline and variant of one path, then the next), so a worker meets the same path several
#: times in a row; the reference was ~16 ms of a cheap case's ~25 ms.
REFERENCES_KEPT = 4
_references = Recent(REFERENCES_KEPT)


def _shared_reference(case: Case, robot: Robot):
    """The trajectory of ``case`` on ``robot`` and the reference run on it, computed once per path and robot
    (its parameters, payload included) in this process. Their arrays are made read-only: a pipeline that
    wrote into a shared array would fail loudly instead of changing another case's reference."""
    def compute():
        trajectory = case.trajectory(robot)
        reference = reference_run(robot, trajectory)
        for shared in (trajectory, reference):
            for value in vars(shared).values():
                if isinstance(value, np.ndarray):
                    value.flags.writeable = False
        return trajectory, reference

    return _references.get((json.dumps(robot.to_dict(), sort_keys=True, default=str), repr(case.path)), compute)


def forget_references() -> None:
    """Forget the remembered paths' references (``_shared_reference``): the next case of any path runs its
    reference anew, as the first case of a sweep does (the bench's measures of whole sweeps)."""
    _references.clear()


def run_case(case: Case, robot: Robot) -> CaseOutput:
    """Run one case and its loop-closure reference (``study.experiments.compare``; the reference shared with
    the other cases of its path, ``_shared_reference``); a failure becomes a recorded row, not an exception.
    An unreachable path is a failure of the case rather than of the sweep.
    """
    labels = case.columns()
    try:
        trajectory, reference = _shared_reference(case, robot)
    except Exception:  # recorded by compare, which meets the same failure and names it
        trajectory, reference = case, None
    comparison = compare(robot, trajectory, case.pipeline, dict(case.variant), reference=reference)
    metrics = comparison.metric_rows(labels)
    if comparison.failed:
        return CaseOutput(metrics, pd.DataFrame(columns=list(SAMPLE_VALUES)))
    # the per-sample values only: the case's own columns are its metrics rows' (added once per case when
    # the aggregate is written, not once per sample in every cached file)
    return CaseOutput(metrics, sample_values(comparison), comparison.result.options)


def sample_values(comparison) -> pd.DataFrame:
    """The columns ``SAMPLE_VALUES`` of ``comparison.samples()`` (one row per sample and chain), as float64,
    the way a case's file stores them: built from the runs' arrays directly (the tidy table with its text
    and integer columns cost ~2 ms a case, to be converted back to these numbers)."""
    result, reference = comparison.result, comparison.reference
    n = result.n
    per_row = lambda a: np.repeat(np.asarray(a, dtype=float), 3)  # noqa: E731 (per sample -> per row)
    chains = lambda a: np.full(3 * n, np.nan) if a is None else np.asarray(a, dtype=float).reshape(-1)  # noqa: E731
    columns = {"t": per_row(result.t), "chain": np.tile(np.arange(1.0, 4.0), n),
               **{name: chains(getattr(result, name)) for name in ("theta", "omega", "alpha", "tau")},
               **{f"{name}_ref": chains(getattr(reference, name)) for name in REFERENCE_QUANTITIES},
               "residual": per_row(result.residual),
               "cond": np.full(3 * n, np.nan) if result.cond is None else per_row(result.cond),
               "rank": np.full(3 * n, np.nan) if result.rank is None else per_row(result.rank)}
    return pd.DataFrame(np.column_stack([columns[c] for c in SAMPLE_VALUES]), columns=list(SAMPLE_VALUES))



class Progress:
    """Cases done, failures and time left, on one rewritten stderr line; silent when not a terminal."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.start = total, enabled, time.monotonic()

    def update(self, done: int, failed: int) -> None:
        if not self.enabled or self.total == 0:
            return
        elapsed = time.monotonic() - self.start
        left = elapsed / done * (self.total - done) if done else float("nan")
        bar = "#" * int(30 * done / self.total)
        sys.stderr.write(f"\r[{bar:<30s}] {done}/{self.total} cases, {failed} failed, {left:5.0f} s left ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")



def _run_case_for(case: Case, robots: Mapping[str, Robot]) -> CaseOutput:
    return run_case(case, robot_of(case, robots))


def run_cases(todo: list[tuple[str, Case]], robots: Mapping[str, Robot], jobs: int, scheduler: str | None):
    """Yield (key, CaseOutput) as cases finish: in this process, in a process pool, or on Dask."""
    if not todo:
        return
    if scheduler:
        yield from _execute_dask(todo, robots, scheduler)
        return
    jobs = min(jobs, len(todo))
    if jobs > (os.cpu_count() or 1):
        print(f"warning: --jobs {jobs} is more than the {os.cpu_count()} CPUs of this machine", file=sys.stderr)
    if jobs == 1:
        for key, case in todo:
            yield key, _run_case_for(case, robots)
        return
    # spawned, not forked: the engines are not fork-safe by documentation, and a sweep's parent has run them
    # (a step's pool of ``workers`` forks where its parent has not). The worker pool stops its workers at once
    # on Ctrl-C, a kill of this generator, or an error, rather than after their cases.
    with worker_pool(jobs, "spawn") as pool:
        futures = {pool.submit(_run_case_for, case, robots): key for key, case in todo}
        for future in cf.as_completed(futures):
            yield futures[future], future.result()


#: Seconds to wait for a Dask scheduler before giving up with a one-line error.
DASK_CONNECT_TIMEOUT_S = 10.0


def _execute_dask(todo, robots, scheduler):
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise StudyError("--scheduler needs the optional extra: pip install 'delta-study[dask]'") from None
    try:
        client = Client(scheduler, timeout=f"{DASK_CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise StudyError(f"cannot reach the Dask scheduler at {scheduler!r}: {str(exc).splitlines()[0]}") from None
    with client:
        futures = {client.submit(_run_case_for, case, robots, pure=False): key for key, case in todo}
        for future in as_completed(futures):
            yield futures[future], future.result()


