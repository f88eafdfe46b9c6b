"""How many BLAS threads the numeric libraries get while a pipeline runs.

OpenBLAS workers spin while they wait for work, so with a full pool every ``points @ R.T`` keeps
all cores busy, and on a small machine starves the recorder thread and the rerun writer process.
During a run the BLAS pool gets all cores but one; process-pool workers get one BLAS thread each,
one worker per core. (Without recording, the visual-hull pipeline takes as long capped as not:
``benchmarks/bench_recording.py`` prints both.)
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import cv2
from threadpoolctl import threadpool_limits

#: Read by BLAS and OpenMP runtimes that load after a worker starts.
_SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS reports one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


_runs = 0  # runs in progress in this process (in threads): the cap holds until the last ends
_runs_lock = threading.Lock()
_limiter: threadpool_limits | None = None


@contextmanager
def run_limits() -> Iterator[None]:
    """BLAS on all cores but one while any run of this process is going (restored after)."""
    global _runs, _limiter
    with _runs_lock:
        if _runs == 0:
            _limiter = threadpool_limits(limits=max(1, available_cores() - 1), user_api="blas")
        _runs += 1
    try:
        yield
    finally:
        with _runs_lock:
            _runs -= 1
            if _runs == 0 and _limiter is not None:
                _limiter.restore_original_limits()
                _limiter = None


def single_threaded_worker() -> None:
    """Process-pool initializer: one BLAS/OpenMP thread, for libraries loaded now and later, and
    one OpenCV thread: OpenCV's own pool (a thread per core) inside every worker oversubscribed
    the cores (2 workers on 2 cores each ran at half speed, no faster than one process)."""
    os.environ.update(_SINGLE_THREAD_ENV)
    threadpool_limits(limits=1)
    cv2.setNumThreads(1)
