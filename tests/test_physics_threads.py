"""Threaded physics stepping (`hrirobust.envs.physics`) gives bit-identical results to one thread."""

from __future__ import annotations

import numpy as np
import pytest

from hrirobust.core.errors import UsageError
from hrirobust.envs.assistive.feeding import FeedingVecEnv
from hrirobust.envs.physics import ENV_VAR, physics_threads
from hrirobust.envs.reacher import ReacherVecEnv


def _run(env, actions):
    obs, _ = env.reset(seed=3)
    out = [obs if not isinstance(obs, dict) else obs["robot"]]
    for a in actions:
        obs, rew, *_ = env.step(a)
        out.append(obs if not isinstance(obs, dict) else obs["robot"])
        out.append(rew)
    env.close()
    return out


def test_reacher_threads_change_nothing():
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (7, 2)) for _ in range(60)]  # crosses an autoreset at step 50
    one = _run(ReacherVecEnv(7, physics_threads=1), acts)
    three = _run(ReacherVecEnv(7, physics_threads=3), acts)
    assert all(np.array_equal(a, b) for a, b in zip(one, three))


def test_assistive_threads_change_nothing():
    rng = np.random.default_rng(1)
    acts = [{"robot": rng.uniform(-1, 1, (3, 7)), "human": rng.uniform(-1, 1, (3, 3))} for _ in range(5)]
    one = _run(FeedingVecEnv(3, physics_threads=1), acts)
    two = _run(FeedingVecEnv(3, physics_threads=2), acts)
    assert all(np.array_equal(a, b) for a, b in zip(one, two))


def test_thread_count_resolution(monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert physics_threads(None, 16) == 1
    assert physics_threads(4, 2) == 2  # never more threads than envs
    monkeypatch.setenv(ENV_VAR, "2")
    assert physics_threads(None, 16) == 2
    monkeypatch.setenv(ENV_VAR, "two")
    with pytest.raises(UsageError, match=ENV_VAR):
        physics_threads(None, 16)
    with pytest.raises(UsageError, match="at least 1"):
        physics_threads(0, 16)


def test_bad_thread_env_var_is_a_usage_error(cli, monkeypatch, tmp_path):
    monkeypatch.setenv(ENV_VAR, "many")
    code, _, err = cli("policy-train", "--env", "hrirobust/Reacher-v0", "--steps", "64", "--num-envs", "2",
                       "--out", tmp_path / "p")
    assert code == 2 and ENV_VAR in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "p").exists()
