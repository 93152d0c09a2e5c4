"""`free_cores`: the usable cores less other processes' work, from /proc/stat or the load average."""

from __future__ import annotations

import pytest

from hrirobust.core import device


def _stat(idle_ticks: dict[int, int], total: int = 100) -> dict[int, tuple[int, int]]:
    return {c: (i, total) for c, i in idle_ticks.items()}


@pytest.fixture
def machine(monkeypatch):
    """Four usable cores; `set(idle shares per core)` fakes two /proc/stat readings 100 ticks apart."""
    monkeypatch.setattr(device, "usable_cores", lambda: [0, 1, 2, 3])
    monkeypatch.setattr(device.time, "sleep", lambda s: None)

    def set_shares(shares: dict[int, float] | None, load: float | None = None):
        readings = iter([None, None] if shares is None else
                        [_stat({c: 0 for c in shares}, 0), _stat({c: round(100 * s) for c, s in shares.items()})])
        monkeypatch.setattr(device, "_cpu_times", lambda: next(readings))
        monkeypatch.setattr(device, "load_average", lambda: load)

    return set_shares


@pytest.mark.parametrize("shares, free", [
    ({0: 1.0, 1: 1.0, 2: 1.0, 3: 1.0}, 4),   # quiet
    ({0: 1.0, 1: 1.0, 2: 1.0, 3: 0.0}, 3),   # one core held by another process
    ({0: 0.8, 1: 0.8, 2: 1.0, 3: 1.0}, 3),   # 0.4 of a core busy in all: 3.6 idle, one core's worth lost
    ({0: 0.9, 1: 1.0, 2: 1.0, 3: 1.0}, 4),   # a core a tenth busy is still free
    ({0: 0.0, 1: 0.0, 2: 0.0, 3: 0.0}, 1),   # all busy: at least one
])
def test_free_cores_from_proc_stat(machine, shares, free):
    machine(shares, load=0.0)  # the sample wins over the load average
    assert device.free_cores() == free


def test_free_cores_counts_only_usable_cores(machine):
    machine({0: 1.0, 1: 1.0, 2: 1.0, 3: 1.0, 4: 0.0, 5: 0.0})  # cores 4, 5 busy but outside the affinity
    assert device.free_cores() == 4


def test_free_cores_falls_back_to_the_load_average(machine):
    machine(None, load=1.2)
    assert device.free_cores() == 3  # 2.8 idle
    machine(None, load=9.0)
    assert device.free_cores() == 1
    machine(None, load=None)  # neither: every usable core
    assert device.free_cores() == 4


def test_usable_cores_is_the_affinity(monkeypatch):
    if not hasattr(device.os, "sched_getaffinity"):
        pytest.skip("no affinity on this platform")
    monkeypatch.setattr(device.os, "sched_getaffinity", lambda pid: {5, 2})
    assert device.usable_cores() == [2, 5]


def test_cpu_times_reads_this_machine():
    times = device._cpu_times()
    if times is None:
        pytest.skip("no /proc/stat")
    assert times and all(0 <= idle <= total for idle, total in times.values())
