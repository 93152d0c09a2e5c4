"""Running one step's shell command in a process group of its own, and forwarding SIGINT /
SIGTERM to the running steps (SIGKILL after a grace period), here or on a Ray node."""

from __future__ import annotations

import collections
import contextlib
import os
import signal
import subprocess
import threading
from collections.abc import Mapping, Sequence
from typing import Any

GRACE_S = 10.0
"""How long a forwarded SIGINT/SIGTERM may take to end a step before its group gets SIGKILL."""


def step_env() -> dict[str, str]:
    """The environment steps run in: ours, with this interpreter's bin directory first on PATH
    so `hrirobust` in a step is the installation running the recipe."""
    import sys

    env = dict(os.environ)
    bindir = os.path.dirname(sys.executable)
    env["PATH"] = bindir + os.pathsep + env.get("PATH", "")
    return env


_running: set[subprocess.Popen] = set()
"""Step processes of this runner that have not ended (each leads its own process group)."""
_running_guard = threading.Lock()
_stopping: list[int] = []
"""The signal a run is being stopped by, while it is (set by `_Signals`' handler): a step that
starts meanwhile gets it as soon as it is running."""


def run_command(cmd: str, cwd: str, env: Mapping[str, str] | None, capture: bool) -> tuple[int, str]:
    """Run a shell command in a session of its own; returns (exit code, captured output or "").

    The step leads its own process group, so a terminal's Ctrl-C reaches only the runner, which
    forwards it (`forward_signal`) and cleans up; a signal never lands half-way in a step. The
    wait wakes twice a second, so an exception raised in this thread (`ray.cancel` raises
    KeyboardInterrupt in a Ray task) is seen at once; it stops the step's group (`_end`) first."""
    with _running_guard:
        proc = subprocess.Popen(
            cmd, shell=True, cwd=cwd, env=dict(env) if env is not None else None,
            stdout=subprocess.PIPE if capture else None,
            stderr=subprocess.STDOUT if capture else None,
            text=True, executable="/bin/bash", start_new_session=True,
        )
        _running.add(proc)
        inherit_niceness(proc.pid)
        if _stopping:  # the signal came while this step was starting: forward_signal missed it
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, _stopping[0])
    try:
        while True:
            try:
                out, _ = proc.communicate(timeout=_POLL_S)
                break
            except subprocess.TimeoutExpired:
                continue
    except BaseException:
        _end(proc)
        raise
    finally:
        with _running_guard:
            _running.discard(proc)
        if _stopping:
            _end_group(proc.pid)
    return proc.returncode, out or ""


def _end_group(pgid: int) -> None:
    """After a stopped step's shell has ended, end what is left of its process group before the
    runner removes the step's outs. A step that runs commands in the background (`cmd & ... wait`)
    leaves them behind otherwise: a non-interactive shell starts background commands with SIGINT
    ignored (a Python program started so never sees it), so a forwarded Ctrl-C ends the shell but
    not them, and they would go on to write the outs the runner has just removed. SIGTERM first,
    SIGKILL after `GRACE_S`."""
    import time

    for sig, wait in ((signal.SIGTERM, GRACE_S), (signal.SIGKILL, 2.0)):
        try:
            os.killpg(pgid, sig)
        except (ProcessLookupError, PermissionError):
            return
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            try:
                os.killpg(pgid, 0)  # is any process of the group left?
            except (ProcessLookupError, PermissionError):
                return
            time.sleep(0.05)


_POLL_S = 0.5


def inherit_niceness(pid: int) -> None:
    """Give the session a step leads this runner's niceness, where Linux groups CPU time by
    session (`sched_autogroup`). There the scheduler first shares the CPU between sessions, and
    only then between a session's processes by their nice values. A step started in a session of
    its own would otherwise compete at nice 0 with every other session, however niced the runner
    (`nice -n 10 hrirobust recipe run ...`). Best effort: nothing happens without autogroups or
    when the runner is not niced."""
    nice = os.getpriority(os.PRIO_PROCESS, 0)
    if nice <= 0:
        return
    with contextlib.suppress(OSError):
        with open(f"/proc/{pid}/autogroup", "w") as f:
            f.write(str(nice))


