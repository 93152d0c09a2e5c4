"""A small synthetic trajectory set with Reacher's feature names, for the preference and reward tests.

Test scaffolding: only tests use it, and its data only looks like Reacher's, so it lives under
tests/ rather than in the library.

A point moves toward a target with noise that grows with epsilon; features are the fingertip-
target difference (causal), the action (causal) and a distractor correlated with progress.
True reward: -|diff| - |action|^2, as Reacher's. No physics: only the data shapes are real.
"""

from __future__ import annotations

import numpy as np

from hrirobust.core.trajectories import Trajectories

ENV_ID = "hrirobust/Reacher-v0"
FEATURE_NAMES = ("diff_x", "diff_y", "diff_z", "torque_1", "torque_2", "vel_1", "vel_2")
FEATURE_TAGS = ("causal",) * 5 + ("distractor",) * 2


def synthetic_trajectories(n: int, horizon: int, rng: np.random.Generator,
                           epsilons: tuple[float, ...] = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)) -> Trajectories:
    """n episodes of `horizon` steps, epsilon cycling through `epsilons`."""
    eps = np.asarray(epsilons)[np.arange(n) % len(epsilons)]  # (n,)
    pos = rng.uniform(-0.2, 0.2, (n, 2))
    target = rng.uniform(-0.2, 0.2, (n, 2))
    obs, acts, nxt, feats, rews = [], [], [], [], []
    for _ in range(horizon):
        o = np.concatenate([pos, target], axis=1)
        greedy = np.clip(5.0 * (target - pos), -1, 1)
        rand = rng.uniform(-1, 1, (n, 2))
        a = np.where(rng.random((n, 1)) < eps[:, None], rand, greedy)
        pos = pos + 0.02 * a
        diff = np.concatenate([pos - target, np.zeros((n, 1))], axis=1)
        vel = 0.02 * a + 0.01 * rng.normal(size=(n, 2))
        obs.append(o)
        acts.append(a)
        nxt.append(np.concatenate([pos, target], axis=1))
        feats.append(np.concatenate([diff, a, vel], axis=1))
        rews.append(-np.linalg.norm(diff, axis=1) - np.square(a).sum(1))
    st = lambda xs: np.stack(xs, axis=1).astype(np.float32)  # noqa: E731  (n, T, ...)
    return Trajectories(
        obs=st(obs), actions=st(acts), next_obs=st(nxt), features=st(feats),
        rewards=np.stack(rews, axis=1).astype(np.float32),
        lengths=np.full(n, horizon, dtype=np.int64), feature_names=FEATURE_NAMES,
        feature_tags=FEATURE_TAGS, env_id=ENV_ID, epsilon=eps.astype(np.float32),
        success=(np.linalg.norm(pos - target, axis=1) < 0.05),
    )
