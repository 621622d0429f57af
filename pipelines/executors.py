"""Where per-object stage chains run: a local process pool (default) or a Ray cluster."""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Protocol

PR_SET_PDEATHSIG = 1


class Executor(Protocol):
    def map_unordered(self, fn: Callable, items: Iterable, *args) -> Iterator:
        """fn(item, *args) for every item, yielded as each finishes."""
        ...


def _worker_init() -> None:
    """Die with the driver: a `kill -9` of the build must not leave workers writing into OUT
    after the lock is gone. One native thread per worker: the pool is the parallelism."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "GOMP_DATA_THREADS"):
        os.environ[var] = "1"


class LocalExecutor:
    """A spawn-started process pool; at most 2 × workers objects in flight so that fetching the
    next objects overlaps with work and results stream back in completion order."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1

    def map_unordered(self, fn: Callable, items: Iterable, *args) -> Iterator:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_worker_init) as pool:
            pending: set[Future] = set()
            for item in items:
                pending.add(pool.submit(fn, item, *args))
                if len(pending) >= 2 * self.workers:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    yield from (f.result() for f in done)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                yield from (f.result() for f in done)
