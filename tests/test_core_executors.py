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
