"""Trajectory sets: the data type that rollouts, preference datasets and diagnostics share.

Stored as an artifact of kind "trajectories" (arrays in `trajectories.npz`, names and tags in
the manifest's meta). Episodes are padded to the longest; `lengths` says how many steps are real.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable
from typing import Any

import numpy as np

from hrirobust.core.artifacts import load_artifact, write_artifact

KIND = "trajectories"
SCHEMA = 1


@dataclasses.dataclass(frozen=True)
class Trajectories:
    """A batch of episodes, padded along time."""

    obs: np.ndarray
    """(n, T, obs_dim) observation before each step."""
    actions: np.ndarray
    """(n, T, act_dim) actions (discrete actions as (n, T, 1) integers)."""
    next_obs: np.ndarray
    """(n, T, obs_dim) observation after each step."""
    features: np.ndarray
    """(n, T, n_features) the env's named per-step features."""
    rewards: np.ndarray
    """(n, T) true per-step rewards."""
    lengths: np.ndarray
    """(n,) number of real steps of each episode."""
    feature_names: tuple[str, ...]
    feature_tags: tuple[str, ...]
    env_id: str
    success: np.ndarray | None = None
    """(n,) bool success of each episode, when the env defines success."""
    epsilon: np.ndarray | None = None
    """(n,) noise level each episode was generated with, when known."""

    def __post_init__(self):
        n, t = self.rewards.shape
        for name in ("obs", "actions", "next_obs", "features"):
            a = getattr(self, name)
            if a.ndim != 3 or a.shape[:2] != (n, t):
                raise ValueError(f"{name} has shape {a.shape}, expected ({n}, {t}, ...)")
        if self.lengths.shape != (n,):
            raise ValueError(f"lengths has shape {self.lengths.shape}, expected ({n},)")
        if self.features.shape[2] != len(self.feature_names) or len(self.feature_names) != len(self.feature_tags):
            raise ValueError("features, feature_names and feature_tags disagree in size")

    def __len__(self) -> int:
        return self.rewards.shape[0]

    @property
    def mask(self) -> np.ndarray:
        """(n, T) True on real steps."""
        return np.arange(self.rewards.shape[1])[None, :] < self.lengths[:, None]

    @property
    def returns(self) -> np.ndarray:
        """(n,) true return of each episode."""
        return (self.rewards * self.mask).sum(axis=1)

    def subset(self, idx: Any) -> Trajectories:
        idx = np.asarray(idx)
        opt = {k: (None if getattr(self, k) is None else getattr(self, k)[idx]) for k in ("success", "epsilon")}
        return dataclasses.replace(
            self, obs=self.obs[idx], actions=self.actions[idx], next_obs=self.next_obs[idx],
            features=self.features[idx], rewards=self.rewards[idx], lengths=self.lengths[idx], **opt,
        )

    @staticmethod
    def concat(parts: Iterable[Trajectories]) -> Trajectories:
        parts = list(parts)
        t = max(p.rewards.shape[1] for p in parts)

        def pad(a: np.ndarray) -> np.ndarray:
            w = [(0, 0)] * a.ndim
            w[1] = (0, t - a.shape[1])
            return np.pad(a, w)

        first = parts[0]
        opt = {}
        for k in ("success", "epsilon"):
            vals = [getattr(p, k) for p in parts]
            opt[k] = None if any(v is None for v in vals) else np.concatenate(vals)
        return Trajectories(
            obs=np.concatenate([pad(p.obs) for p in parts]),
            actions=np.concatenate([pad(p.actions) for p in parts]),
            next_obs=np.concatenate([pad(p.next_obs) for p in parts]),
            features=np.concatenate([pad(p.features) for p in parts]),
            rewards=np.concatenate([pad(p.rewards) for p in parts]),
            lengths=np.concatenate([p.lengths for p in parts]),
            feature_names=first.feature_names, feature_tags=first.feature_tags, env_id=first.env_id,
            **opt,
        )

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: getattr(self, k) for k in ("obs", "actions", "next_obs", "features", "rewards", "lengths")}
        for k in ("success", "epsilon"):
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        return out

    def meta(self) -> dict[str, Any]:
        return {"env_id": self.env_id, "feature_names": list(self.feature_names),
                "feature_tags": list(self.feature_tags), "n": len(self),
                "horizon": int(self.rewards.shape[1])}

    @staticmethod
    def from_arrays(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Trajectories:
        return Trajectories(
            obs=arrays["obs"], actions=arrays["actions"], next_obs=arrays["next_obs"],
            features=arrays["features"], rewards=arrays["rewards"], lengths=arrays["lengths"],
            feature_names=tuple(meta["feature_names"]), feature_tags=tuple(meta["feature_tags"]),
            env_id=meta["env_id"], success=arrays.get("success"), epsilon=arrays.get("epsilon"),
        )


def save_trajectories(out: str | os.PathLike, trajs: Trajectories, config: Any = None,
                      inputs: Iterable[Any] = (), metrics: dict | None = None) -> None:
    """Write `trajs` as a "trajectories" artifact at `out`."""
    with write_artifact(out, KIND, SCHEMA, config=config, inputs=inputs) as w:
        w.save_npz(trajs.arrays(), "trajectories.npz")
        w.meta.update(trajs.meta())
        w.metrics.update(metrics or {})


def load_trajectories(path: str | os.PathLike, what: str = "--trajectories") -> Trajectories:
    art = load_artifact(path, KIND, SCHEMA, what=what)
    return Trajectories.from_arrays(art.load_npz("trajectories.npz"), art.meta)
