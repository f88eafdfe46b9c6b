"""Thread caps during a run: BLAS leaves a core to the recorder, workers run one BLAS thread."""

from __future__ import annotations

from threadpoolctl import threadpool_info

from kinehull.executor import ProcessExecutor
from kinehull.threads import available_cores, run_limits


def blas_threads(_: object = None) -> list[int]:
    import numpy  # noqa: F401  - in a fresh worker this loads BLAS after the initializer ran

    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_run_limits_cap_blas_then_restore_it():
    before = blas_threads()
    assert before, "numpy's BLAS should be visible to threadpoolctl"
    with run_limits():
        assert all(n <= max(1, available_cores() - 1) for n in blas_threads())
    assert blas_threads() == before


def test_process_pool_workers_run_one_blas_thread():
    pool = ProcessExecutor(2)
    try:
        for threads in pool.map(blas_threads, [0, 1]):
            assert threads and all(n == 1 for n in threads)
    finally:
        pool.close()
