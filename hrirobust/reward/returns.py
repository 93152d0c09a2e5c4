"""`reward-eval returns`: learned and true returns of data sources (does the reward prefer PREF?),
and, where the env's features hold joint angular velocities (Reacher's `vel_1`, `vel_2`), each
source's mean joint speed: thesis Fig. 3.2a's misidentified Reacher policy spins its arm."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from hrirobust.reward.data import load_data, source_name
from hrirobust.reward.model import LoadedReward

JOINT_VELOCITY_PREFIX = "vel_"
"""Features named so are joint angular velocities (rad/s): `hrirobust/Reacher-v0`'s vel_1, vel_2."""


def joint_speed(trajs) -> float | None:
    """Mean over the real steps of the mean |joint angular velocity| (rad/s), or None where the
    env has no such features."""
    cols = [i for i, n in enumerate(trajs.feature_names) if n.startswith(JOINT_VELOCITY_PREFIX)]
    if not cols:
        return None
    speed = np.abs(trajs.features[:, :, cols]).mean(axis=2)  # (n, T)
    mask = trajs.mask
    return float(speed[mask].mean()) if mask.any() else None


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
        speed = joint_speed(trajs)
        if speed is not None:
            out[f"{n}/joint_speed"] = speed
        out[f"{n}/episodes"] = len(trajs)
    if len(data) >= 2:
        a, b = source_name(data[0]), source_name(data[1])
        out[f"prefers {a} over {b}"] = bool(out[f"{a}/learned_return"] > out[f"{b}/learned_return"])
    return out
