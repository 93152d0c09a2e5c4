"""One writer per output path: an advisory lock (`fcntl.flock`) beside the path, holding the pid.

Every verb that writes an artifact, a file output or a checkpoint holds `writer_lock(out)` while it
writes (`core.artifacts` takes it in `write_artifact` and `atomic_path`; the CLI takes it for a
verb's whole run, so a second writer stops before doing any work). A second process asking for a
held lock gets a `UsageError` (exit 2) naming the holder's pid. The lock is per process and
re-entrant within it. The kernel drops an flock when its holder dies, so a killed writer never
leaves a lock that blocks the next run; the lock file itself is removed on release.

A lock file records `PID HOST`. An flock outlives its writer when a child forked by the writer
inherited the descriptor (a process pool, a compiler's workers) and the writer was killed: the
file then names a dead pid while the flock is still held. Such a lock, and one whose file stays
empty or unreadable (a write that failed, a disk that was full), is stale: the next writer removes
it and takes a fresh one. A lock recorded on another host is never judged stale from here.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from hrirobust.core.errors import UsageError

_held: dict[str, tuple[int, int]] = {}
"""Resolved out path -> (fd of its lock file, how many times this process holds it)."""
_guard = threading.Lock()

BUSY = (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK)
"""flock's errnos for a lock held by someone else."""
WRITE_GRACE_S = 1.0
"""How long a held lock file may stay empty or unparsable before it counts as stale: a live
writer writes its record right after taking the flock, so only a failed write stays empty."""
TAKEOVERS = 3
"""Stale locks removed in one acquisition at most (a bound on the retry loop)."""


def lock_path(path: str | os.PathLike) -> Path:
    """The lock file of an output path: `.NAME.lock` beside it."""
    p = Path(os.path.abspath(path))
    return p.parent / f".{p.name}.lock"


def _host() -> str:
    # no spaces: the record is "PID HOST", split on whitespace
    return "".join(socket.gethostname().split()) or "localhost"


def _record(text: str) -> tuple[int, str | None] | None:
    """(pid, host) of a lock file's text; host None for a record without one; None if unparsable."""
    parts = text.split()
    if not text.endswith("\n"):  # a record is one write ending in a newline: this read caught part of it
        return None
    if len(parts) not in (1, 2) or not parts[0].isdigit() or int(parts[0]) <= 0:
        return None
    return int(parts[0]), parts[1] if len(parts) == 2 else None


def _read(lp: Path) -> str:
    try:
        return lp.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""


def _holder(lp: Path) -> str:
    rec = _record(_read(lp))
    return f"pid {rec[0]}" if rec else "another process"


