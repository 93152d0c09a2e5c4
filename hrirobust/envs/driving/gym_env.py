"""`hrirobust/Driving-v0`: one driving environment as a gymnasium env over the functional core.

Observation: the state (12,) (ego x, y, heading, v; both cars' and cones' positions).
Action: (steer, accel) within the control bounds. Reward: w . phi with the weights given at
construction (default w*), reported as named terms `reward_<feature>` in `info` and in
`info["reward_terms"]`, alongside `info["features"]` and `info["violations"]`. Each reset draws
an environment from M_devel with the env's `np_random`, unless `options={"env": [8 numbers]}`
fixes one.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from hrirobust.core.errors import UsageError
from hrirobust.envs.driving import core
from hrirobust.envs.driving.distributions import DISTRIBUTIONS


class DrivingEnv(gym.Env):
    metadata = {"render_modes": []}
    feature_names = core.FEATURES
    feature_tags = ("causal",) * len(core.FEATURES)
    reward_terms = tuple(f"reward_{n}" for n in core.FEATURES)

    def __init__(self, weights: dict[str, float] | None = None, distribution: str = "devel"):
        w = dict(core.TRUE_WEIGHTS if weights is None else weights)
        unknown = [k for k in w if k not in core.FEATURES]
        if unknown:
            raise UsageError(f"weights: unknown features {unknown}; known: {', '.join(core.FEATURES)}")
        if distribution not in DISTRIBUTIONS:
            raise UsageError(f"distribution {distribution!r} must be one of {', '.join(DISTRIBUTIONS)}")
        self.weights = np.array([w.get(n, 0.0) for n in core.FEATURES], dtype=np.float32)
        self.distribution = DISTRIBUTIONS[distribution]
        self.action_space = gym.spaces.Box(np.array(core.U_LOW, np.float32),
                                           np.array(core.U_HIGH, np.float32), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (core.STATE_DIM,), np.float32)
        self._state: torch.Tensor | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and "env" in options:
            env = torch.as_tensor(np.asarray(options["env"], np.float32)).reshape(1, core.ENV_DIM)
        else:
            env = self.distribution.sample(1, self.np_random)
        self._state = core.initial(env)
        return self._state[0].numpy().copy(), {"env": env[0].numpy().copy()}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        u = core.clamp_controls(torch.as_tensor(np.asarray(action, np.float32)).reshape(1, 2))
        self._state = core.step(self._state, u)
        phi = core.features(self._state, u)[0].numpy()
        terms = {f"reward_{n}": float(w * f) for n, w, f in zip(core.FEATURES, self.weights, phi)}
        vio = core.violations(self._state, u)[0].numpy()
        info = {"features": phi.astype(np.float32), "violations": vio, **terms, "reward_terms": terms}
        return self._state[0].numpy().copy(), float(sum(terms.values())), False, False, info

