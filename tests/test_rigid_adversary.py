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
