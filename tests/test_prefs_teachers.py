"""Simulated teachers (B-Pref semantics) on constructed returns, and the preference dataset."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_prefs import synthetic_trajectories

from hrirobust.core.errors import UsageError
from hrirobust.prefs.dataset import all_pairs, build_dataset, load_dataset, save_dataset
from hrirobust.prefs.teachers import Teacher, make_teacher, myopic_returns


def steps(returns, horizon=4):
    """(m, T) per-step rewards whose sums are `returns` (spread evenly), and full masks."""
    r = np.repeat(np.asarray(returns, float)[:, None] / horizon, horizon, axis=1)
    return r, np.ones_like(r, dtype=bool)


def test_oracle_prefers_higher_return(rng):
    ra, ma = steps([1.0, 5.0, 2.0])
    rb, mb = steps([3.0, 1.0, 2.0])
    ans = Teacher().respond(ra, rb, ma, mb, rng)
    assert ans.label.tolist() == [1.0, 0.0, 0.5]  # exact tie is a soft label
    assert ans.keep.all()


def test_oracle_ignores_padding(rng):
    ra, ma = steps([1.0], horizon=4)
    rb = np.array([[0.25, 0.25, 100.0, 100.0]])
    mb = np.array([[True, True, False, False]])
    assert Teacher().respond(ra, rb, ma, mb, rng).label.tolist() == [0.0]


def test_stochastic_matches_bradley_terry(rng):
    m = 20000
    ra, ma = steps(np.zeros(m))
    rb, mb = steps(np.full(m, 1.0))
    lab = make_teacher("stochastic").respond(ra, rb, ma, mb, rng).label  # beta = 1
    assert abs(lab.mean() - 1 / (1 + np.exp(-1.0))) < 0.015
    lab5 = make_teacher("stochastic", beta=5.0).respond(ra, rb, ma, mb, rng).label
    assert abs(lab5.mean() - 1 / (1 + np.exp(-5.0))) < 0.01


def test_deterministic_under_seed():
    ra, ma = steps(np.linspace(-1, 1, 500))
    rb, mb = steps(np.linspace(1, -1, 500))
    t = make_teacher("mistakes", mistake_eps=0.3)
    a = t.respond(ra, rb, ma, mb, np.random.default_rng(7)).label
    b = t.respond(ra, rb, ma, mb, np.random.default_rng(7)).label
    c = t.respond(ra, rb, ma, mb, np.random.default_rng(8)).label
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_myopic_weights_recent_steps_more(rng):
    # a earns its reward early, b late; undiscounted equal, myopic prefers the late one
    ra = np.array([[1.0, 0.0, 0.0, 0.0]])
    rb = np.array([[0.0, 0.0, 0.0, 1.0]])
    mask = np.ones_like(ra, dtype=bool)
    g = 0.5
    np.testing.assert_allclose(myopic_returns(ra, mask, g), [g ** 3])
    np.testing.assert_allclose(myopic_returns(rb, mask, g), [1.0])
    assert make_teacher("myopic", gamma=g).respond(ra, rb, mask, mask, rng).label.tolist() == [1.0]
    assert Teacher().respond(ra, rb, mask, mask, rng).label.tolist() == [0.5]
    # weights count from each episode's own last real step
    rc = np.array([[0.0, 1.0, 0.0, 0.0]])
    mc = np.array([[True, True, False, False]])
    np.testing.assert_allclose(myopic_returns(rc, mc, g), [1.0])


def test_mistakes_flip_fraction(rng):
    ra, ma = steps(np.zeros(20000))
    rb, mb = steps(np.ones(20000))
    lab = make_teacher("mistakes").respond(ra, rb, ma, mb, rng).label  # eps = 0.1
    assert abs((lab == 0).mean() - 0.1) < 0.01


def test_skip_drops_pairs_below_threshold(rng):
    ra, ma = steps([1.0, 4.0, -3.0])
    rb, mb = steps([2.0, 0.0, -2.5])
    # threshold = 0.5 * mean_return(4) = 2: keep only pairs whose better return exceeds 2
    ans = make_teacher("skip", skip_threshold=0.5).respond(ra, rb, ma, mb, rng, mean_return=4.0)
    assert ans.keep.tolist() == [False, True, False]
    # negative returns: threshold 1.0 * (-2.8) = -2.8; the last pair's best (-2.5) survives
    ans = make_teacher("skip", skip_threshold=1.0).respond(ra, rb, ma, mb, rng, mean_return=-2.8)
    assert ans.keep.tolist() == [True, True, True]


def test_equal_gives_soft_labels(rng):
    ra, ma = steps([1.0, 1.0, -5.0])
    rb, mb = steps([1.05, 3.0, -5.3])
    ans = make_teacher("equal", equal_threshold=0.1).respond(ra, rb, ma, mb, rng, mean_return=-4.0)
    assert ans.label.tolist() == [0.5, 1.0, 0.5]  # margin 0.4: |diff| 0.05 and 0.3 are equal


def test_bad_parameters_are_usage_errors():
    with pytest.raises(UsageError, match="--teacher"):
        make_teacher("lazy")
    with pytest.raises(UsageError, match="--gamma"):
        make_teacher("myopic", gamma=1.5)
    with pytest.raises(UsageError, match="--beta"):
        make_teacher("stochastic", beta=0.0)


def test_all_pairs_count():
    idx = np.arange(324)
    p = all_pairs(idx)
    assert p.shape == (52326, 2) and (p[:, 0] < p[:, 1]).all()
    assert len({tuple(x) for x in p.tolist()}) == 52326


def test_dataset_splits_disjoint_and_roundtrip(tmp_path, rng):
    trajs = synthetic_trajectories(40, 8, rng)
    ds = build_dataset(trajs, n_val=8, n_test=10, teacher=make_teacher("mistakes", mistake_eps=0.2), rng=rng)
    idx = {k: set(v.index.tolist()) for k, v in ds.splits.items()}
    assert not (idx["train"] & idx["val"]) and not (idx["train"] & idx["test"]) and not (idx["val"] & idx["test"])
    assert len(ds.splits["test"]) == 45 and len(ds.splits["train"]) == 22 * 21 // 2
    for s in ds.splits.values():  # pairs stay inside their split
        assert set(s.pairs.ravel().tolist()) <= set(s.index.tolist())
        # the oracle label is the sign of the true-return difference
        ret = trajs.returns
        assert np.array_equal(s.oracle, (ret[s.pairs[:, 1]] > ret[s.pairs[:, 0]]).astype(np.float32))
    assert 0.1 < ds.splits["train"].disagreement < 0.3
    save_dataset(tmp_path / "p", ds)
    back = load_dataset(tmp_path / "p")
    assert np.array_equal(back.splits["train"].pairs, ds.splits["train"].pairs)
    assert np.array_equal(back.trajectories.features, trajs.features)
    with pytest.raises(UsageError, match="LunarLander"):
        load_dataset(tmp_path / "p", env_id="hrirobust/LunarLander-v0")


def test_a_composed_teacher_is_recorded_as_what_it_is():
    assert make_teacher("oracle").name == "oracle"
    assert make_teacher("oracle", beta=1.0).name == "stochastic (beta 1)"
    assert make_teacher("mistakes", beta=2.0).name == "stochastic (beta 2) + mistakes (mistake_eps 0.1)"
    assert make_teacher("myopic").name == "myopic (gamma 0.99)"



def test_skip_with_negative_returns_warns(capsys, monkeypatch):
    from hrirobust.core import errors

    monkeypatch.setattr(errors, "_WARNED", set())
    trajs = synthetic_trajectories(12, 5, np.random.default_rng(0))
    assert trajs.returns.mean() < 0  # Reacher-like: distance penalties
    build_dataset(trajs, 3, 3, make_teacher("skip"), np.random.default_rng(0))
    err = capsys.readouterr().err
    assert "skip: the mean true return is negative" in err and "above 1" in err
    build_dataset(trajs, 3, 3, make_teacher("skip", skip_threshold=1.5), np.random.default_rng(0))
    assert capsys.readouterr().err == ""
