"""PPO: learning on tiny tasks, resume after a kill, the reward / auxiliary-loss hooks, two agents."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from hrirobust.core.errors import UsageError
from hrirobust.rl import ppo_fast
from hrirobust.rl.bc import bc_aux_loss
from hrirobust.rl.policies import Policy, make_policies
from hrirobust.rl.ppo import PPOConfig, make_optimizer, ppo_loss, ppo_update, train_ppo
from hrirobust.rl.rollout import rollout_env
from hrirobust.rl.running_stats import RunningMeanStd
from hrirobust.rl.toy import PointGoalVec, TwoAgentVec

TINY = PPOConfig(total_steps=12288, num_envs=16, n_steps=64, epochs=4, minibatch_size=256, gamma=0.9,
                 lr=1e-3, hidden=(32, 32), checkpoint_every=0)


def _eval(policy, env, n=32, seed=0):
    return rollout_env(policy, env, n, np.random.default_rng(seed), env_id="toy")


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
        expert.actor_net[-1].bias.copy_(torch.tensor([2.0, -2.0]))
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


def _minibatch(discrete, activation):
    """A policy with perturbed weights and a minibatch on which some ratios fall outside the clip range."""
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
    return p, {"obs": x, "actions": a, "logp": logp + 0.4 * torch.randn(64), "values": v,
               "returns": torch.randn(64), "adv": torch.randn(64)}


FAST_CFG = dataclasses.replace(TINY, ent_coef=0.01, vf_coef=0.5, clip_coef=0.2)


@pytest.mark.parametrize("discrete,activation", [(False, "tanh"), (True, "tanh"), (False, "relu"), (True, "relu")])
def test_closed_form_gradients_equal_autograd(discrete, activation):
    p, mb = _minibatch(discrete, activation)
    loss, stats_auto = ppo_loss(p, mb, FAST_CFG)
    loss.backward()
    g_auto = [q.grad.clone() for q in p.parameters()]
    for q in p.parameters():
        q.grad = None
    with torch.no_grad():
        stats_fast = ppo_fast.closed_form_grads(p, mb, FAST_CFG).mean(-1)
    for ga, q in zip(g_auto, p.parameters()):
        torch.testing.assert_close(q.grad, ga, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(stats_fast, stats_auto, rtol=1e-5, atol=1e-7)
    assert 0 < float(stats_auto[4]) < 1  # the clipped branch was exercised


@pytest.mark.parametrize("discrete", [False, True])
def test_fast_and_public_updates_give_the_same_parameters(discrete):
    import copy

    p1, mb = _minibatch(discrete, "tanh")
    p2 = copy.deepcopy(p1)
    batch = {k: v.repeat(4, *([1] * (v.dim() - 1))) for k, v in mb.items()}  # 256 rows: 4 minibatches of 64
    cfg = dataclasses.replace(FAST_CFG, epochs=3, minibatch_size=64, lr=1e-3)
    out = []
    for p, fast in ((p1, True), (p2, False)):
        opt = make_optimizer(p, cfg)
        for _ in range(2):  # the second update takes the fast Adam step (its state exists by then)
            out.append(ppo_update(p, opt, batch, cfg, torch.Generator().manual_seed(3), fast=fast))
    for a, b in zip(p1.parameters(), p2.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    for k in out[0]:
        assert out[1][k] == pytest.approx(out[3][k], rel=1e-4, abs=1e-6), k


def test_fast_adam_step_equals_torch_adam():
    import copy

    torch.manual_seed(0)
    spec = {"type": "box", "shape": [3], "low": [-1.0] * 3, "high": [1.0] * 3}
    p1 = Policy(spec, spec, (8,))
    p2 = copy.deepcopy(p1)
    o1, o2 = (torch.optim.Adam(p.parameters(), lr=1e-2, eps=1e-5, fused=True) for p in (p1, p2))
    for it in range(3):
        for o in (o1, o2):
            o.param_groups[0]["lr"] = 1e-2 * (1 - it / 3)
        step = ppo_fast.adam_stepper(o1, list(p1.parameters()))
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


def test_fast_path_is_available_on_the_installed_torch():
    assert ppo_fast.available(), (f"torch {torch.__version__} is outside ppo_fast.TORCH_RANGE {ppo_fast.TORCH_RANGE} "
                                  "or lacks its kernels: run this file's equivalence tests, then widen the range")


def test_fast_path_guard_refuses_other_torch_versions_and_missing_kernels(monkeypatch):
    from torch.torch_version import TorchVersion

    for v in ("2.2.0", "2.3.1", "99.0.0"):
        monkeypatch.setattr(torch, "__version__", TorchVersion(v))
        assert not ppo_fast.available(), v
    monkeypatch.undo()
    monkeypatch.delattr(torch, "_fused_adam_")
    assert not ppo_fast.available()


DATA = Path(__file__).resolve().parent / "data"


def _stacked_heads(weights, biases, activation, x):
    """The actor output and value of the stacked layout artifacts store, (2, in, out) weights."""
    h = x.unsqueeze(0).expand(2, *x.shape)
    for i, (w, b) in enumerate(zip(weights, biases)):
        h = torch.baddbmm(b, h, w)
        if i < len(weights) - 1:
            h = torch.tanh(h) if activation == "tanh" else torch.relu(h)
    return h[0], h[1, :, 0]


def test_policy_artifacts_written_before_the_split_into_actor_and_critic_still_load(tmp_path):
    """tests/data/policy-stacked: an artifact of the stacked layout (`weights.<i>` (2, in, out),
    `biases.<i>` (2, 1, out)) written by the code before `Policy` held two `nn.Sequential`s, with
    that code's outputs."""
    from hrirobust.rl.policies import load_policies, save_policy

    expected = json.loads((DATA / "policy-stacked" / "expected.json").read_text())
    obs = np.array(expected["obs"])
    pols, _ = load_policies(DATA / "policy-stacked")
    for name, p in pols.items():
        with torch.no_grad():
            out, v = p.heads(p.norm_obs(obs))
        torch.testing.assert_close(out, torch.tensor(expected[name]["out"]), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(v, torch.tensor(expected[name]["value"]), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(p.act(obs), np.array(expected[name]["act"]), rtol=1e-5, atol=1e-6)
    save_policy(tmp_path / "again", pols, "hrirobust/none-v0")
    for name in pols:  # written back in the same layout, key for key
        old = load_file(DATA / "policy-stacked" / f"policy-{name}.safetensors")
        new = load_file(tmp_path / "again" / f"policy-{name}.safetensors")
        assert {k: v.shape for k, v in old.items()} == {k: v.shape for k, v in new.items()}
        for k in old:
            torch.testing.assert_close(_read(k, new[k], pols[name]), _read(k, old[k], pols[name]))


def _read(key: str, t: torch.Tensor, p) -> torch.Tensor:
    """The part of state `key` the network reads: of the stacked last layer, the actor's half and
    the critic's column 0 (the code before kept the columns beyond at their random init)."""
    if key.startswith(("weights.", "biases.")) and key.endswith(f".{len(p.hidden)}"):
        return torch.cat([t[0].flatten(), t[1, :, 0].flatten()])
    return t


def test_a_checkpoint_written_before_the_split_resumes_to_that_codes_result(tmp_path):
    """tests/data/ppo-checkpoint-stacked: the checkpoint after iteration 2 of 3 of a run of the code
    before `Policy` held two `nn.Sequential`s (Adam's state per stacked tensor), and the final
    policy of that code resuming from it (-final.safetensors)."""
    import shutil

    cfg = PPOConfig(total_steps=3 * 64, num_envs=4, n_steps=16, epochs=2, minibatch_size=32, gamma=0.9, lr=1e-2,
                    hidden=(8,), checkpoint_every=2)
    ckpt = tmp_path / "ckpt"
    shutil.copytree(DATA / "ppo-checkpoint-stacked", ckpt)
    res = train_ppo(PointGoalVec(4), cfg, 0, checkpoint=ckpt)
    assert res.resumed_from == 2
    want = load_file(DATA / "ppo-checkpoint-stacked-final.safetensors")
    p = res.policies["agent"]
    got = p.state_dict()
    assert set(got) == set(want)
    for k in want:  # the resumed iteration moved the weights by ~1e-2; Adam carries the layouts' rounding
        torch.testing.assert_close(_read(k, got[k], p), _read(k, want[k], p), rtol=1e-3, atol=1e-4, msg=k)


@pytest.mark.parametrize("discrete,activation", [(False, "tanh"), (True, "relu")])
def test_the_fast_paths_stacked_network_equals_the_readable_one(discrete, activation):
    p, mb = _minibatch(discrete, activation)
    with torch.no_grad():
        out, v = p.heads(mb["obs"])
        ws, bs = p.layers()
        ref_out, ref_v = _stacked_heads(ws, bs, activation, mb["obs"])  # the artifact's layout
        net = ppo_fast.StackedActorCritic(p)
        hs = net.forward(mb["obs"])
        torch.testing.assert_close(hs[-1][0], out, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(hs[-1][1, :, 0], v, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(ref_out, out, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(ref_v, v, rtol=1e-5, atol=1e-6)
        for W in net.W:  # the parameters are the stacked tensors' halves: an update of one is an update of both
            W.mul_(1.5)
        out2, v2 = p.heads(mb["obs"])
        torch.testing.assert_close(net.forward(mb["obs"])[-1][0], out2, rtol=1e-5, atol=1e-6)
        assert not torch.allclose(out2, out)
    assert [tuple(w.shape) for w in ws] == [(2, 5, 16), (2, 16, 8), (2, 8, 4 if discrete else 2)]


def _spy_on_fast_path(monkeypatch) -> list:
    calls = []
    real = ppo_fast.closed_form_grads
    monkeypatch.setattr(ppo_fast, "closed_form_grads", lambda *a: calls.append(1) or real(*a))
    return calls


def test_training_takes_the_fast_path_where_it_applies_and_falls_back_otherwise(monkeypatch):
    cfg = dataclasses.replace(TINY, total_steps=1024)
    calls = _spy_on_fast_path(monkeypatch)
    fast = train_ppo(PointGoalVec(16), cfg, 0).policies["agent"]
    assert calls
    for off in (dataclasses.replace(cfg, fast_update=False), dataclasses.replace(cfg, clip_vloss=True),
                dataclasses.replace(cfg, activation="leaky_relu")):
        calls.clear()
        train_ppo(PointGoalVec(16), off, 0)
        assert not calls, off
    calls.clear()
    monkeypatch.setattr(ppo_fast, "available", lambda: False)  # e.g. a torch outside TORCH_RANGE
    public = train_ppo(PointGoalVec(16), cfg, 0).policies["agent"]
    assert not calls
    for a, b in zip(fast.parameters(), public.parameters()):  # the same training, to float rounding
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-5)


def test_checkpoint_of_either_update_path_resumes_with_the_other(tmp_path):
    cfg = dataclasses.replace(TINY, total_steps=4 * 1024, checkpoint_every=2)

    def kill_at_3(it, row):
        if it == 3:
            raise _Kill

    with pytest.raises(_Kill):
        train_ppo(PointGoalVec(16), cfg, 0, checkpoint=tmp_path / "c", callback=kill_at_3)
    res = train_ppo(PointGoalVec(16), dataclasses.replace(cfg, fast_update=False), 0, checkpoint=tmp_path / "c")
    assert res.resumed_from == 2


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


def test_running_mean_std_matches_the_moments_of_all_batches():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, (n, 4)) for n in (1, 7, 50)]
    rms = RunningMeanStd((4,), count=0.0)
    for b in batches:
        rms.update(b)
    every = np.concatenate(batches)
    np.testing.assert_allclose(rms.mean, every.mean(0), rtol=1e-12)
    np.testing.assert_allclose(rms.var, every.var(0), rtol=1e-12)
    assert float(rms.count) == 58


def test_policy_observation_statistics_are_one_running_mean_std_on_its_buffers():
    spec = {"type": "box", "shape": [3], "low": [-1.0] * 3, "high": [1.0] * 3}
    p = Policy(spec, spec, (8,))
    x = np.random.default_rng(1).normal(2.0, 3.0, (100, 3))
    p.update_obs_stats(x[:40])
    p.update_obs_stats(x[40:])
    ref = RunningMeanStd((3,))
    ref.update(x[:40])
    ref.update(x[40:])
    np.testing.assert_array_equal(p.state_dict()["obs_mean"].numpy(), ref.mean)  # written through to the buffers
    np.testing.assert_array_equal(p.state_dict()["obs_var"].numpy(), ref.var)
    np.testing.assert_allclose(p.norm_obs(x).numpy(), np.clip((x - ref.mean) / np.sqrt(ref.var + 1e-8), -10, 10),
                               rtol=1e-6)


def test_gae_with_gamma_and_lambda_one_is_the_return_to_go_minus_the_value():
    from hrirobust.rl.ppo import compute_gae

    r, v = torch.tensor([[1.0], [2.0], [3.0]]), torch.tensor([[0.5], [0.25], [1.0]])
    last = torch.tensor([10.0])
    cfg = dataclasses.replace(TINY, gamma=1.0, gae_lambda=1.0)
    adv, ret = compute_gae(r, v, torch.zeros(3, 1), last, cfg)
    torch.testing.assert_close(ret[:, 0], torch.tensor([16.0, 15.0, 13.0]))
    torch.testing.assert_close(adv[:, 0], torch.tensor([15.5, 14.75, 12.0]))  # return-to-go minus v
    adv, ret = compute_gae(r, v, torch.tensor([[0.0], [1.0], [0.0]]), last, cfg)  # the episode ends at step 1
    torch.testing.assert_close(ret[:, 0], torch.tensor([3.0, 2.0, 13.0]))


def test_gae_matches_a_three_step_case_worked_by_hand():
    from hrirobust.rl.ppo import compute_gae

    r, v = torch.tensor([[1.0], [2.0], [3.0]]), torch.tensor([[0.5], [0.25], [1.0]])
    last = torch.tensor([10.0])
    cfg = dataclasses.replace(TINY, gamma=0.9, gae_lambda=0.8)  # gamma * lambda = 0.72
    # delta_t = r_t + gamma v_{t+1} - v_t:  d2 = 3 + 0.9*10 - 1 = 11,  d1 = 2 + 0.9*1 - 0.25 = 2.65,
    # d0 = 1 + 0.9*0.25 - 0.5 = 0.725;  A2 = 11,  A1 = 2.65 + 0.72*11 = 10.57,  A0 = 0.725 + 0.72*10.57 = 8.3354
    adv, ret = compute_gae(r, v, torch.zeros(3, 1), last, cfg)
    torch.testing.assert_close(adv[:, 0], torch.tensor([8.3354, 10.57, 11.0]))
    torch.testing.assert_close(ret[:, 0], torch.tensor([8.8354, 10.82, 12.0]))  # A + v
    # the episode ends at step 1: d1 = 2 - 0.25 = 1.75 bootstraps nothing and A1 stops there;
    # A0 = 0.725 + 0.72*1.75 = 1.985;  step 2 starts a new episode, A2 = 11 as before
    adv, ret = compute_gae(r, v, torch.tensor([[0.0], [1.0], [0.0]]), last, cfg)
    torch.testing.assert_close(adv[:, 0], torch.tensor([1.985, 1.75, 11.0]))
    torch.testing.assert_close(ret[:, 0], torch.tensor([2.485, 2.0, 12.0]))


def test_train_epoch_steps_every_minibatch_and_weights_the_mean_by_size():
    """`core.nets.train_epoch`, the one minibatch loop of BC, PALM's encoder losses and the KL
    discriminator: ceil(n / batch) optimiser steps, the loss averaged by minibatch size."""
    from hrirobust.core.nets import train_epoch

    w = torch.nn.Parameter(torch.zeros(()))
    opt = torch.optim.SGD([w], lr=0.0)  # lr 0: the loss stays what we make it
    seen = []

    def loss_of(idx):
        seen.append(idx.tolist())
        return w * 0 + float(len(idx))  # a minibatch of k examples has loss k

    mean = train_epoch(torch.arange(5), 2, loss_of, opt)
    assert seen == [[0, 1], [2, 3], [4]]
    assert mean == pytest.approx((2 * 2 + 2 * 2 + 1 * 1) / 5)
