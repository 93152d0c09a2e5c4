"""Fix one partner of a two-agent task to get a single-agent env.

* `FixedPartnerVecEnv(env, learner="robot", partner=policy)`: a fixed human policy turns the task
  into a robot env; `learner="human"` with a robot policy gives a human env.
* `partner=None` is the static partner: it sends zero actions and its servos hold its
  (randomised) start posture (`TwoAgentVecEnv.hold_still`), as Assistive Gym's non-controllable
  humans do. A static human is the robot-only training setting of thesis ch. 3.

The single-agent env keeps the task's contract: `info["features"]`, `info["success"]`,
`info["reward_terms"]`, the hidden parameters (in `reset`'s info too, and the new episodes' in
`info["reset_params"]` after an autoreset) and `info["final_obs"]` (the learner's rows), and `feature_names` /
`feature_tags`, so PPO, rollouts, preference generation and reward learning run on it unchanged.
The registered ids `hrirobust/ItchScratchingStaticHuman-v0` and `hrirobust/FeedingStaticHuman-v0`
are the static-human robot envs; pass `human=PATH` (a policy artifact with a "human" agent, or
`POPULATION_DIR#member`) to `gymnasium.make` / `make_vec` for a fixed learned human. Loading a
partner from an artifact belongs to `hrirobust.humans.partners` (envs sit below rl and humans in
the layer order), so those ids' entry points are that module's `make_robot_env` / `make_robot_vec`.

Stateful partners. A partner that acts on more than its current observation (a PALM robot, which
reads a window of the episode so far) has `begin(env)`: called at every reset of the two-agent
`env`, it returns the object that acts for the partner in those episodes (`partner_session`), with
`act(obs, deterministic, rng)` and `observe(actions, info, done)`, called after every step with
the actions the task was given (both agents'), the step's info and which rows ended (those rows'
next observation starts a new episode: same-step autoreset). Each reset gets a session of its own,
so one frozen partner serves several envs at once (a frontier's batched adversaries). A partner
without `begin` is used as it is and nothing else is called on it (plain policies are unchanged).
`FixedPartnerVecEnv`, `hrirobust.rl.pair_rollout` and `hrirobust.envs.assistive.render` follow
this protocol.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from hrirobust.envs.assistive.core import AGENTS, TwoAgentVecEnv, _row, reset_vec_of_one


def partner_session(partner, env):
    """What acts for `partner` in the episodes `env` starts at a reset: `partner.begin(env)` for
    a stateful partner (see the module docstring), else `partner` itself (None stays None)."""
    begin = getattr(partner, "begin", None)
    return partner if begin is None else begin(env)


def observe_step(session, actions: dict, info: dict, done: np.ndarray) -> None:
    """Tell a stateful partner's session what the step did (nothing for a plain policy)."""
    observe = getattr(session, "observe", None)
    if observe is not None:
        observe(actions, info, np.asarray(done, dtype=bool))


def _other(agent: str) -> str:
    if agent not in AGENTS:
        raise ValueError(f"agent {agent!r} is not one of {AGENTS}")
    return AGENTS[1 - AGENTS.index(agent)]


def adopt_learner_view(wrapper, env: TwoAgentVecEnv, learner: str) -> None:
    """Give a single-agent wrapper of `env` the learner's spaces and the env's feature/reward names."""
    wrapper.num_envs = env.num_envs
    wrapper.single_observation_space = env.single_observation_space[learner]
    wrapper.single_action_space = env.single_action_space[learner]
    wrapper.observation_space = env.observation_space[learner]
    wrapper.action_space = env.action_space[learner]
    wrapper.feature_names, wrapper.feature_tags = env.feature_names, env.feature_tags
    wrapper.reward_terms = env.reward_terms
    wrapper.max_episode_steps = env.max_episode_steps


