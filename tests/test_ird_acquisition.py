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


def test_sign_flip_test_is_exact_up_to_40_pairs_and_sampled_past_it():
    assert sign_flip_test(np.array([-1.0, -2.0, -3.0])) == pytest.approx(1 / 8)
    assert sign_flip_test(np.array([1.0, 2.0, 3.0])) == pytest.approx(1.0)
    assert sign_flip_test(np.array([-1.0, 1.0])) == pytest.approx(0.75)
    # every pair favours the first: only the observed pattern is as low, p = 1 / 2^n, exactly
    for n in (5, 30, 40):
        assert sign_flip_test(-np.ones(n)) == 2.0 ** -n
    assert sign_flip_test(-np.arange(1.0, 31.0)) == 2.0 ** -30
    # hand-worked: |d| = 1, 2, 3 with 1 positive: sums <= -4 are (-1-2-3) and (+1-2-3) -> 2/8
    assert sign_flip_test(np.array([1.0, -2.0, -3.0])) == pytest.approx(2 / 8)
    # ties with the observed sum count: d = (-1, -1, +2) has sum 0; of the sums of +-1 +-1 +-2
    # (4, 0, 2, -2, 2, -2, 0, -4) five are <= 0
    assert sign_flip_test(np.array([-1.0, -1.0, 2.0])) == pytest.approx(5 / 8)
    # the meet-in-the-middle count is the brute-force enumeration's
    d = np.random.default_rng(1).normal(0.1, 1, 13)
    signs = ((np.arange(2 ** 13)[:, None] >> np.arange(13)) & 1) * 2 - 1
    brute = float(((signs * np.abs(d)).sum(1) <= d.sum() + 1e-9).mean())
    assert sign_flip_test(d) == pytest.approx(brute)
    # past 40 pairs: Monte Carlo over 20,000 flips with the observed one counted
    assert sign_flip_test(-np.ones(41)) == pytest.approx(1 / 20001)
    assert 0.0 < sign_flip_test(np.random.default_rng(0).normal(0, 1, 30)) < 1.0


def test_bootstrap_interval_and_standardised_effect_on_hand_worked_data():
    from hrirobust.ird.experiment import bootstrap_ci, effect_size_dz

    assert bootstrap_ci(np.full(30, 0.25)) == (pytest.approx(0.25), pytest.approx(0.25))  # constant data
    # two values: resampled means are 0, 1/2, 1 with chances 1/4, 1/2, 1/4 -> the 95% interval is [0, 1]
    assert bootstrap_ci(np.array([0.0, 1.0])) == (0.0, 1.0)
    lo, hi = bootstrap_ci(np.random.default_rng(0).normal(0, 1, 400))
    assert -0.2 < lo < 0 < hi < 0.2 and hi - lo == pytest.approx(2 * 1.96 / 20, rel=0.1)
    assert all(np.isnan(bootstrap_ci(np.array([]))))
    assert effect_size_dz(np.array([-1.0, -2.0, -3.0])) == pytest.approx(-2.0)  # mean -2, sd 1
    assert effect_size_dz(np.array([-1.0, -1.0])) == -np.inf
    assert np.isnan(effect_size_dz(np.array([0.5])))


def test_summary_pairs_repetitions_of_initial_environments_and_seeds():
    """30 repetitions (6 initial environments x 5 seeds): infogain lower in every one -> exact
    p = 2^-30 over the pairs and 2^-6 over the environments; the proxy is a baseline too."""
    rows = []
    for e in range(6):
        for seed in range(5):
            for m, r in (("infogain", 0.1), ("random", 0.2), ("difficulty", 0.1)):
                rows.append({"mode": "joint", "method": m, "seed": seed, "initial_env": e, "iteration": 3,
                             "regret_samples": r + 0.01 * e + (0.05 if m == "difficulty" and seed == 0 else 0.0),
                             "regret_mean": r, "regret_proxy": 0.3, "violations_samples": 1.0,
                             "w_star_percentile": 0.5, "ratio_next": float("nan")})
    table, tests = summarise(rows)
    assert {t["comparison"] for t in tests} == {"infogain < random", "infogain < difficulty", "infogain < proxy"}
    t = {(t["comparison"], t["metric"]): t for t in tests}
    rnd = t["infogain < random", "regret_samples"]
    assert (rnd["n_pairs"], rnd["wins"], rnd["n_envs"]) == (30, 30, 6)
    assert rnd["p_sign_flip"] == 2.0 ** -30 and rnd["p_envs"] == 2.0 ** -6
    assert rnd["mean_diff"] == pytest.approx(-0.1) and rnd["diff_ci_low"] == pytest.approx(-0.1)
    assert rnd["diff_ci_high"] == pytest.approx(-0.1) and rnd["d_z"] == -np.inf
    dif = t["infogain < difficulty", "regret_samples"]  # lower in the 6 seed-0 pairs, tied in 24
    assert dif["wins"] == 6 and dif["p_sign_flip"] == pytest.approx(2.0 ** -6)
    assert dif["mean_diff"] == pytest.approx(-0.01) and dif["d_z"] == pytest.approx(-0.01 / np.std([-0.05] * 6 + [0] * 24, ddof=1))
    prox = t["infogain < proxy", "regret_samples"]
    assert prox["wins"] == 30 and prox["mean_diff"] == pytest.approx(0.1 + 0.025 - 0.3)  # 0.1 + 0.01 e - 0.3
    row = next(r for r in table if r["method"] == "infogain")
    assert row["n"] == 30 and row["regret_samples_ci_low"] < row["regret_samples"] < row["regret_samples_ci_high"]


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
    assert {t["comparison"] for t in tests if t["mode"] == "joint"} == {"infogain < random", "infogain < difficulty",
                                                                       "infogain < proxy"}
    assert {t["metric"] for t in tests} == {"regret_samples", "regret_mean"}
    assert {t["mode"] for t in tests} == {"joint"}  # modes are never pooled
    t = next(t for t in tests if t["comparison"] == "infogain < random" and t["metric"] == "regret_samples")
    assert t["wins"] == 4 and t["p_sign_flip"] == pytest.approx(1 / 16) and t["mean_diff"] == pytest.approx(-0.1)
    row = next(r for r in table if r["method"] == "infogain" and r["mode"] == "joint")
    assert row["n"] == 4 and row["regret_samples_first"] == pytest.approx(row["regret_samples"] + 0.5)
