"""PPO: learning on tiny tasks, resume after a kill, the reward / auxiliary-loss hooks, two agents."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from hrirobust.core.errors import UsageError
from hrirobust.rl.bc import bc_aux_loss
from hrirobust.rl.ppo import PPOConfig, make_policies, train_ppo
from hrirobust.rl.rollout import _collect
from hrirobust.rl.toy import PointGoalVec, TwoAgentVec

TINY = PPOConfig(total_steps=12288, num_envs=16, n_steps=64, epochs=4, minibatch_size=256, gamma=0.9,
                 lr=1e-3, hidden=(32, 32), checkpoint_every=0)


def _eval(policy, env, n=32, seed=0):
    return _collect(policy, env, "toy", n, np.random.default_rng(seed), 0.0, True)


@pytest.mark.parametrize("discrete", [False, True])
def test_ppo_learns_point_goal(discrete):
    cfg = dataclasses.replace(TINY, lr=3e-3 if discrete else 1e-3)
    env = PointGoalVec(16, discrete=discrete)
    before = _eval(make_policies(env, cfg, 0)["agent"], PointGoalVec(16, discrete=discrete))
    res = train_ppo(env, cfg, 0)
    after = _eval(res.policies["agent"], PointGoalVec(16, discrete=discrete))
    assert res.global_step == cfg.total_steps
    # an untrained policy barely moves (about -18); a learned one walks to the goal
    assert after.returns.mean() > before.returns.mean() + 6
    assert after.returns.mean() > -8.5
    assert after.success.mean() > 0.3


def test_ppo_is_deterministic_under_seed():
    cfg = dataclasses.replace(TINY, total_steps=2048)
    a = train_ppo(PointGoalVec(16), cfg, 3).policies["agent"].state_dict()
    b = train_ppo(PointGoalVec(16), cfg, 3).policies["agent"].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


class _Kill(Exception):
    pass


def test_resume_after_kill_continues_from_checkpoint(tmp_path):
    cfg = dataclasses.replace(TINY, total_steps=6 * 1024, checkpoint_every=2)
    ckpt = tmp_path / "run.ckpt"

    def kill_at_3(it, row):
        if it == 3:
            raise _Kill

    with pytest.raises(_Kill):
        train_ppo(PointGoalVec(16), cfg, 0, checkpoint=ckpt, callback=kill_at_3)
    assert (ckpt / "manifest.json").exists()  # the checkpoint of iteration 2 survived the kill
    seen = []
    res = train_ppo(PointGoalVec(16), cfg, 0, checkpoint=ckpt, callback=lambda it, row: seen.append(it))
    assert res.resumed_from == 2
    assert seen == [3, 4, 5, 6]
    assert res.global_step == cfg.total_steps
    assert [h["iteration"] for h in res.history] == [1, 2, 3, 4, 5, 6]
    with pytest.raises(UsageError, match="different config"):
        train_ppo(PointGoalVec(16), dataclasses.replace(cfg, lr=1e-2), 0, checkpoint=ckpt)


def test_custom_reward_callable_replaces_env_reward():
    calls = []

    def go_right(obs, action, next_obs, features):
        calls.append((obs.shape, action.shape, next_obs.shape, features.shape))
        return next_obs[:, 0]  # reward = x position, whatever the goal

    res = train_ppo(PointGoalVec(16), TINY, 0, reward_fn=go_right)
    assert calls[0] == ((16, 4), (16, 2), (16, 4), (16, 4))  # whole batch of envs at once
    assert len(calls) == TINY.total_steps // 16
    tr = _eval(res.policies["agent"], PointGoalVec(16))
    final_x = tr.next_obs[np.arange(len(tr)), tr.lengths - 1, 0]
    assert final_x.mean() > 1.0  # it learned to walk right (the env reward would not teach that)
    assert "rollout/ep_learned_return" in res.history[-1]


def test_aux_bc_loss_pulls_policy_towards_expert():
    env = PointGoalVec(16)
    cfg = dataclasses.replace(TINY, total_steps=4096, lr=3e-3)
    expert = make_policies(env, cfg, 99)["agent"]
    with torch.no_grad():  # a confident expert that always pushes towards (+1, -1)
        expert.biases[-1][0].copy_(torch.tensor([[2.0, -2.0]]))
    obs = np.random.default_rng(0).uniform(-1, 1, (256, 4))

    def gap(p):
        return float(np.abs(p.act(obs) - expert.act(obs)).mean())

    plain = train_ppo(PointGoalVec(16), cfg, 0).policies["agent"]
    bc = train_ppo(PointGoalVec(16), cfg, 0, aux_loss=bc_aux_loss(expert, weight=5.0, kind="mse"))
    assert "train/aux_loss" in bc.history[-1]
    assert gap(bc.policies["agent"]) < 0.25 < gap(plain)


def test_two_agents_train_on_per_agent_rewards():
    cfg = dataclasses.replace(TINY, total_steps=20480, reward_mode="per_agent")
    env = TwoAgentVec(16)
    before = make_policies(env, cfg, 0)
    res = train_ppo(env, cfg, 0)
    assert set(res.policies) == {"robot", "human"}
    assert any(k.startswith("train/robot/") for k in res.history[-1])

    def returns(pols):
        e = TwoAgentVec(16)
        obs, _ = e.reset(seed=5)
        tot = {"robot": 0.0, "human": 0.0}
        for _ in range(20):
            act = {k: pols[k].act(obs[k]) for k in pols}
            obs, _, _, _, info = e.step(act)
            for k in tot:
                tot[k] += info["agent_rewards"][k].mean()
        return tot

    b, a = returns(before), returns(res.policies)
    assert a["human"] > b["human"] + 4  # the human learned to walk to its goal
    assert a["robot"] > b["robot"] + 4  # the robot learned to follow the human


def test_frozen_partner_is_not_updated():
    cfg = dataclasses.replace(TINY, total_steps=2048)
    env = TwoAgentVec(16)
    pols = make_policies(env, cfg, 0)
    human0 = {k: v.clone() for k, v in pols["human"].state_dict().items()}
    res = train_ppo(env, cfg, 0, policies=pols, frozen=("human",))
    assert all(torch.equal(human0[k], v) for k, v in res.policies["human"].state_dict().items())
    assert not any(k.startswith("train/human/") for k in res.history[-1])


def test_config_rejects_bad_values():
    with pytest.raises(UsageError, match="num_envs"):
        PPOConfig(num_envs=0)
    with pytest.raises(UsageError, match="gamma"):
        PPOConfig(gamma=1.5)


@pytest.mark.parametrize("discrete,activation", [(False, "tanh"), (True, "tanh"), (False, "relu"), (True, "relu")])
def test_closed_form_gradients_equal_autograd(discrete, activation):
    from hrirobust.rl.policies import Policy
    from hrirobust.rl.ppo import _autograd_grads, _manual_grads

    torch.manual_seed(0)
    obs = {"type": "box", "shape": [5], "low": [-9.0] * 5, "high": [9.0] * 5}
    act = {"type": "discrete", "n": 4} if discrete else {"type": "box", "shape": [2], "low": [-1.0] * 2,
                                                         "high": [1.0] * 2}
    p = Policy(obs, act, (16, 8), activation, log_std_init=-0.3)
    with torch.no_grad():
        for q in p.parameters():
            q += 0.3 * torch.randn_like(q)
        x = torch.randn(64, 5)
        a, logp, v = p.sample(x, torch.Generator().manual_seed(1))
    # old log-probs shifted so that some ratios fall outside the clip range on both sides
    batch = {"obs": x, "actions": a, "logp": logp + 0.4 * torch.randn(64), "values": v, "returns": torch.randn(64)}
    adv = torch.randn(64)
    cfg = dataclasses.replace(TINY, ent_coef=0.01, vf_coef=0.5, clip_coef=0.2)
    stats_auto = _autograd_grads(p, torch.optim.Adam(p.parameters()), batch, adv, cfg, None)
    g_auto = [q.grad.clone() for q in p.parameters()]
    for q in p.parameters():
        q.grad = None
    with torch.no_grad():
        stats_manual = _manual_grads(p, batch, adv, cfg).mean(-1)
    for ga, q in zip(g_auto, p.parameters()):
        torch.testing.assert_close(q.grad, ga, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(stats_manual, stats_auto, rtol=1e-5, atol=1e-7)
    assert 0 < float(stats_auto[4]) < 1  # the clipped branch was exercised


def test_fast_adam_step_equals_torch_adam():
    import copy

    from hrirobust.rl.policies import Policy
    from hrirobust.rl.ppo import _adam_stepper

    torch.manual_seed(0)
    spec = {"type": "box", "shape": [3], "low": [-1.0] * 3, "high": [1.0] * 3}
    p1 = Policy(spec, spec, (8,))
    p2 = copy.deepcopy(p1)
    o1, o2 = (torch.optim.Adam(p.parameters(), lr=1e-2, eps=1e-5, fused=True) for p in (p1, p2))
    for it in range(3):
        for o in (o1, o2):
            o.param_groups[0]["lr"] = 1e-2 * (1 - it / 3)
        step = _adam_stepper(o1, list(p1.parameters()))
        assert (step == o1.step) == (it == 0)  # the fast path needs the state the first step creates
        for k in range(4):
            for p in (p1, p2):
                for q in p.parameters():
                    q.grad = torch.sin(q.detach() * (k + 1))
            step()
            o2.step()
    for a, b in zip(p1.parameters(), p2.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert float(o1.state_dict()["state"][0]["step"]) == 12


def test_update_threads_apply_to_updates_only_and_are_restored():
    seen = {}

    def aux(policy, batch):
        seen["update"] = torch.get_num_threads()
        return torch.zeros(())

    def cb(it, row):
        seen["after"] = torch.get_num_threads()

    before = torch.get_num_threads()
    cfg = PPOConfig(total_steps=256, num_envs=4, n_steps=32, epochs=1, minibatch_size=64, threads=1,
                    update_threads=2, checkpoint_every=0)
    train_ppo(PointGoalVec(4), cfg, 0, aux_loss=aux, callback=cb)
    assert seen == {"update": 2, "after": 1}
    assert torch.get_num_threads() == before
    with pytest.raises(UsageError, match="update_threads"):
        PPOConfig(update_threads=0)
