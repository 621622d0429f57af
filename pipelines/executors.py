"""Where per-object stage chains run: a local process pool (default) or a Ray cluster."""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import socket
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Protocol

from gomp_data.errors import ConfigError

PR_SET_PDEATHSIG = 1


class Executor(Protocol):
    def map_unordered(self, fn: Callable, items: Iterable, *args) -> Iterator:
        """fn(item, *args) for every item, yielded as each finishes."""
        ...


ONE_THREAD = {var: "1" for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "GOMP_DATA_THREADS")}
"""One native thread per worker: the pool (or the cluster) is the parallelism."""


def _worker_init() -> None:
    """Die with the driver: a `kill -9` of the build must not leave workers writing into OUT
    after the lock is gone."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    os.environ.update(ONE_THREAD)


def _bounded(submit: Callable, wait_one: Callable, items: Iterable, limit: int) -> Iterator:
    """Submit items while fewer than `limit` are in flight; yield results in completion order."""
    pending: set = set()
    for item in items:
        pending.add(submit(item))
        if len(pending) >= limit:
            done, pending = wait_one(pending)
            yield from done
    while pending:
        done, pending = wait_one(pending)
        yield from done


class LocalExecutor:
    """A spawn-started process pool; at most 2 × workers objects in flight so that fetching the
    next objects overlaps with work and results stream back in completion order."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1

    def map_unordered(self, fn: Callable, items: Iterable, *args) -> Iterator:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_worker_init) as pool:

            def wait_one(pending: set[Future]):
                done, rest = wait(pending, return_when=FIRST_COMPLETED)
                return [f.result() for f in done], rest

            yield from _bounded(lambda item: pool.submit(fn, item, *args), wait_one, items, 2 * self.workers)


class RayExecutor:
    """Per-object stage chains as Ray tasks of one CPU each, on a local Ray instance (`address`
    None) or a running cluster. Every node must see the build folder and the download cache
    at the same paths (a shared filesystem): tasks read meshes and write artifacts there."""

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError as e:
            raise ConfigError(f"--executor ray needs Ray, an optional part: pip install 'gomp-data[ray]' ({e})") from e

        self.ray = ray
        if address and address not in ("auto", "local") and not address.startswith("ray://"):
            _check_reachable(address)
        if not ray.is_initialized():
            local = {"num_cpus": workers or os.cpu_count() or 1, "object_store_memory": 256 << 20} if address is None else {}
            try:
                ray.init(address=address, runtime_env={"env_vars": ONE_THREAD}, include_dashboard=False,
                         logging_level="WARNING", log_to_driver=False, **local)
            except (ConnectionError, RuntimeError, ValueError) as e:
                raise ConfigError(f"cannot start or reach Ray at {address or 'a local instance'}: {e}") from e

    def map_unordered(self, fn: Callable, items: Iterable, *args) -> Iterator:
        ray = self.ray
        task = ray.remote(num_cpus=1, max_retries=2)(fn)
        limit = 2 * max(1, int(ray.cluster_resources().get("CPU", 1)))

        def wait_one(pending: set):
            done, rest = ray.wait(list(pending), num_returns=1)
            return ray.get(done), set(rest)

        yield from _bounded(lambda item: task.remote(item, *args), wait_one, items, limit)


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast on a cluster address nothing listens on: Ray itself retries for minutes."""
    host, _, port = address.rpartition(":")
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout).close()
    except (OSError, ValueError) as e:
        raise ConfigError(f"no Ray cluster at {address}: {e}") from e


def make_executor(kind: str, workers: int | None = None, ray_address: str | None = None) -> Executor:
    """The executor the CLI names: `local` or `ray`."""
    if kind == "local":
        if ray_address:
            raise ConfigError("--ray-address needs --executor ray")
        return LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(ray_address, workers)
    raise ConfigError(f"--executor {kind!r}: expected local or ray")
