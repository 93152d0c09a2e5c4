"""Torch device selection with errors that say what is available, and CPU thread counts."""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Iterator

from hrirobust.core.errors import UsageError


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run torch on `n` CPU threads inside the block (0: leave torch's setting), restoring the
    process-wide count after it.

    Acting with a small MLP on a batch of a few observations is fastest on one thread (extra
    threads wait on each other), while minibatch updates may gain from more."""
    import torch

    before = torch.get_num_threads()
    if n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


FREE_SHARE = 0.7
"""The idle share of a core's time that counts it as free (`free_cores`)."""


def usable_cores() -> list[int]:
    """The CPU cores this process may run on (its affinity; all of `os.cpu_count()` where the
    platform has no affinity)."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def load_average() -> float | None:
    """The 1-minute load average (runnable processes, machine-wide), or None where there is none."""
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return None


def _cpu_times() -> dict[int, tuple[int, int]] | None:
    """{cpu: (idle ticks, all ticks)} since boot from /proc/stat (None off Linux). Idle is
    idle + iowait; all is user + nice + system + idle + iowait + irq + softirq + steal (guest
    time is inside user already). Steal, time the hypervisor gave another guest, counts as busy."""
    try:
        with open("/proc/stat") as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    out = {}
    for line in lines:
        name, *fields = line.split()
        if name.startswith("cpu") and name[3:].isdigit() and len(fields) >= 4:
            t = [int(x) for x in fields[:8]]
            out[int(name[3:])] = (t[3] + (t[4] if len(t) > 4 else 0), sum(t))
    return out or None


def free_cores(sample_s: float = 0.15) -> int:
    """The CPU cores free for this process's threads now, at least 1: its usable cores
    (`usable_cores`, the affinity) less the work other processes keep on them.

    The work is measured, not guessed: two readings of /proc/stat `sample_s` apart give each
    usable core's idle share of that interval (idle and iowait; steal counts as busy); the
    shares are summed, and a core's worth counts as free from `FREE_SHARE` (70%) of it idle up:
    free = floor(idle + 0.3), so one core held by another process gives one core fewer, and a
    core a fifth busy (a shell, a short-lived job) is still free. A sample reacts to load at
    once, where the load average trails it by a minute; 0.15 s is long enough for the kernel's
    tick counters (100 Hz: 15 ticks a core) and short beside a training run. Where there is no
    /proc/stat (not Linux), the 1-minute load average stands in (idle = cores - load), and
    without one, every usable core counts as free.

    Call it while this process is idle, before its work starts: its own threads would count as
    busy (the sampling itself sleeps). A cgroup CPU quota (a container's `--cpus`) is not seen;
    time taken by niced processes counts as busy."""
    cores = usable_cores()
    before = _cpu_times()
    idle: float | None = None
    if before is not None:
        time.sleep(sample_s)
        after = _cpu_times() or {}
        shares = []
        for c in cores:
            if c in before and c in after:
                d_idle, d_all = after[c][0] - before[c][0], after[c][1] - before[c][1]
                shares.append(min(1.0, max(0.0, d_idle / d_all)) if d_all > 0 else 1.0)
        if shares:
            idle = sum(shares) * len(cores) / len(shares)  # cores without a /proc/stat line count as the mean
    if idle is None:
        load = load_average()
        idle = float(len(cores)) if load is None else len(cores) - load
    return max(1, min(len(cores), math.floor(idle + 1 - FREE_SHARE + 1e-9)))


def resolve_device(name: str | None = "auto"):
    """`torch.device` for "cpu", "cuda", "cuda:N", "mps" or "auto" (cuda when available)."""
    import torch

    name = (name or "auto").lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except RuntimeError as e:
        raise UsageError(f"--device {name!r} is not a torch device; use cpu, cuda, cuda:N or auto") from e
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UsageError(f"--device {name}: CUDA is not available here; use --device cpu")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise UsageError(f"--device {name}: only {torch.cuda.device_count()} CUDA device(s) here")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise UsageError(f"--device {name}: MPS is not available here; use --device cpu")
    return dev
