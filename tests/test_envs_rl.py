"""Contract tests for the RL benchmark envs (Reacher, LunarLander) and their batched forms."""

from __future__ import annotations

import numpy as np
import pytest

from hrirobust.core.errors import UsageError
from hrirobust.envs import make, register_envs
from hrirobust.envs.features import TAGS, feature_columns
from hrirobust.envs.lunar import box2d_available
from hrirobust.envs.reacher import FEATURE_NAMES, FEATURE_TAGS, SUCCESS_DISTANCE, ReacherVecEnv
from hrirobust.rl.vec import make_vec_env

ENVS = ["hrirobust/Reacher-v0"] + (["hrirobust/LunarLander-v0"] if box2d_available() else [])


def _run(env_id, seed, steps=60):
    env = make(env_id)
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    infos = []
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        out.append(obs)
        infos.append((r, info))
        if term or trunc:
            obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
            out.append(obs)
    env.close()
    return np.array(out), infos, env


def test_envs_are_registered():
    ids = register_envs()
    assert "hrirobust/Reacher-v0" in ids and "hrirobust/LunarLander-v0" in ids


@pytest.mark.parametrize("env_id", ENVS)
def test_same_seed_same_trajectory(env_id):
    a, _, _ = _run(env_id, 3)
    b, _, _ = _run(env_id, 3)
    c, _, _ = _run(env_id, 4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:1], c[:1])  # initial states are randomised


@pytest.mark.parametrize("env_id", ENVS)
def test_observations_finite_and_in_space(env_id):
    # LunarLander: long enough that random flights touch the ground with both legs
    obs, _, env = _run(env_id, 0, 120 if "Reacher" in env_id else 300)
    assert np.isfinite(obs).all()
    assert all(env.observation_space.contains(o.astype(env.observation_space.dtype)) for o in obs)
    assert (obs.std(axis=0) > 0).all(), "an observation element is constant"


@pytest.mark.parametrize("env_id", ENVS)
def test_reward_is_sum_of_named_terms_and_features_are_named(env_id):
    _, infos, env = _run(env_id, 1, 80)
    names, tags = env.unwrapped.feature_names, env.unwrapped.feature_tags
    assert len(names) == len(tags) == len(set(names))
    assert set(tags) <= set(TAGS)
    for r, info in infos:
        assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-9)
        assert info["features"].shape == (len(names),) and info["features"].dtype == np.float32
        assert np.isfinite(info["features"]).all()
        assert isinstance(info["success"], bool)


