"""Tiny batched numpy tasks: the reference envs of the vector-env contract (not registered).

A public helper, not test scaffolding: the smallest complete examples of what `rl.vec` expects of
an env (one for one agent, one for two), for checking a PPO change in seconds or as the template
of a new env; the tests use them for the same reasons.

Both follow the vector-env contract of `hrirobust.rl.vec` (same-step autoreset, `final_obs`,
`features`, `success`, `reward_terms` in info).

* `PointGoalVec`: a point in the plane moves towards a random goal; reward -|pos - goal|.
* `TwoAgentVec`: a "human" point knows a random goal, a "robot" point does not; the robot is
  rewarded for staying near the human, the human for reaching the goal. Dict spaces keyed
  "robot" / "human"; `info["agent_rewards"]` has each agent's reward, the env reward is their sum.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class _Base(gym.vector.VectorEnv):
    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, horizon: int):
        self.num_envs, self.horizon = int(num_envs), int(horizon)
        self._t = np.zeros(self.num_envs, dtype=np.int64)
        self._rng = np.random.default_rng()

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._init(np.ones(self.num_envs, dtype=bool))
        return self._obs(), {}


class PointGoalVec(_Base):
    """Move a point to a goal in [-1, 1]^2; Box actions (velocity) or 5 discrete moves."""

    feature_names = ("diff_x", "diff_y", "action_x", "action_y")
    feature_tags = ("causal",) * 4
    MOVES = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], dtype=np.float64)

    def __init__(self, num_envs: int = 8, horizon: int = 20, discrete: bool = False):
        super().__init__(num_envs, horizon)
        self.discrete = discrete
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float64)
        self.single_action_space = (gym.spaces.Discrete(5) if discrete
                                    else gym.spaces.Box(-1.0, 1.0, (2,), np.float32))
        self.pos = np.zeros((self.num_envs, 2))
        self.goal = np.zeros((self.num_envs, 2))

    def _init(self, m):
        k = int(m.sum())
        self.pos[m] = self._rng.uniform(-1, 1, (k, 2))
        self.goal[m] = self._rng.uniform(-1, 1, (k, 2))
        self._t[m] = 0

    def _obs(self):
        return np.concatenate([self.pos, self.goal], axis=1)

    def step(self, actions):
        a = self.MOVES[np.asarray(actions, dtype=np.int64)] if self.discrete else \
            np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 2), -1, 1)
        self.pos = np.clip(self.pos + 0.15 * a, -1.5, 1.5)
        self._t += 1
        diff = self.pos - self.goal
        dist = np.linalg.norm(diff, axis=1)
        reward = -dist
        info = {"features": np.concatenate([diff, a], axis=1).astype(np.float32),
                "reward_terms": {"dist": reward}, "success": dist < 0.15}
        obs = self._obs()
        trunc = self._t >= self.horizon
        if trunc.any():
            info["final_obs"] = obs.copy()
            self._init(trunc)
            obs = self._obs()
        return obs, reward, np.zeros(self.num_envs, dtype=bool), trunc, info


class TwoAgentVec(_Base):
    """Robot follows the human, the human walks to a goal only it observes."""

    def __init__(self, num_envs: int = 8, horizon: int = 20):
        super().__init__(num_envs, horizon)
        box = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.single_observation_space = gym.spaces.Dict({
            "robot": gym.spaces.Box(-np.inf, np.inf, (4,), np.float64),
            "human": gym.spaces.Box(-np.inf, np.inf, (6,), np.float64)})
        self.single_action_space = gym.spaces.Dict({"robot": box, "human": box})
        self.robot = np.zeros((self.num_envs, 2))
        self.human = np.zeros((self.num_envs, 2))
        self.goal = np.zeros((self.num_envs, 2))

    def _init(self, m):
        k = int(m.sum())
        self.robot[m] = self._rng.uniform(-1, 1, (k, 2))
        self.human[m] = self._rng.uniform(-1, 1, (k, 2))
        self.goal[m] = self._rng.uniform(-1, 1, (k, 2))
        self._t[m] = 0

    def _obs(self):
        return {"robot": np.concatenate([self.robot, self.human], axis=1),
                "human": np.concatenate([self.human, self.robot, self.goal], axis=1)}

    def step(self, actions):
        ar = np.clip(np.asarray(actions["robot"], dtype=np.float64), -1, 1)
        ah = np.clip(np.asarray(actions["human"], dtype=np.float64), -1, 1)
        self.robot = np.clip(self.robot + 0.15 * ar, -1.5, 1.5)
        self.human = np.clip(self.human + 0.15 * ah, -1.5, 1.5)
        self._t += 1
        r_robot = -np.linalg.norm(self.robot - self.human, axis=1)
        r_human = -np.linalg.norm(self.human - self.goal, axis=1)
        info = {"agent_rewards": {"robot": r_robot, "human": r_human},
                "reward_terms": {"robot": r_robot, "human": r_human}}
        obs = self._obs()
        trunc = self._t >= self.horizon
        if trunc.any():
            info["final_obs"] = {k: v.copy() for k, v in obs.items()}
            self._init(trunc)
            obs = self._obs()
        return obs, r_robot + r_human, np.zeros(self.num_envs, dtype=bool), trunc, info
