"""PPO's experience collection: a vector env stepped with the current policies into on-policy buffers.

`Collector.collect` fills, per agent, (n_steps, num_envs) buffers of normalised observations,
actions, log-probabilities, values and rewards (the chosen reward, scaled by the running std of
the discounted return, with time-limit truncations bootstrapped by the value of the final
observation), and keeps the env's state, the reward scalers and the episode statistics from one
rollout to the next. (`hrirobust.rl.rollout` rolls a fixed policy out into `Trajectories`.)

Late observation entries: a single-agent env whose observation carries a value known only after
the step (PALM's L_pred target where the human's action is the change of their pose,
`hrirobust.palm.envs`) gives it in that step's `info["late_obs"] = (start, stop, values)`, and the
collector writes it into the kept raw observation of the step (`raw_obs`; policies never read
those entries, auxiliary losses do).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from hrirobust.core.rewards import RewardFn
from hrirobust.rl.policies import Policy
from hrirobust.rl.running_stats import EpisodeStats, ReturnScaler
from hrirobust.rl.vec import real_next_obs


class Collector:
    """Collects `cfg.n_steps` steps of every env of `env` at a time (see the module docstring).

    Args:
        env: a same-step-autoreset vector env (`hrirobust.rl.vec`).
        pols: {agent: policy}, in the env's agent order (`hrirobust.rl.vec.agent_spaces`).
        cfg: a `PPOConfig` (n_steps, gamma, norm_reward, reward_mode).
        reward_fns: {agent: reward function, or None for the env's reward}.
        learn_obs_stats: agents whose observation statistics are updated (the trained ones).
        keep_raw_obs: agents whose raw observations are kept too, as "raw_obs" (auxiliary losses).
    """

    def __init__(self, env, pols: Mapping[str, Policy], cfg, reward_fns: Mapping[str, RewardFn | None],
                 learn_obs_stats=(), keep_raw_obs=()):
        T, N = cfg.n_steps, env.num_envs
        self.env, self.pols, self.cfg, self.reward_fns = env, pols, cfg, reward_fns
        self.names = list(pols)
        self.multi = self.names != ["agent"]
        self.learn_obs_stats = [n for n in learn_obs_stats if pols[n].normalize_obs]
        self.scalers = {n: ReturnScaler(N, cfg.gamma) for n in self.names}
        self.bufs = {n: {"obs": torch.zeros((T, N, p.obs_dim)),
                         "actions": torch.zeros((T, N) + (() if p.discrete else (p.act_dim,))),
                         "logp": torch.zeros((T, N)), "values": torch.zeros((T, N)), "rewards": torch.zeros((T, N)),
                         **({"raw_obs": torch.zeros((T, N, p.obs_dim))} if n in keep_raw_obs else {})}
                     for n, p in pols.items()}
        self.dones = torch.zeros((T, N))
        self.episodes = EpisodeStats(N)
        self.obs: dict[str, np.ndarray] = {}

    def _split(self, x) -> dict:
        return {n: x[n] for n in self.names} if self.multi else {"agent": x}

    def reset(self, seed: int) -> None:
        self.obs = self._split(self.env.reset(seed=seed)[0])

    def collect(self, gen: torch.Generator) -> dict[str, dict[str, torch.Tensor]]:
        """One rollout: {agent: {obs, actions, logp, values, rewards[, raw_obs]}}, each (T, N, ...);
        `self.dones` (T, N) marks the steps that ended an episode, `self.obs` is the next observation."""
        for t in range(self.cfg.n_steps):
            self.step(t, {n: self._act(n, t, gen) for n in self.names})
        return self.bufs

    def step(self, t: int, env_act: dict[str, np.ndarray]) -> None:
        """Step the env with every agent's actions `env_act` (`record`'s), as step `t` of the
        rollout: rewards (scaled, time limits bootstrapped), dones and the next observation."""
        cfg = self.cfg
        nxt, rew, term, trunc, info = self.env.step(env_act if self.multi else env_act["agent"])
        late = None if self.multi else info.get("late_obs")
        if late is not None and "raw_obs" in self.bufs["agent"]:
            self.bufs["agent"]["raw_obs"][t, :, late[0]:late[1]] = torch.as_tensor(late[2], dtype=torch.float32)
        done = np.logical_or(term, trunc)
        real = self._split(real_next_obs(nxt, done, info))
        rewards = {n: self._reward(n, env_act[n], real[n], rew, info) for n in self.names}
        self.episodes.step(np.asarray(rew, dtype=np.float64), rewards[self.names[0]], done, info.get("success"))
        cut = np.asarray(trunc) & ~np.asarray(term)
        for n, r in rewards.items():
            if cfg.norm_reward:
                r = self.scalers[n](r, done)
            if cut.any():  # a time limit is not a terminal state: bootstrap with the final obs' value
                with torch.no_grad():
                    r = r.copy()
                    r[cut] += cfg.gamma * self.pols[n].value(self.pols[n].norm_obs(real[n][cut])).numpy()
            self.bufs[n]["rewards"][t] = torch.as_tensor(r, dtype=torch.float32)
        self.dones[t] = torch.as_tensor(done, dtype=torch.float32)
        self.obs = self._split(nxt)

    def _reward(self, n: str, action: np.ndarray, next_obs: np.ndarray, env_reward, info: dict) -> np.ndarray:
        """Agent `n`'s reward of the step just taken: its reward_fn's, its own or the shared env reward."""
        N = self.env.num_envs
        if self.reward_fns[n] is not None:
            feats = info.get("features", np.zeros((N, 0), np.float32))
            r = np.asarray(self.reward_fns[n](self.obs[n], action, next_obs, feats), dtype=np.float64).reshape(-1)
            if r.shape != (N,):
                raise ValueError(f"reward_fn returned shape {r.shape}, expected ({N},)")
            return r
        if self.cfg.reward_mode == "per_agent" and self.multi:
            return np.asarray(info["agent_rewards"][n], dtype=np.float64)
        return np.asarray(env_reward, dtype=np.float64)

    @torch.no_grad()
    def _act(self, n: str, t: int, gen: torch.Generator) -> np.ndarray:
        x = self.observe(n, t)
        return self.record(n, t, *self.pols[n].sample(x, gen))

    def observe(self, n: str, t: int) -> torch.Tensor:
        """Agent `n`'s normalised current observation (N, obs_dim), stored as step `t`'s (its
        statistics updated first where they are learned)."""
        p, buf, obs = self.pols[n], self.bufs[n], self.obs[n]
        if n in self.learn_obs_stats:
            p.update_obs_stats(obs)
        x = p.norm_obs(obs)
        buf["obs"][t] = x
        if "raw_obs" in buf:
            buf["raw_obs"][t] = torch.as_tensor(obs, dtype=torch.float32)
        return x

    def record(self, n: str, t: int, a: torch.Tensor, logp: torch.Tensor, v: torch.Tensor) -> np.ndarray:
        """Store agent `n`'s sampled actions, their log-probabilities and values as step `t`'s;
        returns the actions as the env takes them."""
        buf = self.bufs[n]
        buf["actions"][t], buf["logp"][t], buf["values"][t] = a, logp, v
        return self.pols[n].to_env(a)

    def episode_stats(self) -> dict[str, float]:
        return self.episodes.means(learned=any(f is not None for f in self.reward_fns.values()))
