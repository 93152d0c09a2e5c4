"""The batched gradient-MPC planner."""

from __future__ import annotations

import pytest
import torch

from hrirobust.envs.driving import core
from hrirobust.envs.driving.distributions import M_DEVEL
from hrirobust.ird.belief import WeightSpace
from hrirobust.ird.planner import FeatureSumCache, PlannerConfig, plan_batch

FAST = PlannerConfig(iterations=30, compile="off")


def _problems(n, rng):
    space = WeightSpace()
    return space.full(space.sample_prior(n, rng)), M_DEVEL.sample(n, rng)


def test_batched_planning_equals_planning_each_problem_alone(rng):
    w, e = _problems(4, rng)
    batch = plan_batch(w, e, FAST)
    for i in range(4):
        alone = plan_batch(w[i:i + 1], e[i:i + 1], FAST)
        assert torch.allclose(alone.controls[0], batch.controls[i], atol=1e-5)
        assert torch.allclose(alone.states[0], batch.states[i], atol=1e-5)


def test_planning_with_the_true_weights_beats_random_controls(rng):
    w = core.true_weights()
    e = M_DEVEL.sample(3, rng)
    plan = plan_batch(w, e, PlannerConfig(iterations=60, compile="off"))
    planned = plan.feature_sums @ w  # (3,)
    lo, hi = torch.tensor(core.U_LOW), torch.tensor(core.U_HIGH)
    g = torch.Generator().manual_seed(0)
    u = lo + (hi - lo) * torch.rand(16, 3, 10, 2, generator=g)
    _, feats = core.rollout(e.repeat(16, 1), u.reshape(48, 10, 2))
    random_r = (feats.sum(1) @ w).reshape(16, 3)
    assert (planned > random_r.max(0).values).all()
    zero_r = core.rollout(e, torch.zeros(3, 10, 2))[1].sum(1) @ w
    assert (planned > zero_r).all()


def test_controls_respect_their_bounds_and_replanning_executes_the_plan(rng):
    w, e = _problems(3, rng)
    w[:, core.FEATURES.index("control")] = 0.0  # nothing holds the controls back but the bounds
    w[:, core.FEATURES.index("lane")] = 4.0
    plan = plan_batch(w, e, FAST)
    lo, hi = torch.tensor(core.U_LOW), torch.tensor(core.U_HIGH)
    assert (plan.controls >= lo - 1e-6).all() and (plan.controls <= hi + 1e-6).all()
    assert plan.controls[..., 0].abs().max() == pytest.approx(core.STEER_BOUND, abs=1e-4)
    states, feats = core.rollout(e, plan.controls)
    assert torch.allclose(states, plan.states, atol=1e-6) and torch.allclose(feats, plan.features, atol=1e-6)
    assert plan.violations().shape == (3, 10, 7)


def test_feature_sum_cache_plans_each_pair_once(rng):
    w, e = _problems(2, rng)
    cache = FeatureSumCache(PlannerConfig(iterations=5, compile="off"))
    g = cache.grid(w, e)
    assert g.shape == (2, 2, 6) and cache.planned == 4
    again = cache.grid(w, e[:1])
    assert cache.planned == 4 and torch.equal(again[:, 0], g[:, 0])


@pytest.mark.slow
def test_compiled_planner_matches_eager(rng):
    w, e = _problems(64, rng)
    eager = plan_batch(w, e, PlannerConfig(compile="off"))
    compiled = plan_batch(w, e, PlannerConfig(compile="on"))
    r_eager, r_compiled = eager.feature_sums @ core.true_weights(), compiled.feature_sums @ core.true_weights()
    # the same arithmetic up to float rounding, which 400 Adam steps can amplify in a few rows
    assert ((r_eager - r_compiled).abs() < 1e-2).float().mean() >= 0.9
    assert abs(float(r_eager.mean() - r_compiled.mean())) < 0.05


def test_hand_written_adjoint_gradient_equals_autograd(rng):
    from hrirobust.ird.planner import _adjoint_grad, autograd_grad

    env = M_DEVEL.sample(32, rng)
    s0 = core.initial(env).double()
    s0[:, 0] = torch.tensor(rng.uniform(-0.3, 0.3, 32))  # some start outside the fences
    s0[:, 3] = torch.tensor(rng.uniform(0.0, 1.0, 32))
    w = torch.tensor(rng.uniform(0.2, 4.0, (32, 6)))
    u = torch.tensor(rng.uniform(-0.4, 0.5, (10, 2, 32)))
    ours, ref = _adjoint_grad(u, s0, w), autograd_grad(u, s0, w)
    assert torch.allclose(ours, ref, rtol=1e-5, atol=1e-5)


def test_planning_flushes_denormals_only_while_it_plans(rng):
    w, e = _problems(2, rng)
    tiny = torch.tensor([1e-38])
    assert float(tiny / 10) > 0  # denormals on before
    plan_batch(w, e, FAST)
    assert float(tiny / 10) > 0  # and after: the planner switched flushing off again
