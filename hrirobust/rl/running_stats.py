"""The running statistics of a PPO run: one running mean/variance, used for observation
normalisation (`Policy.obs_rms`) and return scaling (`ReturnScaler`) alike, and the episode
statistics logged per iteration (`EpisodeStats`).

`RunningMeanStd` is the parallel-variance update of Chan et al. (1979), as SB3's: a batch's mean
and variance are merged into the running ones, weighted by counts, in float64.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np


class RunningMeanStd:
    """Running mean and (population) variance over the leading axis of the batches given to `update`.

    The arrays are updated in place, so a `RunningMeanStd` built on views of other storage (the
    policy's float64 buffers, `Policy.obs_rms`) writes its statistics through to it.

    Args:
        shape: shape of one sample (() for scalars).
        mean, var, count: initial statistics (default zeros, ones and a count of 1e-4, as SB3);
            float64 arrays are used as they are, not copied.
    """

    def __init__(self, shape: tuple[int, ...] = (), mean: np.ndarray | None = None,
                 var: np.ndarray | None = None, count: np.ndarray | float = 1e-4):
        self.mean = _f64(np.zeros(shape) if mean is None else mean)
        self.var = _f64(np.ones(shape) if var is None else var)
        self.count = _f64(count)

    def update(self, x: np.ndarray) -> None:
        """Merge a batch `x` of shape (n, *shape) into the statistics."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, *self.mean.shape)
        n, count = x.shape[0], float(self.count)
        tot = count + n
        delta = x.mean(0) - self.mean
        self.var[...] = (self.var * count + x.var(0) * n + delta * delta * count * n / tot) / tot
        self.mean[...] = self.mean + delta * n / tot
        self.count[...] = tot

    def normalize(self, x: np.ndarray, clip: float) -> np.ndarray:
        """(x - mean) / std, clipped to [-clip, clip], in float64."""
        return np.clip((np.asarray(x, dtype=np.float64) - self.mean) / np.sqrt(self.var + 1e-8), -clip, clip)

    def state_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "var": self.var.tolist(), "count": float(self.count)}

    def load_state_dict(self, s: Mapping) -> None:
        self.mean[...], self.var[...], self.count[...] = s["mean"], s["var"], s["count"]


class ReturnScaler:
    """Divides rewards by the running std of the discounted return (SB3 VecNormalize style)."""

    def __init__(self, n_envs: int, gamma: float):
        self.gamma, self.ret, self.rms = gamma, np.zeros(n_envs), RunningMeanStd()

    def __call__(self, r: np.ndarray, done: np.ndarray) -> np.ndarray:
        self.ret = self.ret * self.gamma + r
        self.rms.update(self.ret)
        self.ret[done] = 0.0
        return np.clip(r / np.sqrt(self.rms.var + 1e-8), -10.0, 10.0)

    def state_dict(self) -> dict:
        return {"ret": self.ret.tolist(), **self.rms.state_dict()}

    def load_state_dict(self, s: Mapping) -> None:
        self.ret = np.array(s["ret"], dtype=np.float64)
        self.rms.load_state_dict(s)


class EpisodeStats:
    """Return, learned return, length and success of the last `window` episodes of N envs."""

    def __init__(self, n_envs: int, window: int = 100):
        self.recent = {k: deque(maxlen=window) for k in ("return", "learned", "length", "success")}
        self.ret, self.learned, self.length = np.zeros(n_envs), np.zeros(n_envs), np.zeros(n_envs, dtype=np.int64)

    def step(self, reward: np.ndarray, learned: np.ndarray, done: np.ndarray, success: np.ndarray | None) -> None:
        """Add one vector step's true and learned rewards; `done` envs' episodes end here."""
        self.ret += reward
        self.learned += learned
        self.length += 1
        for i in np.flatnonzero(done):
            self.recent["return"].append(self.ret[i])
            self.recent["learned"].append(self.learned[i])
            self.recent["length"].append(self.length[i])
            if success is not None:
                self.recent["success"].append(float(success[i]))
        self.ret[done], self.learned[done], self.length[done] = 0.0, 0.0, 0

    def means(self, learned: bool = False) -> dict[str, float]:
        """rollout/... means over the window (empty before the first episode ends); `learned` adds
        rollout/ep_learned_return."""
        if not self.recent["return"]:
            return {}
        out = {"rollout/ep_return": float(np.mean(self.recent["return"])),
               "rollout/ep_length": float(np.mean(self.recent["length"]))}
        if learned:
            out["rollout/ep_learned_return"] = float(np.mean(self.recent["learned"]))
        if self.recent["success"]:
            out["rollout/success"] = float(np.mean(self.recent["success"]))
        return out


def _f64(a) -> np.ndarray:
    a = np.asarray(a)
    return a if a.dtype == np.float64 and a.flags.writeable else np.array(a, dtype=np.float64)


class ObservationStats:
    """The running observation statistics of a policy (`Policy`, `SACPolicy`), a mixin over its
    float64 buffers `obs_mean`, `obs_var`, `obs_count` and its `obs_dim`, `normalize_obs`,
    `obs_clip`."""

    @property
    def obs_rms(self) -> RunningMeanStd:
        """The running observation statistics, on the policy's buffers (updates write through)."""
        return RunningMeanStd(mean=self.obs_mean.numpy(), var=self.obs_var.numpy(), count=self.obs_count.numpy())

    def update_obs_stats(self, obs: np.ndarray) -> None:
        """Merge a batch of raw observations (batch, obs_dim) into the running statistics."""
        self.obs_rms.update(obs)

    def norm_obs(self, obs):
        """Raw observations (batch, obs_dim) -> (normalised, where `normalize_obs`) float32 tensor."""
        import torch

        x = (obs.detach().cpu().numpy() if torch.is_tensor(obs) else np.asarray(obs)).reshape(-1, self.obs_dim)
        if self.normalize_obs:
            x = self.obs_rms.normalize(x, self.obs_clip)
        return torch.from_numpy(x.astype(np.float32, copy=False))
