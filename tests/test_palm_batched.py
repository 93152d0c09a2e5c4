"""The seeds of one PALM method trained together (`palm.train.train_palm_seeds`, `palm-train
--seeds`): each robot is the one `train_palm` trains alone at its seed, for the methods with a
stacked step (PALM, its ablations, RNN) and, one after another, for the others."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from helpers import make_population, one_line_error, tiny_cooptimize_args

from hrirobust.palm.train import PalmConfig, train_palm, train_palm_seeds
from hrirobust.rl.ppo import PPOConfig

POP = "env: hrirobust/AssistiveReacher-v0\npenalties: [3.0]\nreacher: {train: 3, test: 1}\n"
PPO = PPOConfig(total_steps=480, num_envs=4, n_steps=40, epochs=2, minibatch_size=40, hidden=(100, 100),
                checkpoint_every=0)
"""The thesis' actor-critic width (the default): a batched matmul and a plain one give the same
bits there; at some other widths (16) they differ in the last place, which compounds."""


@pytest.fixture(scope="module")
def population(tmp_path_factory):
    return make_population(tmp_path_factory.mktemp("palm-batched-pop"), POP, *tiny_cooptimize_args(80, 20))


def _cfg(population, method="palm", ablation="none", **kw) -> PalmConfig:
    return PalmConfig(population=str(population), method=method, ablation=ablation, ppo=PPO, **kw)


def _same(a, b, exact: bool) -> None:
    for (k, x), y in zip(a.named_parameters(), b.parameters()):
        if exact:
            assert torch.equal(x, y), k
        else:
            torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-6, msg=k)
    assert np.array_equal(a.obs_rms.mean, b.obs_rms.mean) and np.array_equal(a.obs_rms.var, b.obs_rms.var)


@pytest.mark.parametrize("method,ablation", [("palm", "none"), ("palm", "no-pred"), ("palm", "frozen"),
                                             ("rnn", "none"), ("mlp", "none")])
def test_each_seed_of_a_batch_is_the_robot_trained_alone(population, method, ablation):
    cfg = _cfg(population, method, ablation)
    together = train_palm_seeds(cfg, [0, 1, 2])
    for row, seed in zip(together, (0, 1, 2)):
        alone = train_palm(dataclasses.replace(cfg, seed=seed))
        _same(row["policy"], alone["policy"], exact=True)
        assert row["seed"] == seed
        assert row.get("batched_with", 1) == (1 if method == "mlp" else 3)  # mlp has no stacked step
    # the seeds differ from one another: each has its own draws
    a, b = (r["policy"] for r in together[:2])
    assert not torch.equal(next(a.parameters()), next(b.parameters()))


def test_one_seed_batched_is_train_palm_bit_for_bit_and_batches_split(population):
    cfg = _cfg(population)
    one = train_palm_seeds(cfg, [4])[0]["policy"]
    _same(one, train_palm(dataclasses.replace(cfg, seed=4))["policy"], exact=True)
    split = train_palm_seeds(cfg, [0, 1, 2], batch_members=2)
    whole = train_palm_seeds(cfg, [0, 1, 2])
    for r, w in zip(split, whole):
        _same(r["policy"], w["policy"], exact=True)
    assert [r["batched_with"] for r in split] == [2, 2, 2]


def test_palm_train_seeds_writes_one_model_per_seed(population, tmp_path, cli):
    from hrirobust.palm import load_model

    tiny = ["--steps", "320", "--num-envs", "4", "--set", "ppo.n_steps=40", "--set", "ppo.minibatch_size=80",
            "--set", "ppo.epochs=1", "--population", str(population)]
    out = tmp_path / "m" / "palm-s{seed}"
    code, stdout, err = cli("palm-train", *tiny, "--seeds", "3,5", "--out", out)
    assert code == 0, err
    assert "palm-s3" in stdout and "palm-s5" in stdout  # one row per seed
    for s in (3, 5):
        policy, _, meta = load_model(tmp_path / "m" / f"palm-s{s}")
        assert meta["seed"] == s
    alone = tmp_path / "alone"
    assert cli("palm-train", *tiny, "--seed", "5", "--out", alone)[0] == 0
    _same(load_model(alone)[0], load_model(tmp_path / "m" / "palm-s5")[0], exact=True)
    for args, says in ((["--seeds", "0,1", "--out", tmp_path / "x"], "{seed}"),
                       (["--seeds", "0,0", "--out", tmp_path / "y-{seed}"], "twice"),
                       (["--seeds", "0,a", "--out", tmp_path / "y-{seed}"], "integers"),
                       (["--out", tmp_path / "z-{seed}"], "--seeds"),
                       (["--seeds", "0,1", "--seed", "2", "--out", tmp_path / "w-{seed}"], "not both")):
        code, _, err = cli("palm-train", *tiny, *args)
        one_line_error(code, err, says)
    assert not list(tmp_path.glob("[xyzw]*"))  # nothing half-written
    # a seed's output that is a folder of someone else's files is refused before any training
    (tmp_path / "taken-s1").mkdir()
    (tmp_path / "taken-s1" / "f.txt").write_text("mine")
    code, _, err = cli("palm-train", *tiny, "--seeds", "0,1", "--out", tmp_path / "taken-s{seed}")
    one_line_error(code, err, "taken-s1")
    assert not (tmp_path / "taken-s0").exists()
    assert (tmp_path / "taken-s1" / "f.txt").read_text() == "mine"
