"""`reward-eval returns`: learned and true returns of data sources (does the reward prefer PREF?)."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from hrirobust.reward.data import load_data, source_name
from hrirobust.reward.model import LoadedReward


def compare_returns(reward: str | os.PathLike, data: Sequence[str | os.PathLike], rng: np.random.Generator,
                    episodes: int = 50) -> dict:
    """Learned and true return (and success) of each data source, and, with two or more,
    whether the learned reward prefers the first over the second."""
    rew = LoadedReward(reward)
    out: dict = {}
    for d in data:
        trajs = load_data(d, episodes, rng)
        rew.check_env(trajs.env_id, "--reward")
        n = source_name(d)
        out[f"{n}/learned_return"] = float(rew.returns(trajs).mean())
        out[f"{n}/true_return"] = float(trajs.returns.mean())
        if trajs.success is not None:
            out[f"{n}/success"] = float(trajs.success.mean())
        out[f"{n}/episodes"] = len(trajs)
    if len(data) >= 2:
        a, b = source_name(data[0]), source_name(data[1])
        out[f"prefers {a} over {b}"] = bool(out[f"{a}/learned_return"] > out[f"{b}/learned_return"])
    return out
