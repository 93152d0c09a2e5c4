"""Vector envs with one contract for PPO, rollouts and evaluation.

`make_vec_env(env_id, num_envs)` returns a gymnasium `VectorEnv` with same-step autoreset:
an env's own batched implementation when its registration has a `vector_entry_point`
(Reacher), else gymnasium's `SyncVectorEnv` (DESIGN.md: async vector envs are slower here),
wrapped so that `info` always describes the step just taken:

    info["features"]      (N, n_features) float32, when the env has named features
    info["success"]       (N,) bool, when the env defines success
    info["reward_terms"]  {name: (N,)}, when the env names its reward terms
    info["final_obs"]     (N, obs_dim): last observation of episodes that ended this step
                          (rows of envs that did not end are unspecified)

Envs that are not registered with gymnasium (toy tasks in `hrirobust.rl.toy`) follow the same
contract directly.
"""

from __future__ import annotations

from collections.abc import Mapping

import gymnasium as gym
import numpy as np

from hrirobust.core.errors import UsageError

_STEP_KEYS = ("features", "success", "reward_terms", "distance")


def make_vec_env(env_id: str, num_envs: int, max_episode_steps: int | None = None,
                 physics_threads: int | None = None) -> gym.vector.VectorEnv:
    """A same-step-autoreset vector env of `num_envs` copies of `env_id`.

    `physics_threads` (batched MuJoCo envs only; default $HRIROBUST_PHYSICS_THREADS or 1) steps
    the envs' physics on that many threads (`hrirobust.envs.physics`)."""
    from hrirobust.envs import make, register_envs

    if num_envs < 1:
        raise UsageError(f"--num-envs {num_envs} must be at least 1")
    ids = register_envs()
    if env_id not in gym.registry:
        raise UsageError(f"--env {env_id!r} is not a registered env; hrirobust envs: {', '.join(ids)}")
    spec = gym.spec(env_id)
    if spec.vector_entry_point is not None:
        kw = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
        if physics_threads is not None:
            kw["physics_threads"] = physics_threads
        env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kw)
    else:
        kw = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
        env = _StepInfo(gym.vector.SyncVectorEnv(
            [lambda: make(env_id, **kw) for _ in range(num_envs)],
            autoreset_mode=gym.vector.AutoresetMode.SAME_STEP))
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    env.feature_names = getattr(base, "feature_names", None) or _single_attr(base, "feature_names")
    env.feature_tags = getattr(base, "feature_tags", None) or _single_attr(base, "feature_tags")
    env.env_id = env_id
    return env


def _single_attr(env, name):
    """`name` of the first sub-env (a VectorWrapper does not forward `get_attr`: pass the unwrapped env)."""
    try:
        return tuple(env.get_attr(name)[0])
    except Exception:
        return None


def _merge(a, b, mask):
    if isinstance(a, dict):
        return {k: _merge(a[k], b[k], mask) for k in a if k in b}
    a = np.array(a)
    a[mask] = np.asarray(b)[mask]
    return a


class _StepInfo(gym.vector.VectorWrapper):
    """Moves a SyncVectorEnv's `final_info` of finished episodes into the top-level step keys."""

    def step(self, actions):
        obs, rew, term, trunc, info = self.env.step(actions)
        done = term | trunc
        out = {k: v for k, v in info.items() if k in _STEP_KEYS or k == "final_obs"}
        if done.any() and "final_info" in info:
            fin = info["final_info"]
            for k in _STEP_KEYS:
                if k in fin:
                    out[k] = _merge(out[k], fin[k], done) if k in out else fin[k]
        if "final_obs" in out:
            out["final_obs"] = np.stack([o if o is not None else np.zeros_like(obs[0])
                                         for o in out["final_obs"]]).astype(obs.dtype)
        return obs, rew, term, trunc, out


def agent_spaces(env) -> dict[str, tuple[gym.Space, gym.Space]]:
    """{agent: (observation space, action space)} of a vector env: an env with several agents has
    `Dict` spaces keyed by agent name; a single-agent env has the one agent "agent"."""
    obs_sp, act_sp = env.single_observation_space, env.single_action_space
    if isinstance(obs_sp, gym.spaces.Dict):
        return {k: (obs_sp[k], act_sp[k]) for k in obs_sp.spaces}
    return {"agent": (obs_sp, act_sp)}


def real_next_obs(next_obs, done: np.ndarray, info: dict):
    """The observation each step actually led to (the final one where an episode ended); for
    several agents' dict observations, per agent (`info["final_obs"]` is then a dict too)."""
    if not done.any():
        return next_obs
    if isinstance(next_obs, Mapping):
        return {k: real_next_obs(v, done, {"final_obs": info["final_obs"][k]}) for k, v in next_obs.items()}
    out = np.array(next_obs, copy=True)
    out[done] = info["final_obs"][done]
    return out
