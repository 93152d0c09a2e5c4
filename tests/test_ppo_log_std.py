"""PPO's log-std ceiling (`PPOConfig.max_log_std`): schedule, effect on training, defaults unchanged."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from hrirobust.core.errors import UsageError
from hrirobust.rl.policies import make_policies
from hrirobust.rl.ppo import PPOConfig, log_std_ceiling, train_ppo
from hrirobust.rl.toy import PointGoalVec, TwoAgentVec

TINY = PPOConfig(total_steps=8 * 1024, num_envs=16, n_steps=64, epochs=2, minibatch_size=256, gamma=0.9,
                 lr=1e-3, hidden=(16, 16), checkpoint_every=0)


def test_ceiling_moves_linearly_then_holds():
    cfg = dataclasses.replace(TINY, max_log_std=-2.0, max_log_std_start=0.0, max_log_std_frac=0.5)
    assert log_std_ceiling(cfg, 0, 10) == 0.0
    assert log_std_ceiling(cfg, 2, 10) == pytest.approx(-0.8)
    assert log_std_ceiling(cfg, 5, 10) == -2.0
    assert log_std_ceiling(cfg, 9, 10) == -2.0
    assert log_std_ceiling(cfg, 10, 10) == -2.0


def test_rollouts_and_final_policy_keep_under_the_ceiling():
    cfg = dataclasses.replace(TINY, max_log_std=-1.5, max_log_std_start=-0.5, ent_coef=0.05)  # entropy pushes std up
    res = train_ppo(PointGoalVec(16), cfg, 0)
    n_iter = len(res.history)
    assert [h["train/max_log_std"] for h in res.history] == pytest.approx(
        [log_std_ceiling(cfg, i, n_iter) for i in range(n_iter)])
    assert float(res.policies["agent"].log_std.detach().max()) <= -1.5
    # the rollouts were drawn under the ceiling: the policy's entropy stat never exceeds a
    # Gaussian's at that iteration's ceiling (entropy of one dim = 0.5 + 0.5 log 2 pi + log std)
    for h in res.history:
        per_dim = h["train/entropy"] / 2  # PointGoalVec: 2 action dims
        assert per_dim <= 0.5 + 0.5 * torch.log(torch.tensor(2 * torch.pi)).item() + h["train/max_log_std"] + 0.2


def test_warm_start_above_the_ceiling_is_capped_and_a_lower_one_keeps_learning():
    env = TwoAgentVec(16)
    cfg = dataclasses.replace(TINY, total_steps=2048, max_log_std=-1.0, max_log_std_start=-1.0)
    pols = make_policies(env, cfg, 0)
    with torch.no_grad():
        pols["robot"].log_std.fill_(0.5)
        pols["human"].log_std.fill_(-3.0)
    res = train_ppo(env, cfg, 0, policies=pols)
    assert float(res.policies["robot"].log_std.detach().max()) <= -1.0
    h = res.policies["human"].log_std.detach()
    assert float(h.max()) < -1.0 and not torch.allclose(h, torch.full_like(h, -3.0))  # learned, not set


def test_frozen_agent_is_not_capped():
    env = TwoAgentVec(16)
    cfg = dataclasses.replace(TINY, total_steps=1024, max_log_std=-2.0)
    pols = make_policies(env, cfg, 0)
    res = train_ppo(env, cfg, 0, policies=pols, frozen=("human",))
    assert torch.equal(res.policies["human"].log_std, torch.zeros_like(res.policies["human"].log_std))


def test_default_config_trains_exactly_as_without_the_option():
    cfg = dataclasses.replace(TINY, total_steps=2048)
    a = train_ppo(PointGoalVec(16), cfg, 3)
    # a ceiling that never binds changes nothing either
    b = train_ppo(PointGoalVec(16), dataclasses.replace(cfg, max_log_std=50.0, max_log_std_start=50.0), 3)
    sa, sb = a.policies["agent"].state_dict(), b.policies["agent"].state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert "train/max_log_std" not in a.history[-1]


def test_resume_of_a_checkpoint_written_before_the_option_existed(tmp_path):
    import json

    cfg = dataclasses.replace(TINY, total_steps=4 * 1024, checkpoint_every=2)
    ckpt = tmp_path / "run.ckpt"

    class Kill(Exception):
        pass

    def kill_at_3(it, row):
        if it == 3:
            raise Kill

    with pytest.raises(Kill):
        train_ppo(PointGoalVec(16), cfg, 0, checkpoint=ckpt, callback=kill_at_3)
    man = json.loads((ckpt / "manifest.json").read_text())
    for k in ("max_log_std", "max_log_std_start", "max_log_std_frac"):  # as an older version wrote it
        man["config"].pop(k)
    (ckpt / "manifest.json").write_text(json.dumps(man))
    assert train_ppo(PointGoalVec(16), cfg, 0, checkpoint=ckpt).resumed_from == 2
    with pytest.raises(UsageError, match="max_log_std"):
        train_ppo(PointGoalVec(16), dataclasses.replace(cfg, max_log_std=-1.0), 0, checkpoint=ckpt)


@pytest.mark.parametrize("kw", [{"max_log_std": float("nan")}, {"max_log_std_frac": 0.0},
                                {"max_log_std_frac": 1.5}, {"max_log_std": -1.0, "max_log_std_start": float("inf")}])
def test_config_rejects_bad_ceiling_values(kw):
    with pytest.raises(UsageError, match="max_log_std"):
        dataclasses.replace(TINY, **kw)


def test_a_log_std_schedule_is_called_before_every_iteration_and_after_the_last():
    seen = []
    cfg = dataclasses.replace(TINY, total_steps=4 * 1024)

    def schedule(policies, it, n_iter):
        seen.append((it, n_iter, sorted(policies)))
        with torch.no_grad():
            for p in policies.values():
                p.log_std.fill_(-3.0 + 0.1 * it)

    res = train_ppo(PointGoalVec(16), cfg, 0, log_std_schedule=schedule)
    n = len(res.history)
    assert seen == [(i, n, ["agent"]) for i in range(n + 1)]
    assert float(res.policies["agent"].log_std.detach().max()) == pytest.approx(-3.0 + 0.1 * n)


def test_the_rigid_exploration_floor_anneals_back_to_the_warm_start():
    import gymnasium as gym
    import numpy as np

    from hrirobust.rigid.adversary import exploration_floor
    from hrirobust.rl.policies import Policy, space_spec

    box = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    p = Policy(space_spec(box), space_spec(box), (4,))
    with torch.no_grad():
        p.log_std.copy_(torch.tensor([-2.5, 0.5]))
    floor = exploration_floor(p, -1.0)
    floor({"agent": p}, 0, 5)
    assert p.log_std.tolist() == pytest.approx([-1.0, 0.5])  # the low dimension starts at the floor
    floor({"agent": p}, 2, 5)
    assert p.log_std.tolist() == pytest.approx([-1.75, 0.5])
    floor({"agent": p}, 5, 5)
    assert p.log_std.tolist() == pytest.approx([-2.5, 0.5])  # back to the warm start's own
    assert exploration_floor(p, -3.0) is None  # nothing below the floor: no schedule
