"""Datasets as in the papers: one test set for every size, oracle-labelled held-out splits,
splits balanced across noise levels, and --heldout-from."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from hrirobust.core.artifacts import load_artifact
from hrirobust.prefs.dataset import load_dataset, save_dataset, split_counts, stratum_counts

ENV = "hrirobust/Reacher-v0"
EPS = "0,0.5,1"


@pytest.fixture(scope="module")
def pol(tmp_path_factory):
    from tests.test_prefs_cli import save_random_policy

    d = tmp_path_factory.mktemp("splits")
    save_random_policy(d / "pol")
    return d


def gen(cli, d, name, *args, size="6", val="6", test="6"):
    code, out, err = cli("prefs-generate", "--policy", d / "pol", "--size", size, "--val", val, "--test", test,
                         "--epsilons", EPS, "--seed", "4", "--max-steps", "10", *args, "--out", d / name,
                         "--format", "json")
    assert code == 0, err
    return load_dataset(d / name), json.loads(out)


def same_split(a, b, split):
    """The split's trajectories (step for step), pairs and labels are equal in a and b."""
    sa, sb = a.splits[split], b.splits[split]
    for f in ("index", "pairs", "label", "oracle"):
        assert np.array_equal(getattr(sa, f), getattr(sb, f)), (split, f)
    ta, tb = a.trajectories.subset(sa.index), b.trajectories.subset(sb.index)
    assert np.array_equal(ta.lengths, tb.lengths)
    h = int(ta.lengths.max())
    for f in ("features", "rewards", "actions"):
        assert np.array_equal(getattr(ta, f)[:, :h], getattr(tb, f)[:, :h]), (split, f)


def test_stratum_counts_rotate_the_remainders():
    assert split_counts(7, 3) == [3, 2, 2] and split_counts(5, 3, 1) == [1, 2, 2] and split_counts(4, 3, 2) == [1, 1, 2] and split_counts(5, 3, 2) == [2, 1, 2]
    c = stratum_counts(7, 5, 13, 3)
    assert c == {"val": [3, 2, 2], "test": [1, 2, 2], "train": [5, 4, 4]}
    totals = np.sum([c[k] for k in c], axis=0)
    assert totals.tolist() == [9, 8, 8]  # the first n_total % k strata hold one more
    # the held-out counts do not depend on the training size
    assert all(stratum_counts(60, 60, n, 6)["test"] == [10] * 6 for n in (40, 120, 324))


def test_sizes_share_one_test_set(pol, cli):
    """S and L of one seed (a noisy teacher, even with teacher-labelled held-out splits) share
    their val and test trajectories, pairs and labels exactly; their training sets differ."""
    for labels in ("oracle", "teacher"):
        args = ("--teacher", "stochastic", "--beta", "2", "--heldout-labels", labels)
        small, _ = gen(cli, pol, f"S-{labels}", *args, size="6")
        large, _ = gen(cli, pol, f"L-{labels}", *args, size="21")
        for split in ("val", "test"):
            same_split(small, large, split)
        assert len(small.splits["train"].index) == 6 and len(large.splits["train"].index) == 21
        assert small.heldout_labels == large.heldout_labels == labels


def test_heldout_labels_are_the_oracle_by_default(pol, cli):
    noisy = ("--teacher", "mistakes", "--mistake-eps", "0.4")
    ds, out = gen(cli, pol, "mist", *noisy, val="8", test="8")
    assert out["held-out labels"] == "oracle"
    assert load_artifact(pol / "mist").meta["heldout_labels"] == "oracle"
    for split in ("val", "test"):
        assert np.array_equal(ds.splits[split].label, ds.splits[split].oracle)
    assert ds.splits["train"].disagreement > 0  # the training labels are the teacher's
    ds_t, _ = gen(cli, pol, "mist-t", *noisy, "--heldout-labels", "teacher", val="8", test="8")
    assert load_artifact(pol / "mist-t").meta["heldout_labels"] == "teacher"
    for split in ("val", "test"):
        s = ds_t.splits[split]
        assert np.array_equal(s.oracle, ds.splits[split].oracle)  # same trajectories
        assert not np.array_equal(s.label, s.oracle)
    code, _, err = cli("prefs-generate", "--policy", pol / "pol", "--heldout-labels", "human", "--out", pol / "x")
    assert code == 2 and "--heldout-labels" in err and not (pol / "x").exists()


