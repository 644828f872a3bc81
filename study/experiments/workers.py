"""Worker processes for the report's steps that are embarrassingly parallel (``delta-study maps``,
``paper``, ``design``, ``report``): independent items, each deterministic, their results taken back in
the order they were given, so that a step's tables do not depend on ``jobs``.

The sweep's workers are these too (``study.experiments.sweep.execute``, spawned): they ignore Ctrl-C (the parent reports
it, once), die with their parent (a ``kill`` of a step run beside another in ``make report`` leaves no
worker running) and are stopped at once when the step fails or is interrupted. They run one BLAS thread
each (``study.blas``) and are forked where the platform can (they inherit the modules the parent loaded:
no import per worker), spawned otherwise.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import time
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


#: Seconds a terminated worker is given to exit before it is killed.
WORKER_STOP_GRACE_S = 2.0

#: Linux prctl option: the signal a process receives when its parent dies.
_PR_SET_PDEATHSIG = 1


def worker_init() -> None:
    """In each worker: ignore Ctrl-C (the parent reports it, once) and die with the parent (a ``kill -9``
    of the step must not leave workers running)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        except OSError:
            pass
        if os.getppid() == 1:  # the parent died before prctl took effect
            os._exit(1)


def stop_workers(processes) -> None:
    """Terminate the workers (SIGTERM: they ignore only SIGINT), kill those still alive after
    ``WORKER_STOP_GRACE_S``, and reap them all, so that none outlives the step that started it."""
    for process in processes:
        if process.is_alive():
            process.terminate()
    deadline = time.monotonic() + WORKER_STOP_GRACE_S
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join()


@contextmanager
def worker_pool(jobs: int, method: str | None = None):
    """A ``ProcessPoolExecutor`` of ``jobs`` workers (module docstring; ``method``: the start method,
    default ``start_method()``), stopped with the block. The one-BLAS-thread environment holds for the
    pool's whole life: workers start on the first submit, not when the pool is made (a regression made
    every sweep worker run two BLAS threads on two cores: azimuth cases 4 x slower)."""
    check_jobs(jobs)
    with single_threaded_workers():
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context(method or start_method()),
                                   initializer=worker_init)
        try:
            yield pool
        except BaseException:
            # Ctrl-C, a kill of the caller's generator, or an error: stop the workers now. The processes are
            # taken before shutdown(), which forgets them (it sets ``_processes`` to None: taken after it, the
            # list was empty and a sweep went on for a minute, until the workers had finished their cases).
            # There is no public API to stop them.
            processes = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            stop_workers(processes)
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