class FixedPartnerVecEnv(gym.vector.VectorEnv):
    """A `TwoAgentVecEnv` seen by one agent; the other acts with a fixed policy (or stays still)."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, env: TwoAgentVecEnv, learner: str = "robot", partner=None, deterministic: bool = True,
                 rng: np.random.Generator | None = None):
        self.env = env
        self.learner, self.partner_name = learner, _other(learner)
        self.partner = partner
        if partner is None:
            env.hold_still(self.partner_name)
        self.deterministic = deterministic
        self.rng = rng if rng is not None else np.random.default_rng(0)
        adopt_learner_view(self, env, learner)
        self._partner_obs = None
        self._session = partner  # a stateful partner's session starts at reset

    @property
    def unwrapped(self):
        return self

    def _partner_action(self) -> np.ndarray:
        dim = self.env.act_dims[self.partner_name]
        if self.partner is None:
            return np.zeros((self.num_envs, dim), np.float32)
        return self._session.act(self._partner_obs, deterministic=self.deterministic, rng=self.rng)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.rng = np.random.default_rng([seed, 1])
        obs, info = self.env.reset(seed=seed, options=options)
        self._session = partner_session(self.partner, self.env)
        self._partner_obs = obs[self.partner_name]
        return obs[self.learner], info

    def step(self, actions):
        act = {self.learner: actions, self.partner_name: self._partner_action()}
        obs, rew, term, trunc, info = self.env.step(act)
        if self._session is not self.partner:
            observe_step(self._session, act, info, np.asarray(term) | np.asarray(trunc))
        self._partner_obs = obs[self.partner_name]
        info = dict(info)
        if "final_obs" in info:
            info["final_obs"] = info["final_obs"][self.learner]
        return obs[self.learner], rew, term, trunc, info

    def render(self):
        return self.env.render_frame(0)

    def render_frame(self, row: int = 0, **kw):
        return self.env.render_frame(row, **kw)

    def close(self, **kwargs):
        self.env.close()


class FixedPartnerEnv(gym.Env):
    """Single-env version of `FixedPartnerVecEnv` (for `gymnasium.make`)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, vec: FixedPartnerVecEnv, render_mode: str | None = None):
        self.vec = vec
        self.render_mode = render_mode
        self.observation_space = vec.single_observation_space
        self.action_space = vec.single_action_space
        self.feature_names, self.feature_tags = vec.feature_names, vec.feature_tags
        self.reward_terms = vec.reward_terms

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = reset_vec_of_one(self, seed, options)
        return obs[0], _row(info)

    def step(self, action):
        obs, rew, term, trunc, info = self.vec.step(np.asarray(action)[None])
        info = _row(info)
        info.update(info["reward_terms"])
        return obs[0], float(rew[0]), bool(term[0]), bool(trunc[0]), info

    def render(self):
        return self.vec.render_frame(0)

    def close(self):
        self.vec.close()


TASKS = {
    "itch": "hrirobust.envs.assistive.itch:ItchScratchingVecEnv",
    "feeding": "hrirobust.envs.assistive.feeding:FeedingVecEnv",
    "reacher": "hrirobust.envs.assistive.reacher2d:AssistiveReacherVecEnv",
}


def _task_cls(task: str):
    import importlib

    if task not in TASKS:
        raise ValueError(f"task {task!r} is not one of {', '.join(TASKS)}")
    mod, name = TASKS[task].split(":")
    return getattr(importlib.import_module(mod), name)


def make_robot_vec(num_envs: int = 1, task: str = "itch", human=None, max_episode_steps=None,
                   **kwargs) -> FixedPartnerVecEnv:
    """Robot env of `task` with a static human (None) or a fixed human partner (anything with
    `act(obs, deterministic, rng)`). Partners stored as artifacts are loaded by
    `hrirobust.humans.partners`, whose `make_robot_vec` the registered ids use."""
    env = _task_cls(task)(num_envs, max_episode_steps=max_episode_steps, **kwargs)
    return FixedPartnerVecEnv(env, "robot", _check_partner(human))


def make_robot_env(task: str = "itch", human=None, render_mode: str | None = None,
                   **kwargs) -> FixedPartnerEnv:
    """Single-env version of `make_robot_vec`."""
    env = _task_cls(task)(1, autoreset=False, render_mode=render_mode, **kwargs)
    return FixedPartnerEnv(FixedPartnerVecEnv(env, "robot", _check_partner(human)), render_mode)


def _check_partner(partner):
    if partner is None or hasattr(partner, "act"):
        return partner
    raise TypeError(f"partner {partner!r} has no act(); load artifacts with hrirobust.humans.partners")
