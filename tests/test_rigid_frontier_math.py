"""RIGID frontier maths: LARGEST-JUMP (thesis Alg. 6) and Alg. 5's refinement on hand-worked
examples, Pareto sets, frontier AUC and the adversarialness normalisation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrirobust.rigid.frontier_math import (
    LAMBDA_MAX,
    LAMBDA_MIN,
    LAMBDA_RTOL,
    adversarialness,
    distinct_history,
    frontier_auc,
    largest_jump,
    log_spaced,
    next_lambdas,
    pareto_front,
    pareto_mask,
    refine_interval,
)


def test_log_spaced_over_the_thesis_range():
    lam = log_spaced(LAMBDA_MIN, LAMBDA_MAX, 6)
    assert lam[0] == pytest.approx(1e-5) and lam[-1] == pytest.approx(10.0)
    ratios = lam[1:] / lam[:-1]
    assert np.allclose(ratios, ratios[0]) and ratios[0] == pytest.approx(10 ** 1.2)
    inner = log_spaced(1e-3, 1e-1, 3, endpoints=False)  # strictly inside: quarters of the log range
    assert np.allclose(np.log10(inner), [-2.5, -2.0, -1.5])


def test_largest_jump_two_jumps_tie_goes_to_the_later_position():
    # L = 2. Gaps per position i (lowest of s[i-1..i], highest of s[i..i+1]):
    # i=0: 0.2-0.1, i=1: 0.8-0.1 (idx 0, 2), i=2: 0.9-0.2 (idx 1, 3), i=3: 0.9-0.8.
    # 0.7 ties at i=1 and i=2; Alg. 6's loop from the end with a strict '>' keeps i=2.
    assert largest_jump([0.1, 0.2, 0.8, 0.9], [1.0, 2.0, 3.0, 4.0]) == (2.0, 4.0)


def test_largest_jump_noisy_sequence_window_2_and_3():
    s = [0.0, 0.5, 0.3, 0.35, 0.9, 1.0]
    lam = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    # L=2 gaps: 0.5, 0.5, 0.05, 0.6, 0.65 (i=4: min(0.35, 0.9) at idx 3, max(0.9, 1.0) at idx 5), 0.1
    assert largest_jump(s, lam, window=2) == (4.0, 6.0)
    # L=3 gaps: 0.5, 0.5, 0.9 (i=2: min(s0..s2)=0 at idx 0, max(s2..s4)=0.9 at idx 4), 0.7, 0.7, 0.65
    assert largest_jump(s, lam, window=3) == (1.0, 5.0)
    # the order runs are given in does not matter: Alg. 6 sorts by lambda first
    perm = [3, 0, 5, 1, 4, 2]
    assert largest_jump(np.array(s)[perm], np.array(lam)[perm], window=2) == (4.0, 6.0)


def test_largest_jump_flat_sequence_picks_the_last_window():
    # every gap 0: the last position wins, its window minimum is the first index in the window
    assert largest_jump([0.5, 0.5, 0.5, 0.5], [1.0, 2.0, 3.0, 4.0]) == (3.0, 4.0)


def test_largest_jump_refuses_bad_input():
    with pytest.raises(ValueError):
        largest_jump([0.5], [1.0])
    with pytest.raises(ValueError):
        largest_jump([0.1, 0.2], [1.0, 2.0], window=1)
    with pytest.raises(ValueError):
        largest_jump([0.1, 0.2], [1.0])


def test_algorithm_5_rounds():
    first = next_lambdas([], [], k=6)
    assert np.allclose(first, log_spaced(1e-5, 10.0, 6))
    # a mode change between the 3rd and 5th lambdas: gaps at i=2: 0.6-0.02, i=3: 0.95-0.05 (largest),
    # i=4: 1.0-0.6, so LARGEST-JUMP returns (first[2], first[4])
    nat = [0.0, 0.02, 0.05, 0.6, 0.95, 1.0]
    lo, hi = largest_jump(nat, first)
    assert (lo, hi) == (pytest.approx(first[2]), pytest.approx(first[4]))
    # the round refines the adjacent interval of that pair with the larger rise: 0.6 - 0.05 from
    # first[2] to first[3] (0.95 - 0.6 from first[3] to first[4] is smaller)
    assert refine_interval(nat, first) == (pytest.approx(first[2]), pytest.approx(first[3]))
    lo, hi = first[2], first[3]
    second = next_lambdas(nat, first, k=6)
    assert len(second) == 6 and (second > lo).all() and (second < hi).all()
    assert np.allclose(np.diff(np.log(second)), np.log(hi / lo) / 7)
    literal = next_lambdas(nat, first, k=6, endpoints=True)
    assert literal[0] == pytest.approx(lo) and literal[-1] == pytest.approx(hi)
    with pytest.raises(ValueError, match="two or more distinct lambdas"):
        next_lambdas([0.5], [1.0])


POINTS = [(0.1, 0.9), (0.5, 0.5), (0.4, 0.4), (0.9, 0.2), (0.9, 0.1), (0.2, 0.9)]
"""(naturalness, adversarialness): (0.4, 0.4) is dominated by (0.5, 0.5), (0.9, 0.1) by (0.9, 0.2),
(0.1, 0.9) by (0.2, 0.9)."""


def test_pareto_set_by_hand():
    x, y = np.array(POINTS).T
    assert pareto_mask(x, y).tolist() == [False, True, False, True, False, True]
    xs, ys = pareto_front(x, y)
    assert xs.tolist() == [0.2, 0.5, 0.9] and ys.tolist() == [0.9, 0.5, 0.2]
    # duplicates are all non-dominated, and listed once on the front
    assert pareto_mask([0.5, 0.5], [0.5, 0.5]).tolist() == [True, True]
    assert pareto_front([0.5, 0.5], [0.5, 0.5])[0].tolist() == [0.5]


def test_frontier_auc_by_hand():
    x, y = np.array(POINTS).T
    # staircase: 0.2 * 0.9 + (0.5 - 0.2) * 0.5 + (0.9 - 0.5) * 0.2
    assert frontier_auc(x, y) == pytest.approx(0.41)
    # linear: 0.2 * 0.9 + 0.3 * (0.9 + 0.5) / 2 + 0.4 * (0.5 + 0.2) / 2
    assert frontier_auc(x, y, kind="linear") == pytest.approx(0.53)
    assert frontier_auc([], []) == 0.0
    assert frontier_auc([1.0], [1.0]) == pytest.approx(1.0)
    # over naturalness [0, 0.3] only: 0.2 * 0.9 + (0.3 - 0.2) * 0.5; beyond the last point, as without
    assert frontier_auc(x, y, upto=0.3) == pytest.approx(0.23)
    assert frontier_auc(x, y, upto=1.0) == pytest.approx(0.41)
    with pytest.raises(ValueError, match="staircase"):
        frontier_auc(x, y, kind="linear", upto=0.5)
    assert frontier_auc([0.3], [0.7]) == pytest.approx(0.21)
    # a dominated point changes nothing; a dominating one never lowers the area
    assert frontier_auc(np.append(x, 0.3), np.append(y, 0.3)) == pytest.approx(0.41)
    assert frontier_auc(np.append(x, 0.7), np.append(y, 0.6)) > 0.41
    # values outside [0, 1] are clipped
    assert frontier_auc([1.5], [2.0]) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        frontier_auc(x, y, kind="spline")


def test_adversarialness_range():
    assert adversarialness(100.0, natural_return=100.0, worst_return=-100.0) == 0.0
    assert adversarialness(0.0, 100.0, -100.0) == pytest.approx(0.5)
    assert adversarialness(-300.0, 100.0, -100.0) == 1.0  # clipped
    assert adversarialness(200.0, 100.0, -100.0) == 0.0  # better than canonical: clipped
    # the thesis' range: -R in [200, 1400]
    assert adversarialness(-800.0, natural_return=-200.0, worst_return=-1400.0) == pytest.approx(0.5)
    assert np.allclose(adversarialness(np.array([100.0, 0.0]), 100.0, -100.0), [0.0, 0.5])
    with pytest.raises(ValueError):
        adversarialness(0.0, natural_return=-1.0, worst_return=1.0)


def _new(nxt, history) -> bool:
    """No lambda of `nxt` equals one of `history` (or another of `nxt`) at LAMBDA_RTOL."""
    x = np.log(np.concatenate([np.asarray(history, float), nxt]))
    d = np.abs(x[:, None] - x[None, :])
    np.fill_diagonal(d, np.inf)
    return bool(d[len(history):].min() > LAMBDA_RTOL)


def test_the_observed_round_refines_the_large_rise_and_never_repeats_a_lambda():
    # round 1 gave 0.006 / 0.011 / 0.748 at 1e-5 / 0.01 / 10. L = 2 gaps: i=0: 0.011-0.006,
    # i=1: 0.748-0.006 (idx 0, 2: the whole range), i=2: 0.748-0.011. Alg. 6's pair is (1e-5, 10),
    # whose 3 inner log-spaced points were 10^-3.5, 0.01, 10^-0.5: 0.01 again. The rises inside
    # the pair are 0.005 (1e-5 -> 0.01) and 0.737 (0.01 -> 10): the round refines (0.01, 10).
    nat, lam = [0.006, 0.011, 0.748], [1e-5, 0.01, 10.0]
    assert largest_jump(nat, lam) == (1e-5, 10.0)
    assert refine_interval(nat, lam) == (0.01, 10.0)
    nxt = next_lambdas(nat, lam, k=3)
    assert np.allclose(np.log10(nxt), [-1.25, -0.5, 0.25])  # quarters of the 3 decades above 0.01
    assert (nxt > 0.01).all() and (nxt < 10.0).all() and _new(nxt, lam)


def test_ties_go_to_the_largest_index():
    # L = 2 on [0.1, 0.5, 0.9]: the pair is (idx 0, idx 2); its two adjacent rises 0.4 and 0.4 tie,
    # the later (2, 3) wins
    assert refine_interval([0.1, 0.5, 0.9], [1.0, 2.0, 3.0]) == (2.0, 3.0)
    # two window positions tie (test above: pairs (1, 3) and (2, 4)); the later pair (2, 4) wins
    # and of its rises 0.6 (2 -> 3) and 0.1 (3 -> 4), the larger
    assert refine_interval([0.1, 0.2, 0.8, 0.9], [1.0, 2.0, 3.0, 4.0]) == (2.0, 3.0)
    # equal rises in two separate places: the one at the larger lambda
    assert refine_interval([0.0, 0.5, 0.5, 1.0], [1.0, 2.0, 3.0, 4.0]) == (3.0, 4.0)


def test_a_collapsed_range_refines_next_to_the_most_natural_point():
    # naturalness only falls (the adversaries of a robot the canonical data does not describe):
    # LARGEST-JUMP's window collapses to one lambda, (10, 10). The most natural point is 1e-5,
    # whose only interval is the one above it
    lam = log_spaced(LAMBDA_MIN, LAMBDA_MAX, 6, endpoints=True)
    s = [0.0044, 0.0028, 0.0016, 0.0016, 0.0013, 0.0]
    assert largest_jump(s, lam) == (lam[-1], lam[-1])
    assert refine_interval(s, lam) == (lam[0], lam[1])
    nxt = next_lambdas(s, lam, k=6)
    assert len(set(np.round(nxt, 12))) == 6 and (nxt > lam[0]).all() and (nxt < lam[1]).all()
    # flat: every point ties as most natural, the largest lambda wins; its interval is below it
    assert refine_interval([0.5] * 4, [1.0, 2.0, 3.0, 4.0]) == (3.0, 4.0)
    # most natural in the middle (a tie of 1e-2 and 1e-3; the larger lambda): the wider interval
    # next to it, 3 decades above rather than 1 below; on equal widths the upper one
    assert refine_interval([0.5, 0.5, 0.2], [1e-3, 1e-2, 10.0]) == (1e-2, 10.0)
    assert refine_interval([0.5, 0.5, 0.2], [1.0, 10.0, 100.0]) == (10.0, 100.0)
    assert refine_interval([0.5, 0.2, 0.2], [1.0, 10.0, 1e3]) == (1.0, 10.0)


def test_repeated_lambdas_are_one_point_with_their_mean_naturalness():
    lam, s = distinct_history([0.2, 0.6, 0.9, 0.1], [1.0, 3.0, 2.0, 1.0 * (1 + 1e-12)])
    assert lam.tolist() == [1.0, 2.0, 3.0] and s == pytest.approx([0.15, 0.9, 0.6])
    # 0.01 run twice, at 0.011 and 0.031 (mean 0.021): the rise 0.748 - 0.021 above it stays the
    # largest; the new lambdas are strictly between 0.01 and 10
    nat, lams = [0.006, 0.011, 0.748, 0.031], [1e-5, 0.01, 10.0, 0.01]
    assert refine_interval(nat, lams) == (0.01, 10.0)
    nxt = next_lambdas(nat, lams, k=6)
    assert (nxt > 0.01).all() and (nxt < 10.0).all() and _new(nxt, lams)
    # averaging decides: 1 run twice at 0 and 0.8 (mean 0.4) against 2 at 0.5 is a rise of 0.1,
    # against 3 at 0.3 a fall: the round refines (1, 2)
    assert refine_interval([0.0, 0.8, 0.5, 0.3], [1.0, 1.0, 2.0, 3.0]) == (1.0, 2.0)


def test_fewer_than_two_distinct_lambdas_is_a_value_error():
    for nat, lam in (([0.5], [1.0]), ([0.5, 0.7], [1.0, 1.0]), ([0.1, 0.2], [2.0, 2.0 * (1 + 1e-11)])):
        with pytest.raises(ValueError, match="two or more distinct lambdas"):
            next_lambdas(nat, lam)
        with pytest.raises(ValueError, match="two or more distinct lambdas"):
            largest_jump(nat, lam)
    with pytest.raises(ValueError, match="> 0"):
        next_lambdas([0.1, 0.2], [0.0, 1.0])
    with pytest.raises(ValueError, match="finite"):
        next_lambdas([0.1, float("nan")], [1.0, 2.0])


def test_an_interval_too_narrow_for_new_lambdas_gives_way_to_the_widest():
    # the largest rise lies between lambdas 1 and 1 + 3e-9: 6 new lambdas spaced 3e-9 / 7 would be
    # within LAMBDA_RTOL of each other, so the round refines the widest interval, (1 + 3e-9, 10)
    lam = [0.5, 1.0, 1.0 + 3e-9, 10.0]
    assert refine_interval([0.0, 0.0, 1.0, 1.0], lam, k=6) == (lam[2], 10.0)
    assert _new(next_lambdas([0.0, 0.0, 1.0, 1.0], lam, k=6), lam)
    with pytest.raises(ValueError, match="too narrow"):
        next_lambdas([0.0, 1.0], [1.0, 1.0 + 3e-9], k=6)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 30), st.sampled_from([0.0, 0.1, 0.5, 1.0]) | st.floats(0, 1)),
                min_size=2, max_size=24),
       st.integers(1, 8), st.integers(2, 4), st.integers(0, 3))
def test_the_next_round_never_asks_for_a_lambda_of_the_history(runs, k, window, rounds):
    # lambdas on a grid of 31 log-spaced values (so that repeats are common), naturalness with
    # ties; then more rounds, each given the naturalness of a random function of lambda
    if len({i for i, _ in runs}) < 2:
        runs = [*runs, ((runs[0][0] + 1) % 31, 0.5)]
    grid = log_spaced(LAMBDA_MIN, LAMBDA_MAX, 31)
    lam = [float(grid[i]) for i, _ in runs]
    nat = [s for _, s in runs]
    rng = np.random.default_rng(len(runs) * 97 + k)
    for _ in range(rounds + 1):
        nxt = next_lambdas(nat, lam, k=k, window=window)
        assert len(nxt) == k and _new(nxt, lam)
        lam += nxt.tolist()
        nat += rng.choice([0.0, 0.5, 1.0], k).tolist()
