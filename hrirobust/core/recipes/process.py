"""Running one step's shell command in a process group of its own, and forwarding SIGINT /
SIGTERM to the running steps (SIGKILL after a grace period)."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
from collections.abc import Mapping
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


def run_command(cmd: str, cwd: str, env: Mapping[str, str] | None, capture: bool) -> tuple[int, str]:
    """Run a shell command in a session of its own; returns (exit code, captured output or "").

    The step leads its own process group, so a terminal's Ctrl-C reaches only the runner, which
    forwards it (`forward_signal`) and cleans up; a signal never lands half-way in a step."""
    with _running_guard:
        proc = subprocess.Popen(
            cmd, shell=True, cwd=cwd, env=dict(env) if env is not None else None,
            stdout=subprocess.PIPE if capture else None,
            stderr=subprocess.STDOUT if capture else None,
            text=True, executable="/bin/bash", start_new_session=True,
        )
        _running.add(proc)
    try:
        out, _ = proc.communicate()
    finally:
        with _running_guard:
            _running.discard(proc)
    return proc.returncode, out or ""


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
    SIGKILL. Elsewhere (another thread) nothing is installed."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}
        self._timer: threading.Timer | None = None

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        first = self.signum is None
        self.signum = signum if first else self.signum
        forward_signal(signum)
        if first:
            self._timer = threading.Timer(GRACE_S, forward_signal, (signal.SIGKILL,))
            self._timer.daemon = True
            self._timer.start()

    def __exit__(self, *exc: object) -> None:
        if self._timer is not None:  # every step has ended: nothing is left to kill
            self._timer.cancel()
        for sig, old in self._old.items():
            signal.signal(sig, old)
