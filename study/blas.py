"""BLAS threads: one per process, in this process and in the worker processes it spawns.

Every linear system of the study is small (at most a few hundred unknowns; the simplified model's are
63 x 63): BLAS threads bring nothing there, and on a shared machine they oversubscribe the cores. Measured
on this 2-core machine: ``delta-study paper`` took 37-116 s with two OpenBLAS threads against 3.8 s with
one, Exudyn's projection GEMM 8 ms against 40 us; 4 sweep cases of ``simplified:flarm=azimuth,solver=lstsq``
with two workers 26.1 s against 3.9 s; one deviation-map run 0.30 s against 0.029 s.

Two mechanisms, because a running process and a process yet to start are controlled differently:
``one_thread`` limits the BLAS already loaded here (threadpoolctl); ``single_threaded_workers`` sets the
environment variables a spawned worker's BLAS reads when it loads, for as long as the workers start.
"""

from __future__ import annotations

import os
from contextlib import contextmanager, nullcontext

#: BLAS thread-count variables a starting process reads (OpenBLAS, OpenMP, MKL).
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def user_set_threads() -> bool:
    """Whether the user chose a thread count in the environment (the user's choice wins)."""
    return any(os.environ.get(name) for name in THREAD_VARIABLES)


def one_thread(respect_user: bool = True):
    """A context in which the BLAS of this process runs one thread (threadpoolctl).

    ``respect_user``: a no-op where the user set a thread count (a command's default); False limits
    regardless (a measurement of the single-threaded cost). A no-op where threadpoolctl is missing.
    """
    if respect_user and user_set_threads():
        return nullcontext()
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def threads_text() -> str:
    """The BLAS libraries of this process and their thread counts, for a manifest."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return f"not controlled (threadpoolctl missing; OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')})"
    return ", ".join(f"{i['internal_api']} {i['num_threads']}" for i in threadpool_info() if i["user_api"] == "blas")


@contextmanager
def single_threaded_workers():
    """One BLAS thread in every worker process started inside this context (unless the user set a count).

    The variables must hold while the workers start, which for a process pool is on the first submit, not
    when the pool is made: keep the whole life of the pool inside. Restored afterwards.
    """
    saved = {name: os.environ.get(name) for name in THREAD_VARIABLES}
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
