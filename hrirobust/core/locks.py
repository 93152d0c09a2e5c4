"""One writer per output path: an advisory lock (`fcntl.flock`) beside the path, holding the pid.

Every verb that writes an artifact, a file output or a checkpoint holds `writer_lock(out)` while it
writes (`core.artifacts` takes it in `write_artifact` and `atomic_path`; the CLI takes it for a
verb's whole run, so a second writer stops before doing any work). A second process asking for a
held lock gets a `UsageError` (exit 2) naming the holder's pid. The lock is per process and
re-entrant within it. The kernel drops an flock when its holder dies, so a killed writer never
leaves a lock that blocks the next run; the lock file itself is removed on release.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import threading
from collections.abc import Iterator
from pathlib import Path

from hrirobust.core.errors import UsageError

_held: dict[str, tuple[int, int]] = {}
"""Resolved out path -> (fd of its lock file, how many times this process holds it)."""
_guard = threading.Lock()


def lock_path(path: str | os.PathLike) -> Path:
    """The lock file of an output path: `.NAME.lock` beside it."""
    p = Path(os.path.abspath(path))
    return p.parent / f".{p.name}.lock"


def _holder(lp: Path) -> str:
    try:
        pid = lp.read_text(encoding="utf-8").strip()
    except OSError:
        pid = ""
    return f"pid {pid}" if pid.isdigit() else "another process"


def _acquire(key: str, lp: Path, what: str) -> int:
    lp.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(lp, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise UsageError(
                    f"{what} {key} is being written by another hrirobust process ({_holder(lp)}); "
                    "wait for it to finish or choose another path"
                ) from None
            raise
        # The previous holder may have removed the file between our open and our flock: then
        # we hold a lock on an unlinked inode, so start over on the file now at that path.
        try:
            same = os.stat(lp).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)


@contextlib.contextmanager
def writer_lock(path: str | os.PathLike, what: str = "--out") -> Iterator[None]:
    """Hold the writer lock of `path` for the duration of the block.

    Args:
        path: the output path (artifact directory, file or checkpoint).
        what: how to name the path in the error (a flag).

    Raises:
        UsageError: another process holds it (the message names its pid).
    """
    key = os.path.abspath(path)
    lp = lock_path(key)
    with _guard:
        if key in _held:
            fd, n = _held[key]
            _held[key] = (fd, n + 1)
        else:
            _held[key] = (_acquire(key, lp, what), 1)
    try:
        yield
    finally:
        with _guard:
            fd, n = _held[key]
            if n > 1:
                _held[key] = (fd, n - 1)
            else:
                del _held[key]
                # unlink while still locked, so a waiter never locks a file that then vanishes
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(lp)
                os.close(fd)


def held_elsewhere(path: str | os.PathLike) -> str | None:
    """"pid N" when another process holds the writer lock of `path`, else None (a probe: it
    takes nothing and creates nothing)."""
    key = os.path.abspath(path)
    if key in _held:
        return None
    lp = lock_path(key)
    try:
        fd = os.open(lp, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return _holder(lp)
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def is_held_here(path: str | os.PathLike) -> bool:
    """Whether this process holds the writer lock of `path`."""
    return os.path.abspath(path) in _held
