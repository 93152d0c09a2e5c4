"""Policy artifacts, rollouts with epsilon-greedy noise, evaluation and behaviour cloning."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hrirobust.core.errors import UsageError
from hrirobust.core.trajectories import load_trajectories, save_trajectories
from hrirobust.rl.bc import fit_bc
from hrirobust.rl.policies import (
    Policy,
    load_policies,
    load_policy,
    make_policies,
    save_policy,
    space_spec,
)
from hrirobust.rl.ppo import PPOConfig
from hrirobust.rl.rollout import evaluate, learned_returns, rollout
from hrirobust.rl.toy import TwoAgentVec
from hrirobust.rl.vec import make_vec_env

ENV = "hrirobust/Reacher-v0"


@pytest.fixture(scope="module")
def policy():
    env = make_vec_env(ENV, 2)
    torch.manual_seed(0)
    p = Policy(space_spec(env.single_observation_space), space_spec(env.single_action_space), (16, 16))
    p.update_obs_stats(np.random.default_rng(0).normal(size=(100, 10)))
    return p


def test_policy_artifact_round_trip(tmp_path, policy):
    save_policy(tmp_path / "pol", policy, ENV, metrics={"x": 1})
    q = load_policy(tmp_path / "pol")
    assert q.env_id == ENV and q.hidden == (16, 16)
    obs = np.random.default_rng(1).normal(size=(5, 10))
    np.testing.assert_array_equal(policy.act(obs), q.act(obs))
    a1 = policy.act(obs, deterministic=False, rng=np.random.default_rng(3))
    a2 = q.act(obs, deterministic=False, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(a1, a2)
    assert (np.abs(a1) <= 1).all() and a1.shape == (5, 2)
    import json

    meta = json.loads((tmp_path / "pol" / "manifest.json").read_text())["meta"]
    assert meta["env_id"] == ENV and meta["action_space"]["type"] == "box"
    assert meta["observation_space"]["shape"] == [10]


def test_load_policy_checks_kind_and_agent(tmp_path, policy):
    save_trajectories(tmp_path / "t", rollout(policy, ENV, 2, np.random.default_rng(0)))
    with pytest.raises(UsageError, match="'trajectories' artifact"):
        load_policy(tmp_path / "t")
    env = TwoAgentVec(2)
    save_policy(tmp_path / "two", make_policies(env, PPOConfig(hidden=(8,)), 0), "toy/TwoAgent")
    with pytest.raises(UsageError, match="--agent"):
        load_policy(tmp_path / "two")
    assert load_policy(tmp_path / "two", agent="human").obs_dim == 6
    assert set(load_policies(tmp_path / "two")[0]) == {"robot", "human"}


def test_rollout_shapes_features_and_determinism(policy):
    t1 = rollout(policy, ENV, 7, np.random.default_rng(5), epsilon=0.3, num_envs=3)
    t2 = rollout(policy, ENV, 7, np.random.default_rng(5), epsilon=0.3, num_envs=3)
    assert len(t1) == 7 and t1.obs.shape == (7, 50, 10) and t1.actions.shape == (7, 50, 2)
    assert t1.features.shape == (7, 50, 13) and (t1.lengths == 50).all()
    assert t1.feature_names[0] == "diff_x" and t1.env_id == ENV
    np.testing.assert_array_equal(t1.obs, t2.obs)
    np.testing.assert_allclose(t1.epsilon, 0.3)
    assert t1.success is not None and t1.success.dtype == bool
    # true rewards are the named terms: -|diff| - |action|^2
    f = t1.features
    np.testing.assert_allclose(t1.rewards, -np.linalg.norm(f[..., :3], axis=-1) - (f[..., 3:5] ** 2).sum(-1), rtol=1e-5)
    # next_obs of step t is obs of step t+1 within an episode
    np.testing.assert_allclose(t1.next_obs[:, :-1], t1.obs[:, 1:], rtol=1e-6)


def test_epsilon_one_is_uniform_random_and_zero_is_the_policy(policy):
    t0 = rollout(policy, ENV, 4, np.random.default_rng(0), epsilon=0.0)
    np.testing.assert_allclose(t0.actions[0], policy.act(t0.obs[0]), atol=1e-6)
    t1 = rollout(policy, ENV, 8, np.random.default_rng(0), epsilon=1.0)
    a = t1.actions.reshape(-1, 2)
    assert abs(a.mean()) < 0.05 and a.std() == pytest.approx(1 / np.sqrt(3), abs=0.03)
    assert not np.allclose(t1.actions[0], policy.act(t1.obs[0]), atol=1e-3)


def test_rollout_rejects_bad_epsilon(policy):
    with pytest.raises(UsageError, match="--epsilon"):
        rollout(policy, ENV, 2, np.random.default_rng(0), epsilon=1.5)


def test_evaluate_and_learned_return(policy, tmp_path):
    def dist_only(obs, act, nxt, feats):
        return -np.linalg.norm(feats[:, :3], axis=1)

    ev = evaluate(policy, ENV, 6, np.random.default_rng(0), reward_fn=dist_only)
    assert ev["episodes"] == 6 and "success_rate" in ev
    assert ev["learned_return_mean"] >= ev["true_return_mean"]  # the control cost is left out
    trajs = rollout(policy, ENV, 3, np.random.default_rng(0))
    save_trajectories(tmp_path / "tr", trajs)
    back = load_trajectories(tmp_path / "tr")
    np.testing.assert_allclose(learned_returns(back, dist_only),
                               -np.linalg.norm(back.features[..., :3], axis=-1).sum(1), rtol=1e-5)


def test_fit_bc_imitates_a_teacher():
    env = make_vec_env(ENV, 2)
    spec_o, spec_a = space_spec(env.single_observation_space), space_spec(env.single_action_space)
    torch.manual_seed(1)
    teacher = Policy(spec_o, spec_a, (16,))
    with torch.no_grad():
        for net in (teacher.actor_net, teacher.critic_net):
            net[-1].weight.mul_(100)
    obs = np.random.default_rng(0).normal(size=(2000, 10))
    acts = teacher.act(obs)
    student = Policy(spec_o, spec_a, (32, 32))
    losses = fit_bc(student, obs, acts, np.random.default_rng(0), epochs=30, kind="mse")
    assert losses[-1] < 0.3 * losses[0]
