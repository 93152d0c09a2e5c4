"""SAC: a tiny continuous task solved, resume after a kill equal to an uninterrupted run, Polyak
targets, the temperature's pull towards the target entropy, the policy artifact and policy-train."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from hrirobust.core.errors import UsageError
from hrirobust.rl.replay import ReplayBuffer
from hrirobust.rl.rollout import rollout_env
from hrirobust.rl.sac import SACConfig, SACState, polyak, sac_update, train_sac
from hrirobust.rl.sac_policy import SACPolicy, make_sac_policy
from hrirobust.rl.toy import PointGoalVec

TINY = SACConfig(total_steps=3000, num_envs=8, learning_starts=200, batch_size=64, hidden=(32, 32), lr=3e-3,
                 gradient_steps=2, iteration_steps=400, checkpoint_every=0)


class _Kill(Exception):
    pass


def _policy(seed=0, **kw) -> SACPolicy:
    env = PointGoalVec(4)
    return make_sac_policy(env.single_observation_space, env.single_action_space,
                           dataclasses.replace(TINY, **kw), seed)


def _batch(n=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.randn(n, 4, generator=g), "actions": torch.rand(n, 2, generator=g) * 2 - 1,
            "rewards": torch.randn(n, generator=g), "next_obs": torch.randn(n, 4, generator=g),
            "terminated": (torch.rand(n, generator=g) < 0.1).float()}


def test_sac_solves_point_goal():
    res = train_sac(PointGoalVec(8), TINY, 0)
    pol = res.policies["agent"]
    tr = rollout_env(pol, PointGoalVec(16), 32, np.random.default_rng(1))
    rand = rollout_env(_policy(5), PointGoalVec(16), 32, np.random.default_rng(1))  # an untrained actor
    assert tr.success.mean() >= 0.8
    assert tr.returns.mean() > -8.0 > rand.returns.mean()
    assert res.global_step == 3200 and res.gradient_steps == 2 * (400 - 200 // 8)
    assert res.history[-1]["rollout/ep_return"] > res.history[0]["rollout/ep_return"] + 5


def test_resume_after_kill_equals_an_uninterrupted_run(tmp_path):
    cfg = dataclasses.replace(TINY, total_steps=1200, iteration_steps=200, checkpoint_every=2, hidden=(16,))

    def kill_at_3(it, row):
        if it == 3:
            raise _Kill

    ckpt = tmp_path / "run.ckpt"
    with pytest.raises(_Kill):
        train_sac(PointGoalVec(8), cfg, 0, checkpoint=ckpt, callback=kill_at_3)
    assert (ckpt / "manifest.json").exists()  # the checkpoint of iteration 2 survived the kill
    resumed = train_sac(PointGoalVec(8), cfg, 0, checkpoint=ckpt)
    whole = train_sac(PointGoalVec(8), cfg, 0, checkpoint=tmp_path / "other.ckpt")
    assert resumed.resumed_from == 2 and whole.resumed_from == 0
    assert resumed.gradient_steps == whole.gradient_steps
    a, b = resumed.policies["agent"].state_dict(), whole.policies["agent"].state_dict()
    assert set(a) == set(b)
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    def strip(history):
        return [{k: v for k, v in row.items() if not k.startswith("time/")} for row in history]

    assert strip(resumed.history) == strip(whole.history)
    with pytest.raises(UsageError, match="different config"):
        train_sac(PointGoalVec(8), dataclasses.replace(cfg, tau=0.5), 0, checkpoint=ckpt)


def test_targets_move_by_polyak_after_one_update():
    cfg = dataclasses.replace(TINY, tau=0.1)
    pol = _policy()
    st = SACState.create(pol, cfg)
    with torch.no_grad():  # a target apart from the online critics, so the average is visible
        for t in st.target:
            t.add_(torch.randn(t.shape, generator=torch.Generator().manual_seed(1)))
    old = [t.clone() for t in st.target]
    sac_update(pol, st, _batch(), cfg, torch.Generator().manual_seed(0))
    online = pol.critic_parameters()
    for t, o, new in zip(old, online, st.target):
        assert not torch.equal(o.detach(), t)  # the critics moved in the update
        torch.testing.assert_close(new, cfg.tau * o.detach() + (1 - cfg.tau) * t, rtol=1e-6, atol=1e-7)
    a, b = [torch.zeros(3)], [torch.ones(3)]
    polyak(a, b, 0.25)
    assert torch.equal(a[0], torch.full((3,), 0.25))


@pytest.mark.parametrize("target_entropy,direction", [(5.0, 1), (-20.0, -1)])
def test_temperature_moves_toward_the_target_entropy(target_entropy, direction):
    """Entropy below the target raises alpha; above it lowers alpha (alpha's loss gradient is
    E[log pi] + target = target - entropy)."""
    cfg = dataclasses.replace(TINY, target_entropy=target_entropy, lr=1e-2)
    pol = _policy()
    st = SACState.create(pol, cfg)
    gen = torch.Generator().manual_seed(0)
    rows = torch.stack([sac_update(pol, st, _batch(seed=i), cfg, gen) for i in range(20)])
    entropy, alpha = rows[:, 4], rows[:, 3]
    assert bool(((entropy < target_entropy) if direction > 0 else (entropy > target_entropy)).all())
    assert direction * (float(st.log_alpha.detach().exp()) - 1.0) > 0.1
    assert bool((direction * alpha.diff() > 0).all())  # every update moved it the same way


def test_default_target_entropy_is_minus_act_dim_and_fixed_alpha_stays():
    pol = _policy()
    assert SACState.create(pol, TINY).target_entropy == -2.0
    cfg = dataclasses.replace(TINY, autotune=False, alpha_init=0.3)
    st = SACState.create(pol, cfg)
    sac_update(pol, st, _batch(), cfg, torch.Generator().manual_seed(0))
    assert math.isclose(float(st.log_alpha.detach().exp()), 0.3, rel_tol=1e-6)


def test_squashed_log_prob_matches_the_change_of_variables():
    pol = _policy()
    x = torch.randn(5000, 4)
    torch.manual_seed(0)
    a, logp = pol.sample(x[:1].expand(5000, -1), torch.Generator().manual_seed(0))
    mu, log_std = pol.actor_out(x[:1])
    u = torch.atanh(a.clamp(-1 + 1e-6, 1 - 1e-6))
    ref = torch.distributions.Normal(mu, log_std.exp()).log_prob(u).sum(-1) - torch.log(1 - a.square() + 1e-6).sum(-1)
    torch.testing.assert_close(logp, ref, rtol=1e-3, atol=1e-3)
    assert float(a.detach().abs().max()) <= 1.0


def test_replay_buffer_wraps_and_round_trips():
    buf = ReplayBuffer(5, 1, 1)
    for i in range(3):
        v = torch.tensor([[2.0 * i], [2.0 * i + 1]])
        buf.add(obs=v, actions=v, rewards=v[:, 0], next_obs=v, terminated=torch.zeros(2))
    assert len(buf) == 5 and buf.pos == 1
    assert buf.data["obs"][:, 0].tolist() == [5.0, 1.0, 2.0, 3.0, 4.0]  # 0 was overwritten by 5
    other = ReplayBuffer(5, 1, 1)
    other.load_state_dict(buf.state_dict())
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    assert torch.equal(buf.sample(7, g1)["obs"], other.sample(7, g2)["obs"])


def test_policy_artifact_round_trips_and_acts_with_tanh_mean(tmp_path):
    from hrirobust.rl.policies import load_policy, save_policy

    pol = _policy()
    save_policy(tmp_path / "p", pol, "toy/PointGoal", config=TINY)
    back = load_policy(tmp_path / "p")
    assert isinstance(back, SACPolicy) and back.env_id == "toy/PointGoal"
    obs = np.random.default_rng(0).normal(size=(6, 4))
    with torch.no_grad():
        want = torch.tanh(pol.actor_out(torch.as_tensor(obs, dtype=torch.float32))[0]).numpy()
    np.testing.assert_allclose(back.act(obs), want, rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="rng"):
        back.act(obs, deterministic=False)
    assert back.act(obs, deterministic=False, rng=np.random.default_rng(0)).shape == (6, 2)


def test_sac_refuses_discrete_actions_and_two_agents():
    from hrirobust.rl.toy import TwoAgentVec

    with pytest.raises(UsageError, match="Box"):
        train_sac(PointGoalVec(8, discrete=True), TINY, 0)
    with pytest.raises(UsageError, match="agents"):
        train_sac(TwoAgentVec(8), TINY, 0)


def test_a_learned_reward_replaces_the_env_reward():
    calls = []

    def go_right(obs, action, next_obs, features):
        calls.append((obs.shape, action.shape, next_obs.shape, features.shape))
        return next_obs[:, 0]

    cfg = dataclasses.replace(TINY, total_steps=2400)
    res = train_sac(PointGoalVec(8), cfg, 0, reward_fn=go_right)
    assert calls[0] == ((8, 4), (8, 2), (8, 4), (8, 4))
    assert "rollout/ep_learned_return" in res.history[-1]
    tr = rollout_env(res.policies["agent"], PointGoalVec(16), 16, np.random.default_rng(0))
    assert tr.next_obs[np.arange(len(tr)), tr.lengths - 1, 0].mean() > 1.0  # it walks right


def test_policy_train_algo_sac_resolves_its_section_and_preset():
    from hrirobust.rl.train import SAC_PRESETS, resolve_train_config

    cfg = resolve_train_config(None, ["sac.tau=0.01"], env="hrirobust/Reacher-v0", algo="sac", total_steps=5000,
                               num_envs=2)
    assert cfg.algo == "sac" and cfg.sac.total_steps == 5000 and cfg.sac.num_envs == 2 and cfg.sac.tau == 0.01
    assert cfg.sac.learning_starts == SAC_PRESETS["hrirobust/Reacher-v0"]["learning_starts"]
    assert cfg.ppo.total_steps != 5000  # the flags set the chosen algorithm's section only
    with pytest.raises(UsageError, match="algo"):
        resolve_train_config(None, ["algo=td3"])


def test_policy_train_and_eval_a_sac_policy_through_the_cli(tmp_path, cli):
    from hrirobust.core.artifacts import load_artifact

    out = tmp_path / "sac"
    code, _, err = cli("policy-train", "--env", "hrirobust/Reacher-v0", "--algo", "sac", "--steps", "400",
                       "--set", "sac.learning_starts=100", "--set", "sac.batch_size=32", "--set", "sac.hidden=[16]",
                       "--set", "eval_episodes=2", "--out", out, "--format", "json")
    assert code == 0, err
    art = load_artifact(out, "policy")
    assert art.meta["algo"] == "sac" and art.config["algo"] == "sac"
    # the preset: 4 envs, 3 updates every 2 vector steps once more than 100 env steps are stored
    assert art.metrics["env_steps"] == 400
    assert art.metrics["gradient_steps"] == 3 * len([k for k in range(1, 101) if k % 2 == 0 and 4 * k > 100])
    assert not (tmp_path / "sac.ckpt").exists()
    code, text, err = cli("policy-eval", "--policy", out, "--episodes", "2", "--format", "json")
    assert code == 0, err
    assert "true_return_mean" in json.loads(text)
    code, _, err = cli("policy-train", "--env", "hrirobust/Reacher-v0", "--algo", "ppo", "--init", out,
                       "--steps", "64", "--out", tmp_path / "ppo")
    assert code == 2 and "sac policy" in err


def test_reward_iterate_fine_tunes_a_sac_policy(tmp_path, cli):
    import gymnasium as gym

    from hrirobust.core.artifacts import load_artifact
    from hrirobust.prefs.dataset import load_dataset
    from hrirobust.reward.fit import FitConfig
    from hrirobust.reward.iterate import IterateConfig, iterate
    from hrirobust.rl.policies import load_policy, save_policy, space_spec

    obs = gym.spaces.Box(-np.inf, np.inf, (10,), np.float64)
    act = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    save_policy(tmp_path / "pol", SACPolicy(space_spec(obs), space_spec(act), (16, 16)), "hrirobust/Reacher-v0")
    assert cli("prefs-generate", "--policy", tmp_path / "pol", "--size", "8", "--val", "4", "--test", "4",
               "--epsilons", "0,1", "--seed", "1", "--out", tmp_path / "prefs")[0] == 0
    assert cli("reward-fit", "--prefs", tmp_path / "prefs", "--hidden", "8,4", "--max-epochs", "2",
               "--out", tmp_path / "r")[0] == 0
    code, _, err = cli("reward-iterate", "--prefs", tmp_path / "prefs", "--reward", tmp_path / "r", "--policy",
                       tmp_path / "pol", "--algo", "ppo", "--rounds", "1", "--out", tmp_path / "bad")
    assert code == 2 and "sac policy" in err
    cfg = IterateConfig(rounds=1, new=3, reward_epochs=1, policy_iterations=2, eval_episodes=2, algo="sac")
    iterate(load_dataset(tmp_path / "prefs"), tmp_path / "r", tmp_path / "pol", FitConfig(hidden=(8, 4)), cfg,
            tmp_path / "it", policy_sets=["sac.learning_starts=0", "sac.batch_size=32"])
    art = load_artifact(tmp_path / "it" / "round-1" / "policy", "policy")
    assert art.config["algo"] == "sac" and art.config["init"] == str(tmp_path / "pol")
    assert art.metrics["env_steps"] == 2 * 100 and art.metrics["gradient_steps"] == 3 * (2 * 100 // 4 // 2)
    assert isinstance(load_policy(tmp_path / "it" / "round-1" / "policy"), SACPolicy)
