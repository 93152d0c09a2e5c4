"""Bradley–Terry fitting: unique-trajectory batching equals the per-pair loss; the fit learns."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from synthetic_prefs import synthetic_trajectories

from hrirobust.core.errors import UsageError
from hrirobust.envs.features import feature_columns
from hrirobust.prefs.dataset import build_dataset
from hrirobust.prefs.teachers import Teacher
from hrirobust.reward.fit import (
    FitConfig,
    bt_loss_per_pair,
    bt_loss_unique,
    fit_bradley_terry,
    make_net,
    prepare,
)
from hrirobust.reward.model import load_reward_fn, save_reward


@pytest.fixture(scope="module")
def ds():
    rng = np.random.default_rng(1)
    return build_dataset(synthetic_trajectories(48, 10, rng), n_val=8, n_test=10, teacher=Teacher(), rng=rng)


def test_unique_batching_equals_per_pair_loss_and_gradient(ds):
    cols = np.arange(ds.trajectories.features.shape[2])
    cfg = FitConfig(hidden=(16, 8))
    net = make_net(cfg, ds, cols)
    x, mask = prepare(ds, cols)
    tr = ds.splits["train"]
    sel = np.random.default_rng(0).choice(len(tr), 64, replace=False)
    pairs = torch.as_tensor(tr.pairs[sel], dtype=torch.long)
    label = torch.as_tensor(tr.label[sel])
    label[:5] = 0.5  # soft labels too
    loss, logits = bt_loss_unique(net, x, mask, pairs, label)
    assert logits.shape == (64, 2)
    grads = torch.autograd.grad(loss, list(net.parameters()))
    per = [bt_loss_per_pair(net, x, mask, int(i), int(j), float(lab)) for (i, j), lab in zip(pairs, label)]
    ref = torch.stack(per).mean()
    ref_grads = torch.autograd.grad(ref, list(net.parameters()))
    torch.testing.assert_close(loss, ref, rtol=1e-5, atol=1e-6)
    for g, r in zip(grads, ref_grads):
        torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-6)


def test_accumulate_schedule_follows_the_batched_path(ds):
    cols = np.arange(ds.trajectories.features.shape[2])
    cfg = FitConfig(hidden=(16, 8), batch_pairs=128, lr=1e-2)
    fast = fit_bradley_terry(ds, cols, cfg, epochs=2)
    slow = fit_bradley_terry(ds, cols, dataclasses.replace(cfg, schedule="accumulate"), epochs=2)
    for (k, a), b in zip(fast.net.state_dict().items(), slow.net.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-4, msg=k)


def test_fit_learns_and_stops_early(ds, tmp_path):
    cfg = FitConfig(hidden=(32, 16), batch_pairs=64, max_epochs=60, patience=5)
    res = fit_bradley_terry(ds, feature_columns(ds.trajectories.feature_names, ds.trajectories.feature_tags, "causal"), cfg)
    assert res.metrics["test/accuracy"] > 0.85
    assert res.metrics["train/accuracy"] > 0.85
    assert res.best_epoch <= res.epochs
    # the artifact round-trips into the RL contract
    save_reward(tmp_path / "r", res.net, res.columns, cfg.hidden, ds.trajectories, config=cfg, metrics=res.metrics)
    fn = load_reward_fn(tmp_path / "r", ds.env_id)
    t = ds.trajectories
    r = fn(t.obs[:, 0], t.actions[:, 0], t.next_obs[:, 0], t.features[:, 0])
    assert r.shape == (len(t),)
    with torch.no_grad():
        expect = res.net(torch.as_tensor(t.features[:, 0][:, res.columns])).numpy()
    np.testing.assert_allclose(r, expect, rtol=1e-5)
    with pytest.raises(UsageError, match="learned on"):
        load_reward_fn(tmp_path / "r", "hrirobust/LunarLander-v0")
    with pytest.raises(UsageError, match="expects 7 features"):
        fn(None, None, None, np.zeros((3, 5)))


def test_bad_config():
    with pytest.raises(UsageError, match="--lr"):
        FitConfig(lr=0)
    with pytest.raises(UsageError, match="no feature named 'nope'"):
        feature_columns(("a", "b"), ("causal", "causal"), "a,nope")


def test_a_view_less_named_features_is_partial_observability():
    """"full-without:A,B" (thesis §3.5's partial observability): the view less those features, in
    order; a name that is not there, not in the base view, or leaving nothing, is one line."""
    names, tags = ("a", "b", "c", "d"), ("causal", "distractor", "causal", "causal")
    assert feature_columns(names, tags, "full-without:b,d").tolist() == [0, 2]
    assert feature_columns(names, tags, "causal-without: c").tolist() == [0, 3]
    for view, msg in (("full-without:nope", "no feature named 'nope'"), ("causal-without:b", "not in the causal"),
                      ("full-without:", "name the features"), ("full-without:a,b,c,d", "leaves no feature"),
                      ("some-without:a", "must be one of full, causal")):
        with pytest.raises(UsageError, match=msg) as e:
            feature_columns(names, tags, view)
        assert "\n" not in str(e.value)
