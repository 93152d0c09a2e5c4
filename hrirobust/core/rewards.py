"""The one signature every reward function in hrirobust has.

A reward function scores a batch of transitions at once:
``reward_fn(obs, action, next_obs, features) -> (N,)`` with ``obs`` / ``next_obs`` of shape
``(N, obs_dim)``, ``action`` of shape ``(N, act_dim)`` (or ``(N,)`` for discrete actions) and
``features`` the env's named features of the transition, ``(N, n_features)`` (``(N, 0)`` when the
env has none). PPO's learned-reward hook, rollouts' learned returns and EPIC all take this.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

RewardFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""(obs, action, next_obs, features) -> rewards of shape (N,)."""