def _alive(pid: int) -> bool:
    """Whether process `pid` runs on this host (a zombie, killed but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: it exists
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rpartition(")")[2].split()[:1] != ["Z"]


def _held_here(lp: Path) -> bool:
    """Whether a lock this process holds is the file `lp`."""
    try:
        st = os.stat(lp)
    except OSError:
        return False
    for fd, _ in list(_held.values()):
        with contextlib.suppress(OSError):
            held = os.fstat(fd)
            if (held.st_dev, held.st_ino) == (st.st_dev, st.st_ino):
                return True
    return False


def _stale(lp: Path) -> bool:
    """Whether the held lock `lp` has no live holder: its record names a dead process of this
    host (or this process, which does not hold it: a pid reused), or stays empty or unparsable
    for WRITE_GRACE_S."""
    deadline = time.monotonic() + WRITE_GRACE_S
    while True:
        rec = _record(_read(lp))
        if rec is not None:
            pid, host = rec
            if host is not None and host != _host():
                return False  # another machine's pid means nothing here
            if pid == os.getpid():  # ours only if held here under another name (a symlinked folder)
                return not _held_here(lp)
            return not _alive(pid)
        if not lp.exists() or time.monotonic() >= deadline:
            return True
        time.sleep(0.05)  # perhaps a writer between its flock and its record: let it write


def _take_over(lp: Path) -> bool:
    """Remove `lp` if it is stale; whether the caller should try to lock the path again.

    Judged and removed under an flock of the directory, so two writers taking over the same
    stale lock never remove each other's fresh one; the file is removed only if the path still
    names the inode judged stale, and that inode is still locked by someone.
    """
    try:
        dfd = os.open(lp.parent, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(dfd, fcntl.LOCK_EX)
        try:
            fd = os.open(lp, os.O_RDONLY)
        except FileNotFoundError:
            return True  # released meanwhile
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError as e:
                if e.errno not in BUSY:
                    return False
            else:
                return True  # released meanwhile: the ordinary path takes it
            if not _stale(lp):
                return False
            with contextlib.suppress(FileNotFoundError):
                if os.stat(lp).st_ino == os.fstat(fd).st_ino:
                    os.unlink(lp)
            return True
        finally:
            os.close(fd)
    except OSError:
        return False  # a file system without directory locks: refuse as for a live holder
    finally:
        os.close(dfd)


def _cannot(what: str, key: str, lp: Path, e: OSError, doing: str) -> UsageError:
    if e.errno in (errno.ENOSPC, errno.EDQUOT):
        why, fix = "no space left on the device" if e.errno == errno.ENOSPC else "disk quota exceeded", "free some space"
    else:
        why, fix = (e.strerror or str(e)).lower(), f"check {lp.parent}"
    return UsageError(f"{what} {key}: cannot {doing} its lock file {lp} ({why}); {fix} and run again")


def _acquire(key: str, lp: Path, what: str) -> int:
    try:
        lp.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _cannot(what, key, lp, e, "create the folder of") from None
    takeovers = 0
    while True:
        try:
            fd = os.open(lp, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise _cannot(what, key, lp, e, "create") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno not in BUSY:
                raise _cannot(what, key, lp, e, "lock") from None
            if takeovers < TAKEOVERS and _take_over(lp):
                takeovers += 1
                continue
            raise UsageError(
                f"{what} {key} is being written by another hrirobust process ({_holder(lp)}); "
                "wait for it to finish or choose another path"
            ) from None
        # The previous holder may have removed the file between our open and our flock: then
        # we hold a lock on an unlinked inode, so start over on the file now at that path.
        try:
            same = os.stat(lp).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            try:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()} {_host()}\n".encode())
            except OSError as e:
                # an empty lock would look stale to the next writer only after a grace period:
                # remove it (we hold it) rather than leave it behind
                with contextlib.suppress(OSError):
                    os.unlink(lp)
                os.close(fd)
                raise _cannot(what, key, lp, e, "write") from None
            return fd
        os.close(fd)


@contextlib.contextmanager
def writer_lock(path: str | os.PathLike, what: str = "--out") -> Iterator[None]:
    """Hold the writer lock of `path` for the duration of the block.

    A stale lock (its holder is dead, or its file was never written) is removed and taken.

    Args:
        path: the output path (artifact directory, file or checkpoint).
        what: how to name the path in the error (a flag).

    Raises:
        UsageError: another process holds it (the message names its pid), or the lock file
            cannot be created or written (the message names it and why: a full disk, ...).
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


def release_all() -> None:
    """Drop every writer lock this process holds and remove its file: for a process about to
    leave by `os._exit`, which runs no `finally`."""
    with _guard:
        for key, (fd, _) in _held.items():
            with contextlib.suppress(FileNotFoundError):
                os.unlink(lock_path(key))
            os.close(fd)
        _held.clear()


def held_elsewhere(path: str | os.PathLike) -> str | None:
    """"pid N" when another live process holds the writer lock of `path`, else None (a probe: it
    takes nothing and creates nothing; a stale lock counts as free, the next writer removes it)."""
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
        return None if _stale(lp) else _holder(lp)
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)
