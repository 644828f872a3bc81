"""Worker processes for the report's steps that are embarrassingly parallel (``delta-study maps``,
``paper``, ``design``, ``report``): independent items, each deterministic, their results taken back in
the order they were given, so that a step's tables do not depend on ``jobs``.

The workers are the sweep's (``study.experiments.sweep.execute``): they ignore Ctrl-C (the parent reports
it, once), die with their parent (a ``kill`` of a step run beside another in ``make report`` leaves no
worker running) and are stopped at once when the step fails or is interrupted. They run one BLAS thread
each (``study.blas``) and are forked where the platform can (they inherit the modules the parent loaded:
no import per worker), spawned otherwise.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager

from study.blas import single_threaded_workers
from study.errors import StudyError


def start_method() -> str:
    """``fork`` where the platform has it, else ``spawn``."""
    return "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"


def check_jobs(jobs) -> int:
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise StudyError(f"jobs must be a positive integer, got {jobs!r}")
    return jobs


@contextmanager
def worker_pool(jobs: int):
    """A ``ProcessPoolExecutor`` of ``jobs`` workers (module docstring), stopped with the block."""
    from study.experiments.sweep.execute import _stop_workers, _worker_init

    check_jobs(jobs)
    with single_threaded_workers():
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context(start_method()),
                                   initializer=_worker_init)
        try:
            yield pool
        except BaseException:
            # taken before shutdown(), which forgets them (see the sweep's executor)
            processes = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            _stop_workers(processes)
            raise
        pool.shutdown(wait=True)


def _call(task):
    function, args = task
    return function(*args)


def run_ordered(tasks: list, jobs: int) -> list:
    """``(function, args)`` tasks, results in the tasks' order: here when ``jobs`` is 1 (or there is one
    task), else in a ``worker_pool`` of ``jobs`` workers."""
    check_jobs(jobs)
    if jobs == 1 or len(tasks) < 2:
        return [_call(task) for task in tasks]
    with worker_pool(min(jobs, len(tasks))) as pool:
        return list(pool.map(_call, tasks))
