"""PALM's closed-form minibatch step (`hrirobust.palm.fast`) against the autograd step it replaces:
the same gradients, stats and parameters, the same parameters left without gradients, and the
step taken exactly where it applies."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch

from hrirobust.palm import fast
from hrirobust.palm.history import WindowLayout
from hrirobust.palm.model import LossWeights, PalmPolicy, palm_aux_loss
from hrirobust.rl import ppo_fast
from hrirobust.rl.bc import bc_aux_loss
from hrirobust.rl.ppo import PPOConfig, make_optimizer, ppo_loss, ppo_update

ACT = {"type": "box", "shape": [2], "low": [-1.0, -1.0], "high": [1.0, 1.0]}
CFG = PPOConfig(ent_coef=0.01, vf_coef=0.5, clip_coef=0.2, hidden=(16, 16), lr=1e-3, checkpoint_every=0)
CASES = {"palm": ("palm", "none"), "no-pred": ("palm", "no-pred"), "no-kl": ("palm", "no-kl"),
         "frozen": ("palm", "frozen"), "rnn": ("rnn", "none")}


def _case(name: str, activation: str = "tanh", B: int = 48):
    method, ablation = CASES[name]
    torch.manual_seed(0)
    p = PalmPolicy(method, WindowLayout(5, 2, 2, 4), 0, ACT, hidden=(16, 16), activation=activation,
                   latent_dim=4, enc_hidden=8, decoder_hidden=6)
    with torch.no_grad():
        for q in p.parameters():
            q += 0.3 * torch.randn_like(q)
        if method == "palm":  # some log sigmas beyond the clamp at either end: its mask is exercised
            p.logstd_head.weight.mul_(8.0)
    if ablation == "frozen":
        p.freeze_encoder()
        for q in p.parameters():
            q.grad = torch.ones_like(q)  # stale gradients (e.g. of pretraining) that neither step may use
    w = LossWeights(pred=0.0 if ablation == "no-pred" else 0.1, c_kl=0.0 if ablation == "no-kl" else 0.1)
    x, raw = torch.randn(B, p.obs_dim), torch.randn(B, p.obs_dim)
    with torch.no_grad():
        a, logp, v = p.sample(x, torch.Generator().manual_seed(1))
    mb = {"obs": x, "raw_obs": raw, "actions": a, "logp": logp + 0.4 * torch.randn(B), "values": v,
          "returns": torch.randn(B), "adv": torch.randn(B)}
    return p, mb, palm_aux_loss(w)


@pytest.mark.parametrize("name,activation", [(n, "tanh") for n in CASES] + [("palm", "relu")])
def test_closed_form_gradients_and_stats_equal_autograd(name, activation):
    p, mb, aux = _case(name, activation)
    p.train()
    assert fast.applies(p, CFG, aux) and ppo_fast.applies(p, CFG, aux)
    if p.method == "palm":
        ls = p.logstd_head(p.gru(p.window(mb["obs"]))[1][-1])
        assert (ls > 2).any() and (ls < -6).any() and ((ls > -6) & (ls < 2)).any()
    for q in p.parameters():
        q.grad = None
    torch.manual_seed(5)  # L_pred's eps: both steps draw it from the global generator
    loss, stats_auto = ppo_loss(p, mb, CFG, aux)
    loss.backward()
    g_auto = {k: None if q.grad is None else q.grad.clone() for k, q in p.named_parameters()}
    p.clear_cache()
    for q in p.parameters():
        q.grad = None
    torch.manual_seed(5)
    with torch.no_grad():
        stats_fast = fast.closed_form_grads(p, mb, CFG, aux)
    assert stats_fast.shape == (6, mb["obs"].shape[0])
    torch.testing.assert_close(stats_fast.mean(-1), stats_auto, rtol=1e-5, atol=1e-6)
    for k, q in p.named_parameters():
        assert (q.grad is None) == (g_auto[k] is None), k
        if q.grad is not None:
            torch.testing.assert_close(q.grad, g_auto[k], rtol=1e-4, atol=1e-6, msg=k)
    trained = {k for k, g in g_auto.items() if g is not None}
    assert any(k.startswith("gru.") for k in trained) == (name != "frozen")
    assert any(k.startswith("decoder.") for k in trained) == (name in ("palm", "no-kl"))
    assert 0 < float(stats_auto[4]) < 1  # the PPO clip was exercised


@pytest.mark.parametrize("name", ["palm", "no-pred", "frozen", "rnn"])
def test_closed_form_and_autograd_updates_give_the_same_parameters(name):
    p1, mb, aux = _case(name, B=32)
    p2 = copy.deepcopy(p1)
    for p in (p1, p2):  # as the frozen ablation's pretraining leaves them
        for q in p.parameters():
            q.grad = torch.ones_like(q)
    batch = {k: v.repeat(4, *([1] * (v.dim() - 1))) for k, v in mb.items()}  # 4 minibatches of 32
    cfg = dataclasses.replace(CFG, epochs=3, minibatch_size=32)
    out = []
    for p, use_fast in ((p1, True), (p2, False)):
        opt = make_optimizer(p, cfg)
        torch.manual_seed(7)
        for _ in range(2):  # the second update takes the fused Adam step on the optimiser's state
            out.append(ppo_update(p, opt, batch, cfg, torch.Generator().manual_seed(3), aux, fast=use_fast))
    for (k, a), b in zip(p1.named_parameters(), p2.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6, msg=k)
    assert set(out[1]) == set(out[3]) and "aux_loss" in out[1]
    for k in out[1]:
        assert out[1][k] == pytest.approx(out[3][k], rel=1e-3, abs=1e-6), k
    if name == "frozen":
        for q in p1.encoder_parameters():
            assert q.grad is None  # Adam skipped them, as after the autograd step's zero_grad


def test_the_closed_form_step_is_taken_exactly_where_it_applies():
    layout = WindowLayout(5, 2, 2, 4)
    aux = palm_aux_loss(LossWeights())
    for method in ("palm", "rnn"):
        p = PalmPolicy(method, layout, 0, ACT, hidden=(8,))
        assert ppo_fast.applies(p, CFG, aux)
        assert not ppo_fast.applies(p, dataclasses.replace(CFG, fast_update=False), aux)
        assert not ppo_fast.applies(p, dataclasses.replace(CFG, clip_vloss=True), aux)
        assert not ppo_fast.applies(p, CFG, None)
        assert not ppo_fast.applies(p, CFG, bc_aux_loss(p))  # a loss it does not know
    for method in ("mlp", "lili", "rili", "rma-param"):
        assert not ppo_fast.applies(PalmPolicy(method, layout, 2, ACT, hidden=(8,)), CFG, aux), method
    p = PalmPolicy("palm", layout, 0, ACT, hidden=(8,), activation="leaky_relu")
    assert not ppo_fast.applies(p, CFG, aux)
    p = PalmPolicy("palm", layout, 0, ACT, hidden=(8,))
    p.gru.weight_hh_l0.requires_grad_(False)  # partly frozen by hand: not a case the step knows
    assert not ppo_fast.applies(p, CFG, aux)


def test_training_a_palm_robot_takes_the_closed_form_step_with_the_autograd_result(monkeypatch):
    from hrirobust.bench.palm import ENV_ID, _members
    from hrirobust.palm.envs import build_train_env
    from hrirobust.palm.train import PalmConfig, make_palm_policy
    from hrirobust.rl.ppo import train_ppo

    calls = []
    real = fast._Plan.grads
    monkeypatch.setattr(fast._Plan, "grads", lambda self, mb: calls.append(1) or real(self, mb))
    ppo = PPOConfig(total_steps=320, num_envs=4, n_steps=40, epochs=2, minibatch_size=40, hidden=(16, 16),
                    checkpoint_every=0)
    cfg = PalmConfig(ppo=ppo)
    members = _members(2, 0)
    final = []
    for use_fast in (True, False):
        env = build_train_env(ENV_ID, {}, members, ppo.num_envs, cfg.window, "palm", 0)
        p = make_palm_policy(cfg, env)
        torch.manual_seed(11)
        res = train_ppo(env, dataclasses.replace(ppo, fast_update=use_fast), seed=0,
                        aux_loss=palm_aux_loss(cfg.weights()), policies={"agent": p})
        env.close()
        final.append(res.policies["agent"])
        assert bool(calls) == use_fast
        calls.clear()
    for (k, a), b in zip(final[0].named_parameters(), final[1].parameters()):
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-5, msg=k)


@pytest.mark.parametrize("method", ["palm", "rnn"])
def test_acting_reads_the_same_features_as_the_encoder(method):
    p = PalmPolicy(method, WindowLayout(5, 2, 2, 4), 0, ACT, hidden=(16,))
    p.eval()
    x = torch.randn(9, p.obs_dim)
    with torch.no_grad():
        out, v = p.heads(x)  # acting: the GRU op called directly, no log sigma
        h = torch.cat([x[:, p.layout.current], p.encode(x)[0]], 1)  # through encode()
        ref, v_ref = p.actor_net(h), p.critic_net(h).squeeze(-1)
    assert torch.equal(out, ref) and torch.equal(v, v_ref)
    rng = np.random.default_rng(0)
    assert p.act(x.numpy(), deterministic=False, rng=rng).shape == (9, 2)


def test_palm_weights_of_the_stacked_layout_still_load():
    """tests/data/palm-stacked: a PALM robot's weights (spec and safetensors as a palm-model
    artifact holds them) written by the code before `Policy` held two `nn.Sequential`s, with that
    code's outputs."""
    import json
    from pathlib import Path

    from safetensors.torch import load_file

    from hrirobust.palm.model import palm_policy_from_spec

    d = Path(__file__).resolve().parent / "data" / "palm-stacked"
    expected = json.loads((d / "expected.json").read_text())
    p = palm_policy_from_spec(json.loads((d / "spec.json").read_text()), load_file(d / "policy.safetensors"))
    with torch.no_grad():
        out, v = p.heads(torch.tensor(expected["x"]))
    torch.testing.assert_close(out, torch.tensor(expected["out"]), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(v, torch.tensor(expected["value"]), rtol=1e-5, atol=1e-6)
    saved = load_file(d / "policy.safetensors")  # saved back in that layout
    assert {k: v.shape for k, v in p.state_dict().items()} == {k: v.shape for k, v in saved.items()}
