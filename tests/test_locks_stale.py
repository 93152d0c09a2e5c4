"""Stale writer locks are taken over, live ones still refused, a full disk is one line."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time

import pytest
from helpers import one_line_error

from hrirobust.core import locks
from hrirobust.core.artifacts import write_artifact
from hrirobust.core.errors import UsageError
from hrirobust.core.locks import held_elsewhere, lock_path, writer_lock

# A writer that forks a child (as a process pool or a compiler's workers do): the child inherits
# the locked descriptor, so killing the writer leaves its flock held, by a pid not in the file.
FORKING = ("import os, sys, time; from hrirobust.core.locks import writer_lock\n"
           "with writer_lock(sys.argv[1]):\n"
           "    child = os.fork()\n"
           "    if child == 0:\n        time.sleep(60); os._exit(0)\n"
           "    print(child, flush=True); time.sleep(60)\n")
HOLD = ("import sys, time; from hrirobust.core.locks import writer_lock\n"
        "with writer_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(60)\n")
# A descriptor holding the flock of a lock file whose record is `argv[2]` (as an older writer whose
# pid write failed on a full disk, and which went on running, left it).
RAW = ("import fcntl, os, sys, time\n"
       "fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o644); fcntl.flock(fd, fcntl.LOCK_EX)\n"
       "os.write(fd, sys.argv[2].encode()); print('held', flush=True); time.sleep(60)\n")


@pytest.fixture
def out(tmp_path):
    return tmp_path / "runs" / "pol"


def _spawn(script, *args):
    proc = subprocess.Popen([sys.executable, "-c", script, *map(str, args)], stdout=subprocess.PIPE, text=True)
    return proc, proc.stdout.readline().strip()


def _end(proc):
    proc.kill()
    proc.wait()


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _takes_it(out):
    with write_artifact(out, "demo"):
        assert lock_path(out).read_text().split()[0] == str(os.getpid())
    assert sorted(p.name for p in out.parent.iterdir()) == ["pol"], "no lock file is left behind"


def test_a_lock_kept_by_a_killed_writers_child_is_taken_over(out):
    out.parent.mkdir(parents=True)
    writer, child = _spawn(FORKING, out)
    try:
        os.kill(writer.pid, signal.SIGKILL)
        writer.wait()
        assert lock_path(out).read_text().split()[0] == str(writer.pid)
        assert held_elsewhere(out) is None, "a dead writer's lock is not a live one"
        _takes_it(out)
    finally:
        os.kill(int(child), signal.SIGKILL)


def test_a_lock_file_naming_a_dead_pid_is_taken_over(out):
    out.parent.mkdir(parents=True)
    lock_path(out).write_text(f"{_dead_pid()}\n")
    assert held_elsewhere(out) is None
    _takes_it(out)


@pytest.mark.parametrize("text", ["", "garbage \u2603\n", "12 34 56\n"], ids=["empty", "garbage", "fields"])
def test_an_empty_or_unparsable_lock_is_taken_over(out, text):
    out.parent.mkdir(parents=True)
    lock_path(out).write_text(text)  # left by a killed writer: the flock went with it
    _takes_it(out)
    holder, said = _spawn(RAW, lock_path(out), text)  # the flock still held: stale after a grace
    try:
        assert said == "held"
        t0 = time.monotonic()
        _takes_it(out)
        assert time.monotonic() - t0 < 5
    finally:
        _end(holder)


def test_a_live_holder_is_still_refused(out):
    holder, said = _spawn(HOLD, out)
    try:
        assert said == "held"
        assert held_elsewhere(out) == f"pid {holder.pid}"
        with pytest.raises(UsageError, match=f"is being written by another hrirobust process \\(pid {holder.pid}\\)"):
            with writer_lock(out):
                pass
        assert lock_path(out).read_text().split()[0] == str(holder.pid), "the live lock is left alone"
    finally:
        _end(holder)


def test_a_lock_recorded_on_another_host_is_never_judged_stale(out):
    out.parent.mkdir(parents=True)
    pid = _dead_pid()
    holder, said = _spawn(RAW, lock_path(out), f"{pid} some-other-host\n")
    try:
        assert said == "held"
        with pytest.raises(UsageError, match=f"pid {pid}"):
            with writer_lock(out):
                pass
    finally:
        _end(holder)


def _full_disk(monkeypatch):
    """os.write fails with ENOSPC on lock files only."""
    real = os.write

    def write(fd, data):
        if os.readlink(f"/proc/self/fd/{fd}").endswith(".lock"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(locks.os, "write", write)


def test_a_full_disk_while_writing_the_lock_is_one_usage_error(out, monkeypatch):
    _full_disk(monkeypatch)
    with pytest.raises(UsageError, match="no space left") as e:
        with writer_lock(out):
            pass
    assert str(lock_path(out)) in str(e.value)
    assert not lock_path(out).exists(), "no empty lock is left behind"
    assert os.path.abspath(out) not in locks._held, "this process holds no lock on it"
    monkeypatch.undo()
    _takes_it(out)


def test_a_full_disk_while_writing_the_lock_exits_2_in_one_line(tmp_path, monkeypatch, cli):
    monkeypatch.chdir(tmp_path)
    _full_disk(monkeypatch)
    code, _, err = cli("policy-train", "--env", "hrirobust/Reacher-v0", "--steps", "16", "--out", "pol")
    one_line_error(code, err, "no space left", ".pol.lock")
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "nothing is left behind"


def test_the_same_lock_reached_by_another_name_in_this_process_is_refused(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").symlink_to(tmp_path / "a")
    with writer_lock(tmp_path / "a" / "pol"):
        with pytest.raises(UsageError, match=f"pid {os.getpid()}"):
            with writer_lock(tmp_path / "b" / "pol"):
                pass
        assert lock_path(tmp_path / "a" / "pol").exists(), "our own lock is not taken over"
