"""`reward-eval accuracy`: Bradley–Terry loss and accuracy of a learned reward on a preference set."""

from __future__ import annotations

import os

import torch

from hrirobust.prefs.dataset import SPLITS, load_dataset
from hrirobust.reward.bt import evaluate_pairs
from hrirobust.reward.model import LoadedReward


def preference_accuracy(reward: str | os.PathLike, prefs: str | os.PathLike, split: str = "test") -> dict:
    """`{split}/loss`, `{split}/accuracy` and `{split}/oracle_accuracy` on one split or "all"."""
    rew = LoadedReward(reward)
    ds = load_dataset(prefs, env_id=rew.env_id)
    rew.check_features(ds.trajectories.feature_names, "--prefs")
    x = torch.as_tensor(ds.trajectories.features[..., rew.columns], dtype=torch.float32)
    mask = torch.as_tensor(ds.trajectories.mask, dtype=torch.float32)
    out: dict = {}
    for n in SPLITS if split == "all" else (split,):
        for k, v in evaluate_pairs(rew.net, x, mask, ds.splits[n]).items():
            out[f"{n}/{k}"] = v
    return out
