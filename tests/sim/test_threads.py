"""sim.threads: BLAS runs on one thread inside single_blas_thread() and is restored after it."""

from __future__ import annotations

import numpy as np  # noqa: F401  (loads NumPy's BLAS before the first check)
from threadpoolctl import threadpool_info, threadpool_limits

from sim.threads import single_blas_thread


def _blas_threads() -> list[int]:
    return [int(pool["num_threads"]) for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_single_blas_thread_limits_and_restores_every_time() -> None:
    with threadpool_limits(limits=2, user_api="blas"):  # a known starting point above one thread
        before = _blas_threads()
        assert before and all(n == 2 for n in before)
        for _ in range(3):  # the pools are looked up once and reused: the limit must still apply each time
            with single_blas_thread():
                assert _blas_threads() == [1] * len(before)
            assert _blas_threads() == before
