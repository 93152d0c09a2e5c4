"""reward-iterate (thesis §3.6): rounds grow the training pairs, warm-start reward and policy."""

from __future__ import annotations

import json

import numpy as np
from synthetic_prefs import synthetic_trajectories

from hrirobust.core.artifacts import load_artifact
from hrirobust.prefs.dataset import build_dataset
from hrirobust.prefs.teachers import Teacher
from hrirobust.reward.iterate import extend, new_pairs


def test_new_pairs_and_extend():
    idx = np.array([0, 2, 5], np.int32)
    pairs = new_pairs(idx, np.array([7, 8], np.int32))
    assert len(pairs) == 3 * 2 + 1 and {tuple(p) for p in pairs} >= {(0, 7), (5, 8), (7, 8)}
    rng = np.random.default_rng(0)
    ds = build_dataset(synthetic_trajectories(20, 10, rng), n_val=4, n_test=4, teacher=Teacher(), rng=rng)
    new = synthetic_trajectories(3, 10, rng)
    grown = extend(ds, new, new_pairs, rng)
    tr0, tr = ds.splits["train"], grown.splits["train"]
    assert len(grown.trajectories) == 23 and len(tr.index) == len(tr0.index) + 3
    assert len(tr) == len(tr0) + len(tr0.index) * 3 + 3
    assert grown.splits["test"] is ds.splits["test"]
    r = grown.trajectories.returns
    p = tr.pairs[len(tr0):]
    np.testing.assert_array_equal(tr.label[len(tr0):], (r[p[:, 1]] > r[p[:, 0]]).astype(np.float32))


def test_cli_two_rounds(tmp_path, cli):
    from tests.test_prefs_cli import save_random_policy

    save_random_policy(tmp_path / "pol")
    assert cli("prefs-generate", "--policy", tmp_path / "pol", "--size", "8", "--val", "4", "--test", "4",
               "--epsilons", "0,1", "--seed", "1", "--out", tmp_path / "prefs")[0] == 0
    assert cli("reward-fit", "--prefs", tmp_path / "prefs", "--hidden", "8,4", "--max-epochs", "2",
               "--out", tmp_path / "r")[0] == 0
    code, out, err = cli("reward-iterate", "--prefs", tmp_path / "prefs", "--reward", tmp_path / "r",
                         "--policy", tmp_path / "pol", "--rounds", "2", "--new", "3", "--reward-epochs", "2",
                         "--policy-iterations", "1", "--out", tmp_path / "it", "--format", "json")
    assert code == 0, err
    assert "round 2" in json.loads(out)
    art = load_artifact(tmp_path / "it" / "summary", "reward-iterate")
    assert {"rounds.csv", "rounds.png"} <= set(art.manifest["files"])
    assert art.metrics["final/train_pairs"] > art.metrics["start/train_pairs"]
    assert art.metrics["rounds_done"] == 2 and art.meta["final_policy"].endswith("round-2/policy")
    assert len((tmp_path / "it" / "summary" / "rounds.csv").read_text().strip().splitlines()) == 1 + 3
    assert load_artifact(tmp_path / "it" / "round-2" / "reward", "reward").meta["warm_start"] is True
    assert load_artifact(tmp_path / "it" / "round-2" / "policy", "policy")
    code, _, err = cli("reward-iterate", "--prefs", tmp_path / "prefs", "--reward", tmp_path / "r",
                       "--policy", tmp_path / "pol", "--out", tmp_path / "it")
    assert code == 2 and "other settings" in err  # a run of other flags is never resumed or replaced

    # the loop reports every round as it ends (the CLI rewrites its summary there), round 0 first
    from hrirobust.prefs.dataset import load_dataset
    from hrirobust.reward.fit import FitConfig
    from hrirobust.reward.iterate import IterateConfig, iterate

    seen = []
    cfg = IterateConfig(rounds=2, new=3, reward_epochs=1, policy_iterations=1, eval_episodes=2)
    iterate(load_dataset(tmp_path / "prefs"), tmp_path / "r", tmp_path / "pol", FitConfig(hidden=(8, 4)), cfg,
            tmp_path / "lib", on_round=lambda recs: seen.append([r["round"] for r in recs]))
    assert seen == [[0], [0, 1], [0, 1, 2]]


def test_disagreement_picks_the_requested_number_of_new_pairs():
    from hrirobust.reward.fit import FitConfig
    from hrirobust.reward.iterate import IterateConfig, disagreement_pairs

    rng = np.random.default_rng(0)
    ds = build_dataset(synthetic_trajectories(16, 8, rng), n_val=4, n_test=4, teacher=Teacher(), rng=rng)
    grown = extend(ds, synthetic_trajectories(4, 8, rng), lambda a, b: np.zeros((0, 2), np.int32), rng)
    cand = new_pairs(ds.splits["train"].index, np.arange(16, 20, dtype=np.int32))
    cfg = IterateConfig(acquisition="disagreement", queries=5, ensemble=2, reward_epochs=1)
    chosen = disagreement_pairs(grown, np.arange(7), FitConfig(hidden=(8,)), cfg, cand, 1)
    assert chosen.shape == (5, 2) and {tuple(p) for p in chosen} <= {tuple(p) for p in cand}
    few = IterateConfig(acquisition="disagreement", queries=500)
    assert len(disagreement_pairs(grown, np.arange(7), FitConfig(hidden=(8,)), few, cand, 1)) == len(cand)
