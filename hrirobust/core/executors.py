"""Executors: `map(fn, items)` and `submit(fn, *args)` over a local pool or Ray.

Used by recipes (steps as tasks) and by sweeps (lambda scans, seeds, population members).
Fine-grained work is usually faster batched inside one process; executors are for work that is
independent and coarse (whole training runs, recipe steps).

`fn` must be picklable (a module-level function) for the process pool and for Ray.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
from collections.abc import Callable, Iterable
from typing import Any

from hrirobust.core.errors import UsageError

EXECUTORS = ("local", "ray")


class Executor:
    """Base interface: `submit` returns a `concurrent.futures.Future`; `map` keeps order."""

    name = "base"

    def submit(self, fn: Callable, *args: Any, **kwargs: Any) -> cf.Future:
        raise NotImplementedError

    def map(self, fn: Callable, items: Iterable[Any]) -> list[Any]:
        futures = [self.submit(fn, item) for item in items]
        return [f.result() for f in futures]

    def shutdown(self) -> None:
        pass

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()


class LocalExecutor(Executor):
    """A local pool of `jobs` workers.

    Args:
        jobs: number of workers; 1 runs everything inline in the calling thread.
        kind: "process" for CPU-bound Python work, "thread" for work that waits on
            subprocesses or releases the GIL (recipe steps, torch ops).
    """

    name = "local"

    def __init__(self, jobs: int = 1, kind: str = "process"):
        if jobs < 1:
            raise UsageError(f"--jobs {jobs} must be at least 1")
        if kind not in ("process", "thread"):
            raise ValueError(f"kind must be 'process' or 'thread', got {kind!r}")
        self.jobs = jobs
        self.kind = kind
        self._pool: cf.Executor | None = None

    def _get_pool(self) -> cf.Executor:
        if self._pool is None:
            if self.kind == "thread":
                self._pool = cf.ThreadPoolExecutor(self.jobs)
            else:
                import multiprocessing as mp

                self._pool = cf.ProcessPoolExecutor(self.jobs, mp_context=mp.get_context("spawn"),
                                                    initializer=exit_with_parent, initargs=(os.getpid(),))
        return self._pool

    def submit(self, fn: Callable, *args: Any, **kwargs: Any) -> cf.Future:
        if self.jobs == 1:
            fut: cf.Future = cf.Future()
            try:
                fut.set_result(fn(*args, **kwargs))
            except BaseException as e:  # delivered through the future like a pool would
                fut.set_exception(e)
            return fut
        return self._get_pool().submit(fn, *args, **kwargs)

    def shutdown(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def exit_with_parent(parent_pid: int, interval: float = 0.5) -> None:
    """Pool-worker initializer: end this worker when the process that started it is gone.

    A killed runner (SIGKILL, or SIGTERM to its pid alone, as `pkill -f rigid-frontier` sends)
    cannot shut its pool down, and its workers would otherwise keep training, orphaned, on the
    cores. A daemon thread polls the parent's pid and exits the worker (code 143, as SIGTERM) once
    it changes; a finished run is not harmed, since its artifacts are written atomically."""
    import threading
    import time

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(143)
            time.sleep(interval)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


class RayExecutor(Executor):
    """Tasks on a Ray cluster; starts a local one when `address` is None and none is running.

    Args:
        address: a Ray cluster address ("auto", "ray://host:port"); None starts a local Ray.
        num_cpus: CPUs requested per task.
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: float = 1, jobs: int | None = None):
        try:
            import ray
        except ImportError as e:
            raise UsageError(
                "--executor ray needs Ray: pip install 'hrirobust[distributed]'"
            ) from e
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                kwargs["num_cpus"] = jobs or os.cpu_count() or 1
            else:
                kwargs["address"] = address
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            ray.init(**kwargs)
            self._started = True
        self.num_cpus = num_cpus
        self._remote: Any = None

    def submit(self, fn: Callable, *args: Any, **kwargs: Any) -> cf.Future:
        if self._remote is None:
            self._remote = self._ray.remote(num_cpus=self.num_cpus)(_call)
        return self._remote.remote(fn, *args, **kwargs).future()

    def shutdown(self) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False


def _call(fn: Callable, *args: Any, **kwargs: Any) -> Any:
    """Ray task body: lets any picklable callable (builtins included) run as a task."""
    return fn(*args, **kwargs)


def make_executor(
    name: str = "local", jobs: int = 1, address: str | None = None, kind: str = "process"
) -> Executor:
    """An executor by name: "local" (pool of `jobs`) or "ray" (at `address`, or a local Ray)."""
    if name == "local":
        return LocalExecutor(jobs, kind=kind)
    if name == "ray":
        return RayExecutor(address, jobs=jobs)
    raise UsageError(f"--executor {name!r} is not one of {', '.join(EXECUTORS)}")


def parallel_map(fn: Callable, items: Iterable[Any], executor: str = "local", jobs: int = 1,
                 address: str | None = None) -> list[Any]:
    """`[fn(x) for x in items]` on the named executor, in order."""
    with make_executor(executor, jobs, address) as ex:
        return ex.map(fn, list(items))
