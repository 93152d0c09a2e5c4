"""Acquisition functions and the experiment's statistics."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hrirobust.core.errors import UsageError
from hrirobust.envs.driving import core
from hrirobust.ird.acquisition import info_gain, scores_for
from hrirobust.ird.belief import ParticleBelief, WeightSpace
from hrirobust.ird.experiment import sign_flip_test, summarise
from hrirobust.ird.planner import FeatureSumCache, PlannerConfig

FAR = [0.13, 50.0, 0.13, 60.0, 0.13, 70.0, 0.13, 80.0]  # nothing near the road ahead
CONES = [0.13, 50.0, 0.13, 60.0, -0.13, 0.9, 0.0, 1.3]  # cones where the ego car merges


def test_information_gain_prefers_the_candidate_that_separates_two_hypotheses(rng):
    space = WeightSpace()
    careful, careless = core.true_weights().clone(), core.true_weights().clone()
    careful[core.FEATURES.index("obstacle")] = 4.0
    careless[core.FEATURES.index("obstacle")] = 0.25
    belief = ParticleBelief(space, torch.stack([careful] * 4 + [careless] * 4))
    candidates = torch.tensor([FAR, CONES])
    cache = FeatureSumCache(PlannerConfig(iterations=40, compile="off"))
    norm = space.full(space.sample_prior(8, rng))
    scores = info_gain(belief, candidates, norm, cache, mode="independent")
    # without cones both hypotheses drive alike: nothing to learn; with them they differ
    assert float(scores[0]) == pytest.approx(0.0, abs=1e-6)
    assert scores[1] > 1e-4
    joint = info_gain(belief, candidates, norm, cache, mode="joint", designed=torch.tensor([FAR]))
    assert joint[1] > joint[0]


def test_difficulty_and_random_scores(rng):
    belief = ParticleBelief.from_prior(WeightSpace(), 4, rng)
    near = [0.0, 0.3, 0.13, 0.4, -0.13, 0.3, 0.0, 0.6]
    c = torch.tensor([FAR, near])
    cache = FeatureSumCache(PlannerConfig(iterations=2, compile="off"))
    d = scores_for("difficulty", belief, c, torch.ones(2, 6), cache, rng)
    assert int(torch.argmax(d)) == 1
    r1 = scores_for("random", belief, c, torch.ones(2, 6), cache, np.random.default_rng(5))
    r2 = scores_for("random", belief, c, torch.ones(2, 6), cache, np.random.default_rng(5))
    assert torch.equal(r1, r2) and r1.shape == (2,)
    with pytest.raises(UsageError, match="unknown acquisition"):
        scores_for("oracle", belief, c, torch.ones(2, 6), cache, rng)


def test_sign_flip_test_is_exact_for_small_n_and_sampled_past_it():
    assert sign_flip_test(np.array([-1.0, -2.0, -3.0])) == pytest.approx(1 / 8)
    assert sign_flip_test(np.array([1.0, 2.0, 3.0])) == pytest.approx(1.0)
    assert sign_flip_test(np.array([-1.0, 1.0])) == pytest.approx(0.75)
    # n = 40 would be 2^40 patterns: Monte Carlo, close to the exact tail of all-negative = tiny
    assert sign_flip_test(-np.ones(40)) == pytest.approx(1 / 20001)
    d = np.random.default_rng(0).normal(0, 1, 30)
    assert 0.0 < sign_flip_test(d) < 1.0


def test_summary_compares_infogain_with_each_baseline_over_seeds():
    rows = []
    for seed in range(4):
        for m, r in (("infogain", 0.1), ("random", 0.2), ("difficulty", 0.15)):
            for it in (0, 2):
                rows.append({"mode": "joint", "method": m, "seed": seed, "iteration": it,
                             "regret_samples": r + 0.01 * seed + (0.5 if it == 0 else 0.0),
                             "regret_mean": r + 0.01 * seed, "regret_proxy": r, "violations_samples": 1.0,
                             "w_star_percentile": 0.5, "ratio_next": float("nan")})
    table, tests = summarise(rows)
    assert {t["comparison"] for t in tests if t["mode"] == "joint"} == {"infogain < random", "infogain < difficulty"}
    assert {t["metric"] for t in tests} == {"regret_samples", "regret_mean"}
    assert {t["mode"] for t in tests} == {"joint"}  # modes are never pooled
    t = next(t for t in tests if t["comparison"] == "infogain < random" and t["metric"] == "regret_samples")
    assert t["wins"] == 4 and t["p_sign_flip"] == pytest.approx(1 / 16) and t["mean_diff"] == pytest.approx(-0.1)
    row = next(r for r in table if r["method"] == "infogain" and r["mode"] == "joint")
    assert row["n"] == 4 and row["regret_samples_first"] == pytest.approx(row["regret_samples"] + 0.5)
