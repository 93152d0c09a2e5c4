"""Rollouts of a robot and a human policy together in a two-agent task, into `PairTrajectories`.

The two-agent envs (`hrirobust.envs.assistive`) take dict actions keyed "robot" and "human" and
return dict observations; a step's `info` describes that step in every row (reward terms,
features, success, contact forces, and the hidden parameters of the episode the step belongs to),
with same-step autoreset. As in `hrirobust.rl.rollout`, slot i of the vector env runs episodes
i, i + N, ..., so which episodes are kept does not depend on how long they last.

A policy is anything with `act(obs, deterministic, rng)`; None is a static partner, which sends
zero actions and holds its start posture (`TwoAgentVecEnv.hold_still`). A stateful policy (one
with `begin(env)`, e.g. a PALM robot acting on its window of the episode so far; see
`hrirobust.envs.assistive.wrappers`) gets a session of its own for the rollout, which observes
every step. The thesis' canonical
dataset for RIGID (ch. 6) is 40 such episodes of 100 steps of a synthetic human with its
co-optimised robot.
"""

from __future__ import annotations

import numpy as np

from hrirobust.core.device import torch_threads
from hrirobust.core.errors import UsageError
from hrirobust.core.trajectories import AGENTS, PairTrajectories


def pair_rollout(env_id: str, robot, human, n_episodes: int, rng: np.random.Generator,
                 env_kwargs: dict | None = None, max_steps: int | None = None, deterministic: bool = True,
                 num_envs: int = 16, reset_seed: int | None = None) -> PairTrajectories:
    """Roll `robot` and `human` out together for `n_episodes` episodes of two-agent `env_id`.

    Args:
        env_id: a two-agent env id (`hrirobust.envs.assistive.TWO_AGENT`).
        robot, human: policies with `act(obs, deterministic, rng)`, or None (static).
        n_episodes: number of episodes to return.
        rng: all randomness (env seeds, policy noise) comes from it.
        env_kwargs: task parameters (a population member's: hidden parameters, c_p, length).
        max_steps: episode length (default: `env_kwargs`' `max_episode_steps`, else the env's).
        deterministic: the policies' mean actions (True) or samples.
        num_envs: vector env width (at most n_episodes).
        reset_seed: seeds the env's reset (default: drawn from `rng` first).
    """
    from hrirobust.envs.assistive import TWO_AGENT, make_vec

    if n_episodes < 1:
        raise UsageError(f"--episodes {n_episodes} must be at least 1")
    if max_steps is not None and max_steps < 1:
        raise UsageError(f"--steps {max_steps} must be at least 1")
    if env_id not in TWO_AGENT:
        raise UsageError(f"--env {env_id!r}: a pair rollout needs a two-agent env, one of {', '.join(TWO_AGENT)}")
    kwargs = dict(env_kwargs or {})
    if max_steps is not None:
        kwargs["max_episode_steps"] = int(max_steps)
    env = make_vec(env_id, max(1, min(int(num_envs), n_episodes)), **kwargs)
    try:
        with torch_threads(1):
            return pair_rollout_env(env, robot, human, n_episodes, rng, deterministic, env_id, kwargs, reset_seed)
    finally:
        env.close()


def _check_policy(policy, agent: str, obs_dim: int, act_dim: int) -> None:
    """A policy trained on other spaces fails with a usage error, not a matrix-shape error."""
    dims = (getattr(policy, "obs_dim", None), getattr(policy, "act_dim", None))
    if dims[0] is not None and (dims[0], dims[1]) != (obs_dim, act_dim):
        raise UsageError(f"--{agent}: the policy takes {dims[0]} observations and gives {dims[1]} actions, "
                         f"but this env's {agent} has {obs_dim} and {act_dim}; give a {agent} policy of this env")


