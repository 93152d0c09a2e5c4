"""Executors: `map(fn, items)` and `submit(fn, *args)` over a local pool or Ray.

Used by recipes (steps as tasks) and by sweeps (lambda scans, seeds, population members).
Fine-grained work is usually faster batched inside one process; executors are for work that is
independent and coarse (whole training runs, recipe steps).

`fn` must be picklable (a module-level function) for the process pool and for Ray.

On a Ray cluster of several machines every task runs on some node: what it writes must be on a
filesystem every node sees (`ray_node` tells where a task ran, `not_here` is the one line for an
out the driver cannot see). `Executor.interrupt` stops the tasks still running (Ray: `ray.cancel`,
then `ray.cancel(force=True)` after `CANCEL_GRACE_S`); see docs/scale.md.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable
from typing import Any

from hrirobust.core.errors import UsageError

EXECUTORS = ("local", "ray")

CANCEL_GRACE_S = 15.0
"""How long an interrupted Ray task may take to end (a recipe step's own grace, `GRACE_S` of
`core.recipes.process`, is 10 s) before `ray.cancel(force=True)` kills its worker."""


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

    def interrupt(self) -> None:
        """Stop the tasks still running. Local workers are stopped by their callers (a recipe
        forwards the signal to its steps' process groups), so this does nothing here."""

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
        address: a Ray cluster address ("HOST:PORT" of `ray start --head`, "auto",
            "ray://host:port"); None starts a local Ray.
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
            import logging

            # no "Connecting to existing Ray cluster" lines: a verb's errors stay one line
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                      "logging_level": logging.WARNING}
            if address is None:
                kwargs["num_cpus"] = jobs or os.cpu_count() or 1
            else:
                _check_answers(address)
                kwargs["address"] = address
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            try:
                ray.init(**kwargs)
            except ConnectionError as e:  # e.g. "auto" with no cluster on this machine
                raise UsageError(f"--address {address}: no Ray cluster answers there ({e})") from e
            self._started = True
        self.num_cpus = num_cpus
        self.node = ray_node()
        """The node this driver is attached to ({"id", "ip"})."""
        self._remote: Any = None
        self._refs: dict[cf.Future, Any] = {}
        """Each submitted task's ObjectRef, by its future, until the future is done."""
        self._guard = threading.Lock()
        self._kill_timer: threading.Timer | None = None

    def submit(self, fn: Callable, *args: Any, **kwargs: Any) -> cf.Future:
        if self._remote is None:
            self._remote = self._ray.remote(num_cpus=self.num_cpus)(_call)
        ref = self._remote.remote(fn, *args, **kwargs)
        fut = ref.future()
        with self._guard:
            self._refs[fut] = ref
        fut.add_done_callback(self._forget)
        return fut

    def _forget(self, fut: cf.Future) -> None:
        with self._guard:
            self._refs.pop(fut, None)

    def _outstanding(self) -> dict[cf.Future, Any]:
        with self._guard:
            return {f: r for f, r in self._refs.items() if not f.done()}

    def interrupt(self) -> None:
        """`ray.cancel` every task not yet done: a pending one never starts, a running one gets
        a KeyboardInterrupt (a recipe step then stops its command's process group); whatever is
        still running `CANCEL_GRACE_S` later is cancelled with force=True (its worker killed)."""
        for ref in self._outstanding().values():
            self._cancel(ref, force=False)
        with self._guard:
            if self._kill_timer is None:
                self._kill_timer = threading.Timer(CANCEL_GRACE_S, self._kill)
                self._kill_timer.daemon = True
                self._kill_timer.start()

    def _kill(self) -> None:
        for ref in self._outstanding().values():
            self._cancel(ref, force=True)

    def _cancel(self, ref: Any, force: bool) -> None:
        try:
            self._ray.cancel(ref, force=force)
        except Exception:  # finished meanwhile, or the cluster is gone: nothing left to stop
            pass

    def shutdown(self) -> None:
        """Cancel the tasks nobody will collect (an interrupted caller), wait for them to end
        (at most `CANCEL_GRACE_S` and a little), then disconnect."""
        left = self._outstanding()
        if left:
            self.interrupt()
            _, left_ = cf.wait(list(left), timeout=CANCEL_GRACE_S + 5)
            if left_:
                self._kill()
                cf.wait(list(left_), timeout=5)
        if self._kill_timer is not None:
            self._kill_timer.cancel()
        if self._started:
            self._ray.shutdown()
            self._started = False


def _check_answers(address: str, timeout: float = 10.0) -> None:
    """Refuse a HOST:PORT (or ray://HOST:PORT) where nothing listens, at once: Ray itself would
    retry for minutes. "auto" and other forms are left to Ray."""
    import socket

    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise UsageError(f"--address {address}: nothing answers there ({e.strerror or e}); "
                         "start the cluster's head with `ray start --head` and pass the address "
                         "it prints") from None


def _call(fn: Callable, *args: Any, **kwargs: Any) -> Any:
    """Ray task body: lets any picklable callable (builtins included) run as a task.

    `ray.cancel` stops a running task by raising KeyboardInterrupt in it through SIGINT's
    handler; a node started in the background of a script (`ray start ... &`, as SLURM jobs do)
    inherits SIGINT ignored, which would make that a no-op, so the handler is put back."""
    if threading.current_thread() is threading.main_thread() and \
            signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, signal.SIG_DFL):
        signal.signal(signal.SIGINT, signal.default_int_handler)
    return fn(*args, **kwargs)


def located(fn: Callable, *args: Any, **kwargs: Any) -> tuple[Any, dict[str, str] | None]:
    """`(fn(*args, **kwargs), ray_node())`: a result with the node it was made on (module level,
    so executors can run it)."""
    return fn(*args, **kwargs), ray_node()


def ray_node() -> dict[str, str] | None:
    """{"id": node id, "ip": address} of the Ray node this process runs on (a task's node, or a
    driver's); None where Ray is not in use."""
    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return None
    try:
        node_id = ray.get_runtime_context().get_node_id()
    except Exception:  # a client connection (ray://) has no node of its own
        return None
    try:  # the node's address as Ray has it (`ray start --node-ip-address`, or found)
        ip = ray._private.worker.global_worker.node_ip_address
    except Exception:
        ip = ray.util.get_node_ip_address()
    return {"id": node_id, "ip": str(ip)}


def node_text(node: dict[str, str] | None) -> str:
    """'NODE (IP)': the node id's first 12 hex digits (`ray status` shows it whole), its address."""
    return f"{node['id'][:12]} ({node['ip']})" if node else "this machine"


def not_here(what: str, node: dict[str, str] | None, path: str | os.PathLike) -> str:
    """The one line for an out a task wrote on another node that the driver does not see."""
    return (f"{what} ran on node {node_text(node)} but its out {path} is not on this machine: "
            "put the run folder on a filesystem every node sees (docs/scale.md)")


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
