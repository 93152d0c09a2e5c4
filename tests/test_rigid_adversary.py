"""RIGID adversaries (thesis eq. 6.10) on the 2-D assistive reacher, at small budgets: the sanity
steps of §6.4 (lambda = 0 lowers the robot's reward; a large lambda stays natural)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rigid_fixtures import make_pair

from hrirobust.core.errors import UsageError
from hrirobust.rigid.adversary import (
    AdversaryConfig,
    _adversary_ppo,
    episode_robot_returns,
    robot_rewards,
    train_adversary,
)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    return make_pair(tmp_path_factory.mktemp("rigid-pair"), steps=300_000, hidden=(64, 64))


def _cfg(lam: float, steps: int = 160_000) -> AdversaryConfig:
    return AdversaryConfig(lam=lam, ppo=dataclasses.replace(_adversary_ppo(), total_steps=steps), eval_episodes=32)


@pytest.fixture(scope="module")
def runs(pair):
    return {lam: train_adversary(pair["robot"], pair["human"], pair["trajs"], _cfg(lam)) for lam in (0.0, 10.0)}


def test_lambda_zero_lowers_the_robot_reward(pair, runs):
    canon = float(episode_robot_returns(pair["trajs"]).mean())
    m = runs[0.0]["metrics"]
    assert m["robot_return"] < canon - 3.0, (m, canon)
    assert m["naturalness"] < 0.5, m  # a purely adversarial human is told apart from the canonical one


def test_large_lambda_stays_natural(pair, runs):
    canon = float(episode_robot_returns(pair["trajs"]).mean())
    lo, hi = runs[0.0]["metrics"], runs[10.0]["metrics"]
    assert hi["naturalness"] > lo["naturalness"] + 0.1, (lo, hi)
    assert abs(hi["robot_return"] - canon) < abs(lo["robot_return"] - canon), (lo, hi, canon)
    assert hi["adversarialness"] < lo["adversarialness"]


def test_the_robot_stays_frozen_and_the_run_reports_its_cost(pair, runs):
    before = {k: v.clone() for k, v in pair["robot"].state_dict().items()}
    for r in runs.values():
        assert r["metrics"]["cpu_s"] > 0 and r["metrics"]["train_steps"] >= 160_000
        assert len(r["history"]) > 10
    for k, v in pair["robot"].state_dict().items():
        assert (v == before[k]).all(), k


def test_robot_reward_excludes_the_humans_effort():
    r = robot_rewards(np.array([-1.0, -2.0]), {"reward_human_action": np.array([-0.5, 0.0])})
    assert np.allclose(r, [-0.5, -2.0])


@pytest.mark.parametrize("bad", [{"lam": -1.0}, {"lam": float("nan")}, {"disc_steps": 0}, {"return_range": (1.0, 2.0)}])
def test_bad_config_is_a_usage_error(bad):
    with pytest.raises(UsageError):
        AdversaryConfig(**bad)


def test_the_adversary_takes_the_measure_settings_of_rigid_naturalness():
    """`--set measure.KEY=V` tunes the adversary's discriminator as it does rigid-naturalness's."""
    import dataclasses

    from hrirobust.core.config import resolve_config
    from hrirobust.rigid.adversary import AdversaryConfig, new_measure
    from hrirobust.rigid.measures import MeasureConfig

    cfg = resolve_config(AdversaryConfig, None, ["measure.cost_form=eq6.6", "measure.lr=0.01", "seed=3"])
    assert cfg.measure == dataclasses.replace(MeasureConfig(), cost_form="eq6.6", lr=0.01)

    class Canon:
        env_id = "hrirobust/AssistiveReacher-v0"

    m = new_measure("lsgan", Canon(), cfg.seed, cfg.measure)
    assert (m.config.cost_form, m.config.lr, m.config.seed) == ("eq6.6", 0.01, 3)


# ------------------------------------------------------------------ scale-free range (issue 32 item 2)


def _scaled(pair, factor: float):
    """The pair's canonical data on the same task with the robot's reward terms multiplied by
    `factor` (the same policies and seeds: the same motion, rewards times `factor`)."""
    from rigid_fixtures import ENV, KW

    from hrirobust.envs.assistive.reacher2d import WEIGHTS
    from hrirobust.rl.pair_rollout import pair_rollout

    kw = {**KW, "reward_weights": {k: v * factor for k, v in WEIGHTS.items()}}
    return pair_rollout(ENV, pair["robot"], pair["human"], 40, np.random.default_rng(0), env_kwargs=kw,
                        deterministic=False)


@pytest.mark.parametrize("form", ["scale_free", "raw"])
def test_multiplying_the_reward_by_10_leaves_the_adversary_unchanged(pair, form):
    """With the robot's return divided by the return range's width, a task whose reward is 10x
    gives the same adversary and the same point; the raw form (-R - lambda * cost) does not."""
    import torch

    from hrirobust.rigid.adversary import resolve_range

    scale_free = form == "scale_free"
    base = _cfg(1.0, steps=16_000)
    cfg = dataclasses.replace(base, scale_free=scale_free, eval_episodes=16)
    if not scale_free:  # the raw form's range: the scale-free one, so that only the reward differs
        cfg = dataclasses.replace(cfg, return_range=resolve_range(base, pair["trajs"], pair["human"]))
    one = train_adversary(pair["robot"], pair["human"], pair["trajs"], cfg)
    canon10 = _scaled(pair, 10.0)
    assert np.allclose(episode_robot_returns(canon10), 10 * episode_robot_returns(pair["trajs"]), rtol=1e-9)
    if not scale_free:
        cfg = dataclasses.replace(cfg, return_range=tuple(10 * v for v in cfg.return_range))
    ten = train_adversary(pair["robot"], pair["human"], canon10, cfg)
    diff = max(float((a - b).abs().max()) for a, b in zip(one["policy"].state_dict().values(),
                                                           ten["policy"].state_dict().values())
               if torch.is_floating_point(a))
    m1, m10 = one["metrics"], ten["metrics"]
    assert np.allclose(m10["return_range"], 10 * np.array(m1["return_range"]), rtol=1e-6)
    if scale_free:
        assert diff <= 1e-5, diff  # on this CPU bit for bit: PPO's reward normalisation absorbs the range's scale
        assert abs(m1["naturalness"] - m10["naturalness"]) <= 0.02, (m1, m10)
        assert abs(m1["adversarialness"] - m10["adversarialness"]) <= 0.02, (m1, m10)
    else:  # the test can fail: without the normalisation lambda weighs 10x less against R
        assert diff > 1e-4, diff


def test_the_range_is_the_canonical_return_and_a_robot_that_does_nothing(pair):
    from hrirobust.rigid.adversary import reference_range, static_robot_return

    natural, worst = reference_range(pair["trajs"], pair["human"])
    assert natural == pytest.approx(float(episode_robot_returns(pair["trajs"]).mean()))
    assert worst == pytest.approx(float(static_robot_return(pair["trajs"], pair["human"], 40).mean()))
    assert natural - worst > 5.0  # the RIGID reacher case: the robot matters


def test_a_task_where_the_robot_does_not_matter_is_refused(pair):
    """Canonical data of a robot that does nothing: the static robot is the reference pair, the range
    is empty, and the frontier could not rank robots: one usage error that says what to do."""
    from rigid_fixtures import ENV, KW

    from hrirobust.rigid.adversary import reference_range
    from hrirobust.rl.pair_rollout import pair_rollout

    still = pair_rollout(ENV, None, pair["human"], 40, np.random.default_rng(5), env_kwargs=KW, deterministic=False)
    with pytest.raises(UsageError, match="does not matter"):
        reference_range(still, pair["human"])


def test_a_robot_that_does_nothing_ranks_worse_than_the_co_optimised_robot(pair, tmp_path):
    """Issue 32 item 1: on one return range (the co-optimised pair's), the frontier of a robot that
    outputs zeros (its discriminator on its own canonical data) has a higher AUC than the
    co-optimised robot's."""
    from rigid_fixtures import ENV, KW

    from hrirobust.core.trajectories import save_pair_trajectories
    from hrirobust.rigid.frontier import FrontierConfig, run_frontier
    from hrirobust.rl.pair_rollout import pair_rollout

    still = pair_rollout(ENV, None, pair["human"], 40, np.random.default_rng(0), env_kwargs=KW, deterministic=False)
    save_pair_trajectories(tmp_path / "canonical-static", still)
    adv = dataclasses.replace(_cfg(1.0, steps=32_000), eval_episodes=16, range_from=str(pair["canonical"]))
    cfg = FrontierConfig(adversary=adv, rounds=1, per_round=3, seeds=1, videos=False)
    robot = run_frontier(str(pair["pair"]), str(pair["pair"]), str(pair["canonical"]), cfg, tmp_path / "f-robot")
    static = run_frontier("static", str(pair["pair"]), str(tmp_path / "canonical-static"), cfg, tmp_path / "f-static")
    assert static["auc"] > robot["auc"] + 0.1, (static, robot)


def test_the_thesis_preset_runs_without_a_warm_up(pair):
    """`--preset thesis` (one discriminator step per iteration, no warm-up, eq. 6.6, no floor): the
    first iteration asks for costs before any discriminator step, on inputs standardised by the
    canonical data."""
    from hrirobust.core.config import resolve_config
    from hrirobust.rigid.adversary import preset

    cfg = resolve_config(AdversaryConfig, None, ["ppo.total_steps=3200", "eval_episodes=4"], presets=preset("thesis"), lam=1.0)
    assert (cfg.disc_steps, cfg.disc_warmup, cfg.min_log_std, cfg.measure.cost_form) == (1, 0, None, "eq6.6")
    res = train_adversary(pair["robot"], pair["human"], pair["trajs"], cfg)
    assert res["measure"].updates == len(res["history"])  # one step per PPO iteration
    with pytest.raises(UsageError, match="preset"):
        preset("nope")
