"""EPIC closed-form cases, the discriminator KL on Gaussians, saliency shapes and plots."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hrirobust.prefs.synthetic import synthetic_trajectories
from hrirobust.reward.evaluate import (
    KLConfig,
    action_columns,
    discriminator_kl,
    epic_distance,
    feature_transitions,
    plot_heatmap,
    saliency,
    spread,
    true_reward_on_features,
)
from hrirobust.reward.model import RewardNet

GAMMA = 0.9


def base_reward(s, a, s2):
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

    def shaped(s, a, s2):
        return 2.0 * base_reward(s, a, s2) + GAMMA * potential(s2) - potential(s) + 7.0

    d = epic_distance(base_reward, shaped, s, a, s2, rng, gamma=GAMMA)
    assert d < 1e-6
    # the raw Pearson distance is far from 0: shaping matters without canonicalisation
    raw = np.corrcoef(base_reward(s, a, s2), shaped(s, a, s2))[0, 1]
    assert np.sqrt((1 - raw) / 2) > 0.1


def test_epic_negation_and_symmetry(rng):
    s, a, s2 = coverage(rng)
    neg = lambda s, a, s2: -base_reward(s, a, s2)  # noqa: E731
    assert epic_distance(base_reward, neg, s, a, s2, np.random.default_rng(3), gamma=GAMMA) == pytest.approx(1.0, abs=1e-6)
    other = lambda s, a, s2: np.cos(s2[:, 0]) + a[:, 1]  # noqa: E731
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
    r_true = ft.reward(true)
    r_double = ft.reward(lambda x: 2 * true(x) + 1)
    assert epic_distance(r_true, r_double, ft.s, ft.a, ft.s2, rng) < 1e-6


def test_kl_of_two_gaussians(rng):
    # N(0, 1) vs N(1, 1): KL = 0.5 each way, symmetric 1.0; tolerance 0.3 for a finite sample
    p = rng.normal(0.0, 1.0, (3000, 1))
    q = rng.normal(1.0, 1.0, (3000, 1))
    res = discriminator_kl(p, q, KLConfig(hidden=(32, 32), max_epochs=30, patience=4))
    assert res["kl"] == pytest.approx(1.0, abs=0.3)
    assert res["kl_pq"] == pytest.approx(0.5, abs=0.2) and res["kl_qp"] == pytest.approx(0.5, abs=0.2)
    same = discriminator_kl(p, rng.normal(0.0, 1.0, (3000, 1)), KLConfig(hidden=(32, 32), max_epochs=30, patience=4))
    assert abs(same["kl"]) < 0.15


def test_saliency_shapes_and_values():
    torch.manual_seed(0)
    net = RewardNet(3, (8,))
    with torch.no_grad():  # a linear reward: the saliency is its weight at every step
        net.mlp[0].weight.copy_(torch.eye(8, 3))
        net.mlp[0].bias.fill_(10.0)
        net.mlp[2].weight.copy_(torch.tensor([[1.0, -2.0, 0.5, 0, 0, 0, 0, 0]]))
    x = np.random.default_rng(0).normal(size=(20, 3))
    g = saliency(net, x)
    assert g.shape == (20, 3)
    np.testing.assert_allclose(g, np.tile([1.0, -2.0, 0.5], (20, 1)), rtol=1e-6)
    sp = spread(x)
    assert set(sp) == {"std", "variance", "range"} and sp["range"].shape == (3,)


def test_heatmap_png(tmp_path):
    p = tmp_path / "s.png"
    plot_heatmap(p, np.random.default_rng(0).normal(size=(3, 10)), ["a", "b", "c"], "step", "t")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_feeding_true_reward_on_features_matches_the_env():
    """FeedingStaticHuman's reward recomputed from each step's feature row equals the env's."""
    from hrirobust.rl.vec import make_vec_env

    env = make_vec_env("hrirobust/FeedingStaticHuman-v0", 4)
    fn = true_reward_on_features("hrirobust/FeedingStaticHuman-v0", env.feature_names)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        _, rew, _, _, info = env.step(rng.uniform(-1, 1, (4, 7)))
        np.testing.assert_allclose(fn(info["features"]), rew, rtol=1e-5, atol=1e-4)
    env.close()