def test_reacher_features_match_the_thesis():
    assert len(FEATURE_NAMES) == 13
    causal = [n for n, t in zip(FEATURE_NAMES, FEATURE_TAGS) if t == "causal"]
    assert causal == ["diff_x", "diff_y", "diff_z", "torque_1", "torque_2"]
    assert list(feature_columns(FEATURE_NAMES, FEATURE_TAGS, "causal")) == [0, 1, 2, 3, 4]
    env = make("hrirobust/Reacher-v0")
    obs, _ = env.reset(seed=0)
    a = np.array([0.3, -0.2])
    obs, r, _, _, info = env.step(a)
    f = dict(zip(FEATURE_NAMES, info["features"]))
    # the features are the observation's parts plus the action
    np.testing.assert_allclose([f["cos_1"], f["cos_2"], f["sin_1"], f["sin_2"]], obs[:4], rtol=1e-6)
    np.testing.assert_allclose([f["target_x"], f["target_y"]], obs[4:6], rtol=1e-6)
    np.testing.assert_allclose([f["vel_1"], f["vel_2"]], obs[6:8], rtol=1e-6)
    np.testing.assert_allclose([f["diff_x"], f["diff_y"]], obs[8:10], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose([f["torque_1"], f["torque_2"]], a, rtol=1e-6)
    dist = np.linalg.norm(info["features"][:3])
    assert r == pytest.approx(-dist - (a**2).sum(), rel=1e-5)
    assert info["success"] == (dist < SUCCESS_DISTANCE)


def test_reacher_vec_env_equals_single_env_step_for_step():
    single = make("hrirobust/Reacher-v0")
    vec = ReacherVecEnv(1)
    o1, _ = single.reset(seed=11)
    o2, _ = vec.reset(seed=11)
    np.testing.assert_array_equal(o1, o2[0])
    rng = np.random.default_rng(0)
    for t in range(50):
        a = rng.uniform(-1, 1, 2)
        s1, r1, _, tr1, i1 = single.step(a)
        s2, r2, _, tr2, i2 = vec.step(a[None])
        last = i2["final_obs"][0] if tr2[0] else s2[0]
        np.testing.assert_array_equal(s1, last)
        assert r1 == r2[0]
        np.testing.assert_allclose(i1["features"], i2["features"][0], atol=1e-7)
        assert tr1 == tr2[0] == (t == 49)


def test_vector_env_autoresets_in_the_same_step():
    env = make_vec_env("hrirobust/Reacher-v0", 4, max_episode_steps=5)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        nxt, _, term, trunc, info = env.step(np.zeros((4, 2), np.float32))
    assert trunc.all() and not term.any()
    assert info["features"].shape == (4, 13) and info["success"].shape == (4,)
    assert not np.allclose(info["final_obs"], nxt)  # the returned obs already starts a new episode


def test_unknown_env_is_a_usage_error():
    with pytest.raises(UsageError, match="hrirobust/Reacher-v0"):
        make_vec_env("hrirobust/Nope-v0", 2)


@pytest.mark.skipif(box2d_available(), reason="Box2D is installed")
def test_lunar_without_box2d_says_how_to_install():
    with pytest.raises(UsageError, match="box2d"):
        make("hrirobust/LunarLander-v0")


@pytest.mark.skipif(not box2d_available(), reason="needs Box2D")
def test_lunar_shaping_matches_gymnasium():
    import gymnasium as gym

    ours, ref = make("hrirobust/LunarLander-v0"), gym.make("LunarLander-v3")
    o1, _ = ours.reset(seed=2)
    o2, _ = ref.reset(seed=2)
    np.testing.assert_allclose(o1, o2)
    rng = np.random.default_rng(0)
    for _ in range(200):
        a = int(rng.integers(4))
        o1, r1, te1, tr1, info = ours.step(a)
        o2, r2, te2, tr2, _ = ref.step(a)
        np.testing.assert_allclose(o1, o2)
        if te2:  # gymnasium replaces the last reward by +-100; we add a terminal term
            assert info["reward_terms"]["terminal"] == r2
            break
        assert r1 == pytest.approx(r2, abs=1e-4)


@pytest.mark.skipif(not box2d_available(), reason="needs Box2D")
def test_lunar_features_and_reward_terms_match_the_thesis():
    from hrirobust.envs.lunar import FEATURE_NAMES as LN
    from hrirobust.envs.lunar import FEATURE_TAGS as LT
    from hrirobust.envs.lunar import shaping_potential

    causal = [n for n, t in zip(LN, LT) if t == "causal"]
    assert causal == ["x", "y", "vx", "vy", "angle", "leg_left", "leg_right", "action"]
    assert [n for n, t in zip(LN, LT) if t == "distractor"] == ["angular_velocity"]
    env = make("hrirobust/LunarLander-v0")
    prev, _ = env.reset(seed=5)
    for a in (0, 1, 2, 3, 2, 2):
        obs, r, term, _, info = env.step(a)
        f = dict(zip(LN, info["features"]))
        np.testing.assert_allclose([f[k] for k in ("x", "y", "vx", "vy", "angle")], obs[:5], rtol=1e-6)
        assert (f["angular_velocity"], f["leg_left"], f["leg_right"], f["action"]) == (obs[5], obs[6], obs[7], a)
        t = info["reward_terms"]
        # thesis §3.6: R = S(x) - S_prev(x) - 0.3 (main engine); side engines cost 0.03 as in gymnasium
        assert t["shaping"] == pytest.approx(float(shaping_potential(obs) - shaping_potential(prev)), abs=1e-9)
        assert t["fuel_main"] == (-0.3 if a == 2 else 0.0)
        assert t["fuel_side"] == (-0.03 if a in (1, 3) else 0.0)
        assert t["terminal"] == 0.0 and not term
        prev = obs
