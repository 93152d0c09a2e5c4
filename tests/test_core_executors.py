import importlib.util
import math

import pytest

from hrirobust.core.errors import UsageError
from hrirobust.core.executors import LocalExecutor, make_executor, parallel_map
from hrirobust.core.rng import spawn_seeds


def _work(x):
    return math.factorial(x) % 1000003


def test_local_inline_and_pool_agree():
    items = list(range(20, 40))
    expected = [_work(x) for x in items]
    assert parallel_map(_work, items, jobs=1) == expected
    assert parallel_map(_work, items, jobs=2) == expected
    with LocalExecutor(2, kind="thread") as ex:
        assert ex.map(_work, items) == expected


def test_errors_propagate():
    with LocalExecutor(1) as ex:
        with pytest.raises(ZeroDivisionError):
            ex.submit(lambda: 1 / 0).result()
    with pytest.raises(UsageError, match="--executor 'spark'"):
        make_executor("spark")
    with pytest.raises(UsageError, match="--jobs 0"):
        LocalExecutor(0)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray not installed")
def test_ray_map():
    # Ray workers import functions by module: use one they can import (not this test file)
    assert parallel_map(math.factorial, [5, 6, 7], executor="ray", jobs=2) == [120, 720, 5040]


def test_spawn_seeds_deterministic_and_distinct():
    a, b = spawn_seeds(0, 5), spawn_seeds(0, 5)
    assert a == b and len(set(a)) == 5


_ORPHAN_RUNNER = """
import os, sys, time
from hrirobust.core.executors import LocalExecutor

def main():
    ex = LocalExecutor(2)
    futs = [ex.submit(time.sleep, 60) for _ in range(2)]
    pool = ex._get_pool()
    while len(pool._processes) < 2:
        time.sleep(0.05)
    print(" ".join(str(p) for p in pool._processes), flush=True)
    time.sleep(60)

if __name__ == "__main__":
    main()
"""


def test_pool_workers_end_when_their_runner_is_killed(tmp_path):
    """A runner killed with SIGKILL cannot shut its pool down: its workers must not stay on."""
    import os
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "runner.py"
    script.write_text(_ORPHAN_RUNNER)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in proc.stdout.readline().split()]
        assert len(pids) == 2
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        deadline = time.time() + 10
        alive = pids
        while alive and time.time() < deadline:
            time.sleep(0.2)
            alive = [p for p in alive if _alive(p)]
        assert not alive, f"pool workers {alive} outlived their killed runner"
    finally:
        if proc.poll() is None:
            proc.kill()


def _alive(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by init) counts as gone
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False