def _end(proc: subprocess.Popen) -> None:
    """Stop a step whose runner was interrupted in its own thread (a cancelled Ray task): SIGTERM
    to its process group, SIGKILL after `GRACE_S`, as a runner's signal would."""
    for sig, wait in ((signal.SIGTERM, GRACE_S), (signal.SIGKILL, None)):
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            proc.wait(wait)
            return
        except (subprocess.TimeoutExpired, KeyboardInterrupt):  # a second cancel: kill it now
            continue


def run_step(cmd: str, cwd: str, env: Mapping[str, str] | None, capture: bool,
             outs: Sequence[str] = ()) -> tuple[int, str, dict[str, Any]]:
    """`run_command` where the executor runs it (this process, or a Ray task on some node), and
    what that place saw: (code, output, {"node": `ray_node()` (None without Ray), "cwd": whether
    the working directory is there, "outs": which of `outs` exist there after the command}), so
    the runner can tell an out missing on its own machine from one the step did not write."""
    from hrirobust.core.executors import ray_node

    where: dict[str, Any] = {"node": ray_node(), "cwd": os.path.isdir(cwd), "outs": []}
    if not where["cwd"]:
        return 1, f"the working directory {cwd} is not on this node", where
    code, out = run_command(cmd, cwd, env, capture)
    where["outs"] = [o for o in outs if os.path.lexists(os.path.join(cwd, o))]
    return code, out, where


def forward_signal(signum: int) -> None:
    """Send `signum` to the process group of every running step."""
    with _running_guard:
        procs = list(_running)
    for proc in procs:
        try:
            os.killpg(proc.pid, signum)
        except (ProcessLookupError, PermissionError):
            pass


class Interrupted(KeyboardInterrupt):
    """The run was stopped by SIGINT or SIGTERM (after its steps ended and were cleaned up)."""

    def __init__(self, signum: int):
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = signum


class _Signals:
    """While a run is in progress (in the main thread): SIGINT/SIGTERM set `signum`, are
    forwarded to the steps' process groups, and after `GRACE_S` the groups still alive get
    SIGKILL; the `executors` added to it are interrupted too (Ray: its steps' tasks are
    cancelled, and a cancelled step stops its own process group on its node). Elsewhere
    (another thread) nothing is installed.

    The handler only takes note and wakes a thread of its own that does the rest: the main
    thread may be holding a lock when the signal lands (`run_command` starts a step under
    `_running_guard`, which `forward_signal` takes; `Thread.start` takes threading's own), and
    a handler that waited for it would wait forever."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.executors: list[Any] = []
        self._old: dict[int, Any] = {}
        self._timer: threading.Timer | None = None
        self._caught: collections.deque[int] = collections.deque()
        self._wake = threading.Event()
        self._closed = False
        self._forwarder: threading.Thread | None = None

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            _stopping.clear()
            self._forwarder = threading.Thread(target=self._forward, name="recipe-signals", daemon=True)
            self._forwarder.start()
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def add(self, executor: Any) -> None:
        """Interrupt `executor` too on a signal. Starting it may have put in handlers of its own
        (`ray.init` puts one on SIGTERM that ends the process), so ours are put back."""
        self.executors.append(executor)
        for sig in self._old:
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
            _stopping.append(signum)
        self._caught.append(signum)
        self._wake.set()

    def _forward(self) -> None:
        """The handler's work, in a thread: forward each caught signal to the steps, interrupt
        the executors, and after the first start the SIGKILL timer."""
        while True:
            self._wake.wait()
            self._wake.clear()
            if self._closed:
                return
            while self._caught:
                signum = self._caught.popleft()
                forward_signal(signum)
                for ex in self.executors:
                    ex.interrupt()
                if self._timer is None:
                    self._timer = threading.Timer(GRACE_S, forward_signal, (signal.SIGKILL,))
                    self._timer.daemon = True
                    self._timer.start()

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._closed = True
        self._wake.set()
        if self._forwarder is not None:
            self._forwarder.join(timeout=5)
        if self._timer is not None:  # every step has ended: nothing is left to kill
            self._timer.cancel()
        _stopping.clear()