def test_every_split_is_balanced_across_noise_levels(pol, cli):
    ds, _ = gen(cli, pol, "bal", size="13", val="7", test="5")
    eps = ds.trajectories.epsilon
    counts = {split: [int(np.sum(eps[s.index] == e)) for e in (0.0, 0.5, 1.0)] for split, s in ds.splits.items()}
    assert counts == {"val": [3, 2, 2], "test": [1, 2, 2], "train": [5, 4, 4]}


def test_trajectory_source_shares_the_test_set_and_balances(cli, tmp_path):
    from synthetic_prefs import synthetic_trajectories

    from hrirobust.core.trajectories import save_trajectories

    save_trajectories(tmp_path / "t", synthetic_trajectories(60, 6, np.random.default_rng(0)))
    sets = {}
    for size in ("12", "30"):
        code, _, err = cli("prefs-generate", "--source", "trajectories", "--trajectories", tmp_path / "t",
                           "--size", size, "--val", "6", "--test", "12", "--teacher", "stochastic",
                           "--seed", "1", "--out", tmp_path / size)
        assert code == 0, err
        sets[size] = load_dataset(tmp_path / size)
    for split in ("val", "test"):
        same_split(sets["12"], sets["30"], split)
    eps = sets["30"].trajectories.epsilon
    for split, n in (("val", 1), ("test", 2), ("train", 5)):
        assert np.bincount(np.unique(eps, return_inverse=True)[1][sets["30"].splits[split].index]).tolist() == [n] * 6
    # a level with too few trajectories for balanced splits is a usage error (10 of 0.5: 16 needed)
    save_trajectories(tmp_path / "uneven", synthetic_trajectories(60, 6, np.random.default_rng(0),
                                                                  epsilons=(0.0, 0.0, 0.0, 0.0, 0.5, 1.0)))
    code, _, err = cli("prefs-generate", "--source", "trajectories", "--trajectories", tmp_path / "uneven",
                       "--size", "30", "--val", "6", "--test", "12", "--out", tmp_path / "big")
    assert code == 2 and "noise level 0.5" in err and not (tmp_path / "big").exists()


def test_heldout_from_copies_val_and_test(pol, cli, tmp_path):
    large, _ = gen(cli, pol, "L-src", "--teacher", "stochastic", size="21")
    # another seed: the training set is new, the held-out splits are L-src's
    code, _, err = cli("prefs-generate", "--policy", pol / "pol", "--size", "6", "--epsilons", EPS, "--seed", "9",
                       "--max-steps", "10", "--teacher", "stochastic", "--heldout-from", pol / "L-src",
                       "--out", tmp_path / "S")
    assert code == 0, err
    small = load_dataset(tmp_path / "S")
    for split in ("val", "test"):
        same_split(small, large, split)
    art = load_artifact(tmp_path / "S")
    assert art.meta["heldout_from"] == str(pol / "L-src") and str(pol / "L-src") in art.manifest["inputs"]
    # same seed as L-src: the copy is the set the seed would have generated
    code, _, err = cli("prefs-generate", "--policy", pol / "pol", "--size", "6", "--epsilons", EPS, "--seed", "4",
                       "--max-steps", "10", "--teacher", "stochastic", "--heldout-from", pol / "L-src",
                       "--out", tmp_path / "S4")
    direct, _ = gen(cli, pol, "S4-direct", "--teacher", "stochastic", size="6")
    assert code == 0, err
    for split in ("val", "test", "train"):
        same_split(load_dataset(tmp_path / "S4"), direct, split)
    # another env's or other features' held-out set: exit 2, nothing written
    other_env = dataclasses.replace(large, trajectories=dataclasses.replace(large.trajectories, env_id="hrirobust/LunarLander-v0"))
    save_dataset(tmp_path / "lunar", other_env)
    names = tuple(f"f{i}" for i in range(len(large.trajectories.feature_names)))
    renamed = dataclasses.replace(large, trajectories=dataclasses.replace(large.trajectories, feature_names=names))
    save_dataset(tmp_path / "renamed", renamed)
    for bad, word in (("lunar", "LunarLander"), ("renamed", "features")):
        code, _, err = cli("prefs-generate", "--policy", pol / "pol", "--size", "6", "--epsilons", EPS,
                           "--heldout-from", tmp_path / bad, "--out", tmp_path / f"out-{bad}")
        assert code == 2 and word in err and not (tmp_path / f"out-{bad}").exists(), err
