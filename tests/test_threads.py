"""Thread caps during a run: BLAS leaves a core to the recorder, workers run one BLAS thread."""

from __future__ import annotations

import pytest
from threadpoolctl import threadpool_info

from kinehull.executor import ProcessExecutor
from kinehull.threads import available_cores, run_limits


def blas_threads(_: object = None) -> list[int]:
    import numpy  # noqa: F401  - in a fresh worker this loads BLAS after the initializer ran

    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


CAP = max(1, available_cores() - 1)


def test_run_limits_cap_blas_then_restore_it():
    before = blas_threads()
    assert before, "numpy's BLAS should be visible to threadpoolctl"
    if max(before) <= CAP:
        pytest.skip(f"BLAS already runs {max(before)} thread(s), at most the cap of {CAP}")
    with run_limits():
        assert all(n <= CAP for n in blas_threads())
    assert blas_threads() == before


def test_overlapping_runs_keep_the_cap_until_the_last_one_ends():
    before = blas_threads()
    if max(before) <= CAP:
        pytest.skip(f"BLAS already runs {max(before)} thread(s), at most the cap of {CAP}")
    first, second = run_limits(), run_limits()
    first.__enter__()
    second.__enter__()
    first.__exit__(None, None, None)  # the first run ends while the second goes on
    assert all(n <= CAP for n in blas_threads())
    second.__exit__(None, None, None)
    assert blas_threads() == before


def test_process_pool_workers_run_one_blas_thread():
    pool = ProcessExecutor(2)
    try:
        for threads in pool.map(blas_threads, [0, 1]):
            assert threads and all(n == 1 for n in threads)
    finally:
        pool.close()


def cv2_threads(_: int) -> int:
    import cv2

    return cv2.getNumThreads()


def test_process_pool_workers_run_one_opencv_thread():
    pool = ProcessExecutor(2)
    try:
        assert pool.map(cv2_threads, [0, 1]) == [1, 1]
    finally:
        pool.close()
