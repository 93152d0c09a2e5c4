"""Population-batched PPO (`hrirobust.rl.population`): K members trained as one give each member the
run it gets alone, and human-cooptimize's batched groups give the per-member path's population."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from hrirobust.rl.population import Member, default_batch_members, train_population, why_not_batched
from hrirobust.rl.ppo import PPOConfig, train_ppo

CFG = PPOConfig(total_steps=3 * 4 * 20, num_envs=4, n_steps=20, epochs=3, minibatch_size=32, hidden=(16, 16),
                checkpoint_every=0, max_log_std=-0.5, max_log_std_start=0.0)


def itch(s: float, n: int = 4):
    from hrirobust.envs.assistive import make_vec

    return make_vec("hrirobust/ItchScratching-v0", n, itch_mode="line", itch_s=s, itch_theta=0.0,
                    human_action_penalty=3.0, max_episode_steps=10)


def reacher(alpha: float, n: int = 4):
    from hrirobust.envs.assistive import make_vec

    return make_vec("hrirobust/AssistiveReacher-v0", n, alpha_h=alpha, max_episode_steps=10)


def states(res) -> dict[str, torch.Tensor]:
    return {f"{a}.{k}": v for a, p in res.policies.items() for k, v in p.state_dict().items()}


def assert_same_run(alone, batched, exact: bool) -> None:
    sa, sb = states(alone), states(batched)
    assert sa.keys() == sb.keys()
    for k in sa:
        if exact:
            assert torch.equal(sa[k], sb[k]), k
        else:
            torch.testing.assert_close(sa[k], sb[k], rtol=1e-4, atol=1e-5, msg=k)
    assert len(alone.history) == len(batched.history)
    for ra, rb in zip(alone.history, batched.history):
        keys = [k for k in ra if not k.startswith("time/")]
        assert keys == [k for k in rb if not k.startswith("time/")]
        for k in keys:
            if exact:
                assert ra[k] == rb[k], k
            else:
                assert ra[k] == pytest.approx(rb[k], rel=1e-4, abs=1e-6), k


def test_one_member_is_train_ppo_bit_for_bit():
    alone = train_ppo(itch(0.3), CFG, seed=5)
    (batched,) = train_population([Member(itch(0.3), 5)], CFG)
    assert_same_run(alone, batched, exact=True)
    assert "rollout/ep_return" in batched.history[-1] and "train/robot/pg_loss" in batched.history[-1]


def test_three_members_each_get_their_own_run():
    """Own env parameters, seeds and warm starts: each member's run is the one it gets alone (on
    this CPU bit for bit; the check allows float reassociation), and its returns are its own."""
    starts = train_ppo(reacher(0.5), dataclasses.replace(CFG, total_steps=80), seed=9).policies
    specs = [(0.2, 1, None), (0.9, 2, starts), (1.4, 3, None)]
    alone = [train_ppo(reacher(a), CFG, seed=s, policies=_copy(p)) for a, s, p in specs]
    batched = train_population([Member(reacher(a), s, policies=_copy(p)) for a, s, p in specs], CFG)
    for x, y in zip(alone, batched):
        assert_same_run(x, y, exact=False)
    rets = [r.history[-1]["rollout/ep_return"] for r in batched]
    assert len(set(rets)) == 3  # three different people, three different runs
    for x, y in zip(alone, batched):
        assert y.history[-1]["rollout/ep_return"] == pytest.approx(x.history[-1]["rollout/ep_return"], rel=1e-5)


def test_callbacks_and_log_std_schedules_are_per_member():
    """A member's callback sees its own rows, its torch draws come from its own stream (as
    `torch_seed(s): train_ppo(...)` gives a run alone), and its schedule acts on its policies only."""
    from hrirobust.core.rng import torch_seed

    def schedule(value):
        def s(policies, it, n_iter):
            with torch.no_grad():
                for p in policies.values():
                    p.log_std.fill_(value)
        return s

    def recorder(log):
        return lambda it, row: log.append((it, row["rollout/ep_return"], float(torch.rand(()))))

    cfg = dataclasses.replace(CFG, max_log_std=None)
    logs_alone, logs_batched = [[], []], [[], []]
    alone = []
    for k, (a, v) in enumerate([(0.3, -1.0), (1.1, -2.0)]):
        with torch_seed(40 + k):
            alone.append(train_ppo(reacher(a), cfg, seed=k, callback=recorder(logs_alone[k]),
                                   log_std_schedule=schedule(v)))
    batched = train_population([Member(reacher(a), k, callback=recorder(logs_batched[k]), log_std_schedule=schedule(v),
                                       torch_seed=40 + k) for k, (a, v) in enumerate([(0.3, -1.0), (1.1, -2.0)])], cfg)
    for la, lb in zip(logs_alone, logs_batched):
        assert [(i, d) for i, _, d in la] == [(i, d) for i, _, d in lb]  # the same torch draws
        assert [r for _, r, _ in la] == pytest.approx([r for _, r, _ in lb], rel=1e-6)
    assert [float(r.policies["human"].log_std.detach()[0]) for r in batched] == [-1.0, -2.0]
    for x, y in zip(alone, batched):
        assert_same_run(x, y, exact=False)


def test_unbatchable_configs_train_one_after_another():
    cfg = dataclasses.replace(CFG, target_kl=0.01)
    members = [Member(reacher(0.4), 1), Member(reacher(0.8), 2)]
    assert "target_kl" in why_not_batched(members, cfg)
    got = train_population(members, cfg)
    for m, res in zip([(0.4, 1), (0.8, 2)], got):
        assert_same_run(train_ppo(reacher(m[0]), cfg, seed=m[1]), res, exact=True)
    assert why_not_batched(members, CFG) is None


def test_batches_of_members_and_the_memory_default(monkeypatch):
    import hrirobust.rl.population as pop

    members = [Member(reacher(a), s) for a, s in [(0.3, 1), (0.6, 2), (0.9, 3)]]
    two_then_one = train_population(members, CFG, batch_members=2)
    together = train_population([Member(reacher(a), s) for a, s in [(0.3, 1), (0.6, 2), (0.9, 3)]], CFG)
    for x, y in zip(two_then_one, together):
        assert_same_run(x, y, exact=False)
    monkeypatch.setattr(pop, "_mem_available", lambda: 2 * 200 * 2**20)
    assert default_batch_members(48, CFG) == 3  # half of 400 MB, at ~ 65 MB a member (64 of them slack)
    monkeypatch.setattr(pop, "_mem_available", lambda: 2**20)
    assert default_batch_members(48, CFG) == 1
    monkeypatch.setattr(pop, "_mem_available", lambda: None)
    assert default_batch_members(48, CFG) == 48


POP = "env: hrirobust/AssistiveReacher-v0\nenv_kwargs: {max_episode_steps: 10}\nreacher: {train: 2, test: 1}\n"


def test_cooptimize_batched_groups_equal_the_per_member_path(cli, tmp_path):
    """human-cooptimize's default (one batched group per worker) writes the population that
    `--batch-members 1` (one member per job, the per-process path) writes."""
    from hrirobust.humans.population import load_population

    (tmp_path / "pop.yaml").write_text(POP)
    args = ["human-cooptimize", "--population", tmp_path / "pop.yaml", "--steps", "160", "--num-envs", "4",
            "--set", "ppo.n_steps=20", "--set", "ppo.epochs=2", "--set", "ppo.hidden=16,16", "--eval-episodes", "4"]
    code, _, err = cli(*args, "--batch-members", "1", "--out", tmp_path / "one")
    assert code == 0, err
    code, _, err = cli(*args, "--out", tmp_path / "batched")
    assert code == 0, err
    one, _ = load_population(tmp_path / "one")
    batched, _ = load_population(tmp_path / "batched")
    assert [m["name"] for m in one] == [m["name"] for m in batched]
    for a, b in zip(one, batched):
        assert b["metrics"]["train_batch_members"] == 3 and "train_batch_members" not in a["metrics"]
        for k in ("train_steps", "eval_return", "eval_success", "eval_return_stochastic"):
            assert b["metrics"][k] == pytest.approx(a["metrics"][k], rel=1e-4, abs=1e-6), k
        for agent in ("robot", "human"):
            sa, sb = a[agent].state_dict(), b[agent].state_dict()
            for k in sa:
                torch.testing.assert_close(sa[k], sb[k], rtol=1e-4, atol=1e-5)
    code, _, err = cli(*args, "--batch-members", "0", "--out", tmp_path / "bad")
    assert code == 2 and "batch_members" in err and not (tmp_path / "bad").exists()


def _copy(policies):
    import copy

    return None if policies is None else copy.deepcopy(policies)


def test_members_keep_parameters_of_their_own():
    """After training, no parameter is a view into the stacked layers any more (saving, copying or
    training one member further cannot touch another's), and no gradient views are left."""
    res = train_population([Member(reacher(0.3), 1), Member(reacher(0.7), 2)], CFG)
    for r in res:
        for p in r.policies.values():
            for q in p.parameters():
                assert q.untyped_storage().nbytes() == q.numel() * q.element_size() and q.grad is None
