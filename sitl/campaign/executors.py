"""Where jobs run: in this process, on a local process pool or on Ray; the rows do not depend on which."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing import get_context
from typing import Any, Protocol

from sitl.campaign.runs import Job


class Executor(Protocol):
    """Runs jobs and yields their rows as they finish (any order)."""

    def run(self, fn: Callable[[Job], dict[str, Any]], jobs: Sequence[Job]) -> Iterator[dict[str, Any]]: ...
    def close(self) -> None: ...


class SerialExecutor:
    """In this process, one job after the other (``--workers 0``: debugging, profiling)."""

    def run(self, fn: Callable[[Job], dict[str, Any]], jobs: Sequence[Job]) -> Iterator[dict[str, Any]]:
        for job in jobs:
            yield fn(job)

    def close(self) -> None:
        pass


class PoolExecutor:
    """A local process pool. 'spawn', not 'fork': the parent may hold numba/zenoh threads, and spawned workers
    start from a clean interpreter (their numba kernels come from the on-disk cache)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn"))

    def run(self, fn: Callable[[Job], dict[str, Any]], jobs: Sequence[Job]) -> Iterator[dict[str, Any]]:
        # Keep only a few jobs queued per worker, so an interrupt loses little queued work and memory stays flat.
        todo = iter(jobs)
        pending: set[Future[dict[str, Any]]] = set()
        for job in todo:
            pending.add(self._pool.submit(fn, job))
            if len(pending) >= 2 * self.workers:
                break
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                yield f.result()
                nxt = next(todo, None)
                if nxt is not None:
                    pending.add(self._pool.submit(fn, nxt))

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    """The same jobs on Ray (optional extra ``campaign``). ``address``: 'local' starts a private instance on
    127.0.0.1; anything else is passed to ``ray.init(address=...)`` (every node needs this package installed)."""

    def __init__(self, address: str, workers: int | None) -> None:
        import ray

        self._ray = ray
        env = {"env_vars": {"OPENBLAS_NUM_THREADS": "1"}}
        if address == "local":
            ray.init(
                num_cpus=workers,
                include_dashboard=False,
                log_to_driver=False,
                runtime_env=env,
                _node_ip_address="127.0.0.1",
            )
        else:
            ray.init(address=address, log_to_driver=False, runtime_env=env)

    def run(self, fn: Callable[[Job], dict[str, Any]], jobs: Sequence[Job]) -> Iterator[dict[str, Any]]:
        ray = self._ray
        remote = ray.remote(num_cpus=1)(fn)
        pending = [remote.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)

    def close(self) -> None:
        self._ray.shutdown()


def make_executor(workers: int | None, ray_address: str | None) -> Executor:
    n = (os.cpu_count() or 1) if workers is None else workers
    if ray_address is not None:
        return RayExecutor(ray_address, None if workers is None else max(workers, 1))
    return SerialExecutor() if n == 0 else PoolExecutor(n)
