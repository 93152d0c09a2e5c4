"""RIGID frontier maths: LARGEST-JUMP (thesis Alg. 6) and Alg. 5's refinement on hand-worked
examples, Pareto sets, frontier AUC and the adversarialness normalisation."""

from __future__ import annotations

import numpy as np
import pytest

from hrirobust.rigid.frontier_math import (
    LAMBDA_MAX,
    LAMBDA_MIN,
    adversarialness,
    frontier_auc,
    largest_jump,
    log_spaced,
    next_lambdas,
    pareto_front,
    pareto_mask,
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
    second = next_lambdas(nat, first, k=6)
    assert len(second) == 6 and (second > lo).all() and (second < hi).all()
    assert np.allclose(np.diff(np.log(second)), np.log(hi / lo) / 7)
    literal = next_lambdas(nat, first, k=6, endpoints=True)
    assert literal[0] == pytest.approx(lo) and literal[-1] == pytest.approx(hi)
    with pytest.raises(ValueError):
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


def test_next_lambdas_when_naturalness_rises_nowhere_refines_next_to_the_collapsed_jump():
    # a first round where naturalness only falls (the adversaries of a robot the canonical data
    # does not describe): LARGEST-JUMP gives (10, 10); the next round lies between 0.63 and 10
    lam = log_spaced(LAMBDA_MIN, LAMBDA_MAX, 6, endpoints=True)
    s = [0.0044, 0.0028, 0.0016, 0.0016, 0.0013, 0.0]
    assert largest_jump(s, lam) == (lam[-1], lam[-1])
    nxt = next_lambdas(s, lam, k=6)
    assert len(set(np.round(nxt, 12))) == 6 and (nxt > lam[-2]).all() and (nxt < lam[-1]).all()
