"""The env contract, over every id `register_envs()` returns (dm_control's `suite_test.py` habit).

A new env registered under `hrirobust.envs` gets these tests without editing this file:
gymnasium's `check_env`, same seed -> same trajectory, randomised starts, finite observations
inside the observation space, named features, and a reward that is the sum of the named terms
in `info["reward_terms"]` (DESIGN.md). Ids with a `vector_entry_point` also get the batched
contract: a batch of one equals the single env step for step, and same-step autoreset.
"""

from __future__ import annotations

import copy
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hrirobust.envs import make, register_envs
from hrirobust.envs.features import TAGS
from hrirobust.envs.lunar import box2d_available

IDS = register_envs()
VEC_IDS = [i for i in IDS if gym.spec(i).vector_entry_point is not None]
STEPS = 24
"""Steps per rollout: enough to cross an episode boundary of the shortest env (Driving, 10)."""

# check_env's advice that does not apply: unbounded state observations, and the driving
# controls' physical units (steer rad, accel m/s^2)
_ADVICE = re.compile(r"infinity|symmetric and normalized space")


def _make(env_id: str, **kwargs) -> gym.Env:
    if env_id == "hrirobust/LunarLander-v0" and not box2d_available():
        pytest.skip("needs Box2D")
    return make(env_id, **kwargs)


def _actions(space: gym.Space, n: int, seed: int) -> list:
    space = copy.deepcopy(space)
    space.seed(seed)
    return [space.sample() for _ in range(n)]


def _leaves(x) -> list[np.ndarray]:
    """Arrays of a nested observation / info value, dict keys in sorted order."""
    if isinstance(x, dict):
        return [leaf for k in sorted(x) for leaf in _leaves(x[k])]
    return [np.asarray(x)]


def _rollout(env: gym.Env, seed: int, actions: list) -> list[tuple]:
    """(obs, reward, terminated, truncated, info) per step, from `reset(seed)`; an ended episode
    is followed by an unseeded reset, which continues the env's own generator."""
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id):
    env = _make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    advice = [str(w.message) for w in caught if not _ADVICE.search(str(w.message))]
    assert advice == []
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_trajectory_and_random_starts(env_id):
    a_env, b_env = _make(env_id), _make(env_id)
    actions = _actions(a_env.action_space, STEPS, seed=0)
    a, b = _rollout(a_env, 5, actions), _rollout(b_env, 5, actions)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x[1:4] == y[1:4]  # reward, terminated, truncated
        for u, v in zip(_leaves(x[0]) + _leaves(x[4].get("features", [])),
                        _leaves(y[0]) + _leaves(y[4].get("features", []))):
            np.testing.assert_array_equal(u, v)
    first = [_leaves(a_env.reset(seed=s)[0]) for s in (0, 1)]
    assert any(not np.array_equal(u, v) for u, v in zip(*first)), "reset(seed) does not randomise the start"


@pytest.mark.parametrize("env_id", IDS)
def test_observations_finite_and_inside_the_space(env_id):
    env = _make(env_id)
    space = env.observation_space
    steps = _rollout(env, 0, _actions(env.action_space, STEPS, seed=1))
    for obs, r, *_ in steps:
        assert all(np.isfinite(leaf).all() for leaf in _leaves(obs))
        assert space.contains(obs), f"{obs} is outside {space}"
        assert np.isfinite(r)


@pytest.mark.parametrize("env_id", IDS)
def test_named_features_and_reward_is_sum_of_its_terms(env_id):
    env = _make(env_id)
    base = env.unwrapped
    names, tags, terms = base.feature_names, base.feature_tags, base.reward_terms
    assert len(names) == len(tags) == len(set(names)) > 0
    assert set(tags) <= set(TAGS)
    assert len(terms) == len(set(terms)) > 0
    stepped = [s for s in _rollout(env, 2, _actions(env.action_space, STEPS, seed=2)) if "reward_terms" in s[4]]
    assert len(stepped) == STEPS, "every step reports info['reward_terms']"
    for _, r, _, _, info in stepped:
        assert set(info["reward_terms"]) == set(terms)
        assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-9)
        f = info["features"]
        assert f.shape == (len(names),) and f.dtype == np.float32 and np.isfinite(f).all()


def _vec(env_id: str, n: int, max_episode_steps: int | None = None) -> gym.vector.VectorEnv:
    kw = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)


def _row(x, i: int = 0):
    return {k: _row(v, i) for k, v in x.items()} if isinstance(x, dict) else np.asarray(x)[i]


@pytest.mark.parametrize("env_id", VEC_IDS)
def test_batch_of_one_equals_the_single_env(env_id):
    single, vec = _make(env_id), _vec(env_id, 1)
    o1, _ = single.reset(seed=4)
    o2, _ = vec.reset(seed=4)
    for u, v in zip(_leaves(o1), _leaves(_row(o2))):
        np.testing.assert_array_equal(u, v)
    for a in _actions(single.action_space, 6, seed=3):
        o1, r1, _, _, i1 = single.step(a)
        batched = {k: np.asarray(v)[None] for k, v in a.items()} if isinstance(a, dict) else np.asarray(a)[None]
        o2, r2, _, _, i2 = vec.step(batched)
        for u, v in zip(_leaves(o1), _leaves(_row(o2))):
            np.testing.assert_array_equal(u, v)
        assert r1 == r2[0]
        np.testing.assert_array_equal(i1["features"], i2["features"][0])
    vec.close()


@pytest.mark.parametrize("env_id", VEC_IDS)
def test_batch_autoresets_in_the_same_step(env_id):
    n, horizon = 2, 3
    vec = _vec(env_id, n, max_episode_steps=horizon)
    base = vec.unwrapped
    obs, _ = vec.reset(seed=0)
    assert vec.observation_space.contains(obs)
    for t, a in enumerate(_actions(vec.action_space, horizon + 1, seed=5), 1):
        obs, rew, term, trunc, info = vec.step(a)
        assert vec.observation_space.contains(obs)
        assert rew.shape == (n,) and np.isfinite(rew).all()
        np.testing.assert_allclose(rew, np.sum(list(info["reward_terms"].values()), axis=0), atol=1e-9)
        assert info["features"].shape == (n, len(base.feature_names))
        assert not term.any() and trunc.all() == (t == horizon)
        if t == horizon:
            final = info["final_obs"]
            assert vec.single_observation_space.contains(_row(final, 0))
            # the returned observation already starts the next episode
            assert any(not np.array_equal(u, v) for u, v in zip(_leaves(final), _leaves(obs)))
    vec.close()


@pytest.mark.parametrize("env_id,kwargs,needle", [
    ("hrirobust/Driving-v0", {"weights": {"sped": 1.0}}, "sped"),
    ("hrirobust/Driving-v0", {"distribution": "moon"}, "moon"),
    ("hrirobust/ItchScratching-v0", {"itch_mode": "sideways"}, "sideways"),
    ("hrirobust/ItchScratching-v0", {"itch_region": "q9"}, "q9"),
])
def test_bad_env_parameters_are_usage_errors(env_id, kwargs, needle):
    from hrirobust.core.errors import UsageError

    with pytest.raises(UsageError, match=needle):
        make(env_id, **kwargs)
