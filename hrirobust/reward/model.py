"""The learned reward: an MLP on a feature view, saved as a "reward" artifact.

The net maps one step's selected features (standardised with the training set's mean and std)
to a scalar reward; a trajectory's return is the sum over its real steps. As in the thesis'
public code: LeakyReLU hidden layers (default 128, 64) and a last layer without bias (a constant
offset cancels in every preference, so it could only drift).

`load_reward_fn(path, env_id)` is the contract RL uses (`policy-train --reward DIR`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from hrirobust.core.artifacts import load_artifact, load_state
from hrirobust.core.errors import UsageError
from hrirobust.core.nets import mlp
from hrirobust.core.rewards import RewardFn

KIND = "reward"
SCHEMA = 1
WEIGHTS = "reward.safetensors"


class RewardNet(nn.Module):
    """Per-step reward r(x) of a feature view x, with fixed input standardisation."""

    def __init__(self, n_in: int, hidden: Sequence[int] = (128, 64), mean: torch.Tensor | None = None,
                 std: torch.Tensor | None = None):
        super().__init__()
        self.mlp = mlp(n_in, hidden, 1, act=nn.LeakyReLU, out_bias=False)
        self.register_buffer("mean", torch.zeros(n_in) if mean is None else mean.float().clone())
        self.register_buffer("std", torch.ones(n_in) if std is None else std.float().clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(..., n_in) -> (...) per-step rewards."""
        return self.mlp((x - self.mean) / self.std).squeeze(-1)

    def returns(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(n, T, n_in), (n, T) -> (n,) sum of rewards over real steps."""
        return (self(x) * mask).sum(dim=1)


def standardiser(x: np.ndarray, mask: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and std of the real steps of (n, T, F) features; constant columns get std 1."""
    rows = x[mask]  # (steps, F)
    mean = rows.mean(axis=0)
    std = rows.std(axis=0)
    std = np.where(std > 1e-8, std, 1.0)
    return torch.as_tensor(mean, dtype=torch.float32), torch.as_tensor(std, dtype=torch.float32)


class LoadedReward:
    """A reward artifact opened for use: the net, its feature columns and names."""

    def __init__(self, path: str | os.PathLike, what: str = "--reward"):
        art = load_artifact(path, KIND, SCHEMA, what=what)
        self.path = art.path
        self.artifact = art
        self.env_id: str = art.need("meta.env_id", str)
        self.feature_names: list[str] = list(art.need("meta.feature_names", list))
        with art.reading("meta.columns"):
            self.columns = np.asarray(art.need("meta.columns", list), dtype=np.int64)
            if not all(isinstance(n, str) for n in self.feature_names):
                raise ValueError("feature names must be strings")
            self.view_names: list[str] = [self.feature_names[c] for c in self.columns]
        with art.reading("meta.hidden"):
            hidden = tuple(int(h) for h in art.need("meta.hidden", list))
            self.net = RewardNet(len(self.columns), hidden)
        load_state(self.net, art.load_tensors(WEIGHTS), art.path / WEIGHTS)
        self.net.eval()

    def check_env(self, env_id: str, what: str = "--reward") -> None:
        if env_id != self.env_id:
            raise UsageError(
                f"{what} {self.path} was learned on {self.env_id!r}, not {env_id!r}; "
                f"fit a reward on preferences from {env_id}"
            )

    def check_features(self, names: Sequence[str], what: str = "--reward") -> None:
        if list(names) != self.feature_names:
            raise UsageError(
                f"{what} {self.path} was trained on features {self.feature_names}, but the data has "
                f"{list(names)}; use data from the same env version"
            )

    def per_step(self, features: np.ndarray) -> np.ndarray:
        """(..., n_features) full feature rows -> (...) learned rewards."""
        with torch.no_grad():
            x = torch.as_tensor(np.asarray(features, dtype=np.float32)[..., self.columns])
            return self.net(x).numpy()

    def returns(self, trajs: Any) -> np.ndarray:
        """(n,) learned returns of a Trajectories set."""
        self.check_features(trajs.feature_names)
        r = self.per_step(trajs.features)
        return (r * trajs.mask).sum(axis=1)

    def reward_fn(self) -> RewardFn:
        """The learned reward as a RewardFn; it reads only `features`, the (N, n_features) full
        feature rows (info["features"]), through the view it was trained on."""
        n_features = len(self.feature_names)

        def fn(obs: Any, action: Any, next_obs: Any, features: np.ndarray) -> np.ndarray:
            f = np.asarray(features, dtype=np.float32)
            if f.ndim == 1:
                f = f[None]
            if f.shape[-1] != n_features:
                raise UsageError(
                    f"--reward {self.path}: expects {n_features} features ({', '.join(self.feature_names)}), "
                    f"got {f.shape[-1]}"
                )
            return self.per_step(f).reshape(-1)

        return fn


def load_reward_fn(path: str | os.PathLike, env_id: str) -> RewardFn:
    """The learned reward of the artifact at `path` as a RewardFn for env `env_id`; a reward
    learned on another env is a UsageError."""
    rew = LoadedReward(path)
    rew.check_env(env_id)
    return rew.reward_fn()


def save_reward(out: str | os.PathLike, net: RewardNet, columns: np.ndarray, hidden: Sequence[int],
                trajs: Any, config: Any = None, inputs: Sequence[Any] = (), metrics: dict | None = None,
                history: list[dict] | None = None, meta: dict | None = None) -> None:
    """Write a "reward" artifact: weights, the feature view and the env it was learned on."""
    from hrirobust.core.artifacts import write_artifact

    with write_artifact(out, KIND, SCHEMA, config=config, inputs=inputs) as w:
        w.save_tensors(net.state_dict(), WEIGHTS)
        if history:
            w.save_csv(history, "history.csv")
        w.meta.update({
            "env_id": trajs.env_id, "feature_names": list(trajs.feature_names),
            "feature_tags": list(trajs.feature_tags), "columns": [int(c) for c in columns],
            "view": [trajs.feature_names[c] for c in columns], "hidden": [int(h) for h in hidden],
        })
        w.meta.update(meta or {})
        w.metrics.update(metrics or {})