def pair_rollout_env(env, robot, human, n_episodes: int, rng: np.random.Generator, deterministic: bool = True,
                     env_id: str | None = None, env_kwargs: dict | None = None,
                     reset_seed: int | None = None) -> PairTrajectories:
    """`pair_rollout` on a two-agent vector env that already exists (same-step autoreset)."""
    from hrirobust.envs.assistive.wrappers import observe_step, partner_session

    env_id = env_id if env_id is not None else getattr(env, "env_id", "")
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    policies = {"robot": robot, "human": human}
    n_env = env.num_envs
    act_space = env.single_action_space
    for agent, p in policies.items():
        if p is None:
            base.hold_still(agent)
        else:
            _check_policy(p, agent, env.single_observation_space[agent].shape[0], act_space[agent].shape[0])
    quota = np.array([n_episodes // n_env + (i < n_episodes % n_env) for i in range(n_env)])
    done_count = np.zeros(n_env, dtype=np.int64)
    start = np.zeros(n_env, dtype=np.int64)
    obs, reset_info = env.reset(seed=int(rng.integers(2**31)) if reset_seed is None else int(reset_seed))
    actors = {a: partner_session(p, base) for a, p in policies.items()}
    stateful = [s for a, s in actors.items() if s is not policies[a]]
    param_names = [k for k, v in reset_info.items()
                   if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == n_env]
    # each episode's hidden parameters as it began: from reset's info, after an autoreset from
    # info["reset_params"], else (an env without it) from the new episode's first step info
    start_params = {k: np.array(reset_info[k], copy=True) for k in param_names}
    pending = np.zeros(n_env, dtype=bool)
    force_keys = getattr(base, "force_keys", None)
    steps: dict[str, list] = {k: [] for k in ("feat", "rew", "terms", "forces")}
    for a in AGENTS:
        steps[f"{a}_obs"], steps[f"{a}_act"], steps[f"{a}_next"] = [], [], []
    # (order, slot, start, end, success, {param: value})
    episodes: list[tuple[int, int, int, int, bool, dict[str, np.ndarray]]] = []
    t = 0
    while (done_count < quota).any():
        act = {}
        for a, p in actors.items():
            dim = act_space[a].shape[0]
            raw = np.zeros((n_env, dim)) if p is None else p.act(obs[a], deterministic=deterministic, rng=rng)
            act[a] = np.clip(np.asarray(raw, dtype=np.float32).reshape(n_env, dim), act_space[a].low, act_space[a].high)
        next_obs, rew, term, trunc, info = env.step(act)
        done = term | trunc
        for s in stateful:
            observe_step(s, act, info, done)
        if pending.any():
            for k in param_names:
                start_params[k][pending] = np.asarray(info[k])[pending]
            pending[:] = False
        if force_keys is None:  # an env that does not declare them: its per-row force / contact info
            force_keys = tuple(k for k, v in info.items() if ("force" in k or "contact" in k)
                               and isinstance(v, np.ndarray) and v.shape == (n_env,))
        for a in AGENTS:
            steps[f"{a}_obs"].append(obs[a])
            steps[f"{a}_act"].append(act[a])
            nxt = np.array(next_obs[a], copy=True)
            if done.any():
                nxt[done] = info["final_obs"][a][done]
            steps[f"{a}_next"].append(nxt)
        steps["feat"].append(info["features"])
        steps["rew"].append(rew)
        steps["terms"].append({k: np.asarray(v, dtype=np.float64) for k, v in info["reward_terms"].items()})
        steps["forces"].append({k: np.asarray(info[k], dtype=np.float64) for k in force_keys})
        for i in np.flatnonzero(done):
            if done_count[i] < quota[i]:
                params = {k: start_params[k][i].copy() for k in param_names}
                episodes.append((i + n_env * done_count[i], i, start[i], t + 1, bool(info["success"][i]), params))
                done_count[i] += 1
            start[i] = t + 1
        if done.any():
            if "reset_params" in info:
                for k in param_names:
                    start_params[k][done] = np.asarray(info["reset_params"][k])[done]
            else:
                pending |= done
        obs = next_obs
        t += 1
    episodes.sort(key=lambda e: e[0])
    horizon = max(e - s for _, _, s, e, _, _ in episodes)
    n = len(episodes)

    def gather(a: np.ndarray) -> np.ndarray:  # (n_env, T_total, ...) -> (n, horizon, ...)
        out = np.zeros((n, horizon, *a.shape[2:]), dtype=a.dtype)
        for j, (_, i, s, e, _, _) in enumerate(episodes):
            out[j, : e - s] = a[i, s:e]
        return out

    def stack(name: str, dtype) -> np.ndarray:
        return gather(np.stack(steps[name], axis=1).astype(dtype))

    def stack_dict(name: str) -> dict[str, np.ndarray]:
        keys = steps[name][0].keys()
        return {k: gather(np.stack([d[k] for d in steps[name]], axis=1)) for k in keys}

    return PairTrajectories(
        **{f"{a}_{k}": stack(f"{a}_{s}", np.float32)
           for a in AGENTS for k, s in (("obs", "obs"), ("actions", "act"), ("next_obs", "next"))},
        features=stack("feat", np.float32), rewards=stack("rew", np.float64),
        reward_terms=stack_dict("terms"), forces=stack_dict("forces"),
        lengths=np.array([e - s for _, _, s, e, _, _ in episodes], dtype=np.int64),
        success=np.array([e[4] for e in episodes], dtype=bool),
        params={k: np.stack([e[5][k] for e in episodes]) for k in param_names},
        feature_names=tuple(base.feature_names), feature_tags=tuple(base.feature_tags), env_id=env_id,
        env_kwargs=dict(env_kwargs or {}),
    )
