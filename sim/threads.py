"""BLAS thread control: simulations and DOE workers run their small dense/banded solves on one thread.

One simulation is one core (ARCHITECTURE §5: parallelism is across jobs and DOE runs). OpenBLAS's thread pool
only adds synchronisation to the tiny factorisations of a step (the meniscus system's banded Cholesky, 6N ≈ 370
with bandwidth 11: ~100 µs multi-threaded against ~50 µs on one thread, *measured* here) and fights the other
worker for the second core.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import ThreadpoolController, threadpool_limits

__all__ = ["limit_blas_threads", "single_blas_thread"]


def limit_blas_threads() -> None:
    """Limit BLAS to one thread in this process for good (a worker process initializer)."""
    threadpool_limits(limits=1, user_api="blas")


_found: list[tuple[int, ThreadpoolController]] = []


def _controller() -> ThreadpoolController:
    """The process's thread pools (the search of the loaded libraries takes ~5 ms, *measured*: every stepping run
    paid it), searched again only after new modules were imported (which is how a new BLAS library gets loaded)."""
    imported = len(sys.modules)
    if not _found or _found[0][0] != imported:
        _found[:] = [(imported, ThreadpoolController())]
    return _found[0][1]


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """BLAS limited to one thread inside the block, restored afterwards."""
    with _controller().limit(limits=1, user_api="blas"):
        yield
