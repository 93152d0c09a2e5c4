"""EPIC: closed-form cases on (s, a, s') rewards and on feature rewards, and the true rewards."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_prefs import synthetic_trajectories

from hrirobust.core.errors import UsageError
from hrirobust.reward.epic import (
    EpicConfig,
    action_columns,
    epic_distance,
    feature_transitions,
    no_features,
    on_features,
    true_reward_on_features,
)

GAMMA = 0.9


def base_reward(s, a, s2, features):
    assert features.shape == (len(s), 0)  # no FeatureFn: an empty features array
    return np.sin(s[:, 0]) * a[:, 0] + s2[:, 1] ** 2 - 0.5 * a[:, 1]


def potential(s):
    return 3.0 * s[:, 0] - s[:, 1] ** 3


def coverage(rng, n=2000):
    s = rng.normal(size=(n, 2))
    a = rng.normal(size=(n, 2))
    s2 = s + 0.1 * a + 0.05 * rng.normal(size=(n, 2))
    return s, a, s2


def test_epic_invariant_to_scale_and_shaping(rng):
    s, a, s2 = coverage(rng)

    def shaped(s, a, s2, f):
        return 2.0 * base_reward(s, a, s2, f) + GAMMA * potential(s2) - potential(s) + 7.0

    d = epic_distance(base_reward, shaped, s, a, s2, rng, gamma=GAMMA)
    assert d < 1e-6
    # the raw Pearson distance is far from 0: shaping matters without canonicalisation
    f = no_features(s, a, s2)
    raw = np.corrcoef(base_reward(s, a, s2, f), shaped(s, a, s2, f))[0, 1]
    assert np.sqrt((1 - raw) / 2) > 0.1


def test_epic_negation_and_symmetry(rng):
    s, a, s2 = coverage(rng)
    neg = lambda s, a, s2, f: -base_reward(s, a, s2, f)  # noqa: E731
    assert epic_distance(base_reward, neg, s, a, s2, np.random.default_rng(3), gamma=GAMMA) == pytest.approx(1.0, abs=1e-6)
    other = lambda s, a, s2, f: np.cos(s2[:, 0]) + a[:, 1]  # noqa: E731
    d1 = epic_distance(base_reward, other, s, a, s2, np.random.default_rng(4), gamma=GAMMA)
    d2 = epic_distance(other, base_reward, s, a, s2, np.random.default_rng(4), gamma=GAMMA)
    assert d1 == pytest.approx(d2, abs=1e-12)
    assert 0.05 < d1 < 0.95


def test_epic_on_feature_rewards(rng):
    trajs = synthetic_trajectories(30, 12, rng)
    cols = action_columns(trajs)
    assert [trajs.feature_names[c] for c in cols] == ["torque_1", "torque_2"]
    ft = feature_transitions(trajs)
    true = true_reward_on_features(trajs.env_id, trajs.feature_names)
    # the closed form reproduces the stored true rewards
    np.testing.assert_allclose(true(trajs.features[trajs.mask]), trajs.rewards[trajs.mask], rtol=1e-4, atol=1e-6)
    # a transition's feature row is rebuilt from its action and next state
    real = trajs.features[:, 1:][trajs.mask[:, 1:]]
    np.testing.assert_array_equal(ft.features(ft.s, ft.a, ft.s2), real)
    r_true = on_features(true)
    r_double = on_features(lambda x: 2 * true(x) + 1)
    assert epic_distance(r_true, r_double, ft.s, ft.a, ft.s2, rng, features=ft.features) < 1e-6
    r_neg = on_features(lambda x: -true(x))
    assert epic_distance(r_true, r_neg, ft.s, ft.a, ft.s2, rng, features=ft.features) == pytest.approx(1.0, abs=1e-6)


def test_epic_config_is_checked():
    with pytest.raises(UsageError, match="epic.gamma"):
        EpicConfig(gamma=1.5)
    with pytest.raises(UsageError, match="'samples'"):
        EpicConfig(samples=0)


@pytest.mark.parametrize("env_id", ["hrirobust/FeedingStaticHuman-v0", "hrirobust/ItchScratchingStaticHuman-v0"])
def test_true_reward_on_features_matches_the_env(env_id):
    """The static-human envs' reward recomputed from each step's feature row equals the env's, on
    random actions (for itch: the distance, action and velocity terms; contact terms below)."""
    from hrirobust.rl.vec import make_vec_env

    env = make_vec_env(env_id, 4)
    fn = true_reward_on_features(env_id, env.feature_names)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        _, rew, _, _, info = env.step(rng.uniform(-1, 1, (4, 7)))
        np.testing.assert_allclose(fn(info["features"]), rew, rtol=1e-5, atol=1e-4)
    env.close()


ITCH = "hrirobust/ItchScratchingStaticHuman-v0"


@pytest.mark.parametrize("weights", [None, "rigid"])
def test_itch_true_reward_on_features_matches_the_env_in_contact(weights):
    """... and on steps in contact with the arm, with the env's weights: a touch at the itch that
    scratches, pressing past 10 N (high_force), then pressing away from the itch (force_nontarget)."""
    import mujoco

    from hrirobust.envs.assistive.itch import ItchScratchingVecEnv, itch_local, place_tool

    env = ItchScratchingVecEnv(1, itch_s=0.75, itch_theta=0.0, reward_weights=weights)
    env.hold_still("human")  # the static person of the robot-only id
    names = list(env.feature_names)
    fn = true_reward_on_features(ITCH, names, reward_weights=weights)
    env.reset(seed=0)
    place_tool(env, 0, 0.01)
    m, d = env.model, env.datas[0]
    jdof = m.jnt_dofadr[m.actuator_trnid[env.r_act, 0]]
    seen = dict.fromkeys(("reward_scratch", "reward_high_force", "reward_force_nontarget"), 0.0)
    for k in range(10):
        a = np.zeros(7)
        if k:  # drive the tip into the skin along its normal
            normal = env.limb_mat[0] @ np.array([np.cos(env.itch_theta[0]), np.sin(env.itch_theta[0]), 0.0])
            jp = np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jp, None, env.tool_site)
            J = jp[:, jdof]
            a = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), -normal)
            a = a / np.abs(a).max()
        if k == 5:  # the itch moves 5 cm up the forearm: the contact is no longer at the target
            env.itch_limb[0], env.itch_pt[0] = (v[0] for v in itch_local(np.array([0.65]), np.array([0.0])))
        _, _, _, _, info = env.step({"robot": a[None], "human": np.zeros((1, env.act_dims["human"]))})
        terms = info["reward_terms"]
        for t in seen:
            seen[t] = min(seen[t], -abs(terms[t][0]))
        for f in ("force_at_target", "force_nonarm"):
            assert info["features"][0, names.index(f)] == pytest.approx(info[f][0], rel=1e-6)
        np.testing.assert_allclose(fn(info["features"]), sum(terms.values()), rtol=1e-5, atol=1e-4)
    assert all(v < 0 for v in seen.values()), seen  # every force term was exercised
    env.close()


def test_itch_true_reward_needs_the_force_features():
    from hrirobust.envs.assistive.itch import ItchScratchingVecEnv

    names = [n for n in ItchScratchingVecEnv.feature_names if n not in ("force_at_target", "force_nonarm")]
    with pytest.raises(UsageError, match="regenerate"):
        true_reward_on_features(ITCH, names)
    with pytest.raises(UsageError, match="reward_weights"):
        true_reward_on_features(ITCH, ItchScratchingVecEnv.feature_names, reward_weights="nope")
    with pytest.raises(UsageError, match="human's action"):
        true_reward_on_features("hrirobust/ItchScratching-v0", ItchScratchingVecEnv.feature_names)
