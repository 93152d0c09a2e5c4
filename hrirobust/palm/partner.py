"""A PALM robot as a fixed partner: the window it reads, rebuilt from the episode as it happens.

A PALM robot acts on a window of the last w steps of (its observation, the human's action, its own
action, valid flag) (`hrirobust.palm.history`). Where a robot is a frozen partner of a plain
two-agent task (a RIGID adversary's env, `FixedPartnerVecEnv(task, "human", robot)`; pair
rollouts; renders), nothing wraps the task in a `HistoryVecEnv`, so the robot keeps its window
itself: `PalmPartner` is a stateful partner (the protocol of `hrirobust.envs.assistive.wrappers`).
At every reset its `begin(env)` gives a `PalmSession` of its own, which

* sets the newest entry to the robot's current observation (valid 1) before acting,
* after the step completes that entry with the step's actions as its window records them
  (`hrirobust.palm.history.window_actions`: the robot's clipped to [-1, 1]; the human's the change
  of their pose over the step, or, for a robot trained with `human_signal: action`, the action
  the adversary sent or a scripted human's push), and moves the window on, and
* clears the rows whose episode ended (same-step autoreset: their next observation starts the new
  episode's window),

which is what `HistoryVecEnv` does, step for step (`tests/test_palm_rigid.py` checks the windows
of an adversary run against a `HistoryVecEnv` replay of the same episodes). The policy keeps no
other state: its latent (PALM's z, the RNN's features) is computed from the window at every step.

`load_palm_partner(path, agent, what)` is the "palm-model" loader that `hrirobust.palm` registers
with `hrirobust.humans.partners` when imported, so `load_partner(PALM_ARTIFACT, "robot")` gives a
`PalmPartner` wherever robots are loaded by spec (rigid-adversary, rigid-frontier's workers).
"""

from __future__ import annotations

import numpy as np

from hrirobust.core.errors import UsageError
from hrirobust.palm.history import WindowLayout, human_signal_dim, push_step, window_actions


class PalmSession:
    """The windows of one vector env's episodes from a reset (see the module docstring)."""

    def __init__(self, policy, layout: WindowLayout, num_envs: int, scripted_human: bool,
                 human_signal: str = "pose", pose_scale: float = 1.0):
        self.policy, self.layout = policy, layout
        self.num_envs, self.scripted_human = int(num_envs), bool(scripted_human)
        self.human_signal, self.pose_scale = human_signal, float(pose_scale)
        self.win = np.zeros((self.num_envs, layout.window, layout.entry))

    def window(self) -> np.ndarray:
        """(N, window * entry) the flat windows, as `HistoryVecEnv` gives them."""
        return self.win.reshape(self.num_envs, -1).copy()

    def act(self, obs, deterministic: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
        L = self.layout
        self.win[:, -1, :L.obs_dim] = np.asarray(obs, dtype=np.float64).reshape(self.num_envs, L.obs_dim)
        self.win[:, -1, -1] = 1.0
        return self.policy.act(self.window(), deterministic=deterministic, rng=rng)

    def observe(self, actions: dict, info: dict, done: np.ndarray) -> None:
        a_h, a_r = window_actions(actions, info, self.num_envs, self.human_signal, self.scripted_human,
                                  self.pose_scale)
        push_step(self.win, self.layout, a_h, a_r)
        self.reset_rows(np.flatnonzero(done))

    def reset_rows(self, rows) -> None:
        """Rows whose episode ended start an empty window."""
        self.win[rows] = 0.0


class PalmPartner:
    """A palm-model robot (`hrirobust.palm.load_model`'s policy) as a stateful fixed partner.

    It has the robot's spaces of the plain task (`obs_dim` its observation, not the window), the
    env it was trained in (`env_id`, `env_kwargs`) and `begin(env)`; it does not act without a
    session (`act` is a TypeError naming the protocol)."""

    agent = "robot"

    def __init__(self, policy, env_id: str, env_kwargs: dict | None = None, path: str | None = None,
                 human_signal: str = "pose"):
        self.policy, self.layout = policy, policy.layout
        self.human_signal = human_signal
        self.env_id, self.env_kwargs, self.path = env_id, dict(env_kwargs or {}), path
        self.obs_dim, self.act_dim = self.layout.obs_dim, self.layout.robot_act_dim
        self.method = getattr(policy, "method", None)

    def begin(self, env) -> PalmSession:
        """A session for the episodes of two-agent `env` from its reset (its task's spaces must be
        the robot's: a `HistoryVecEnv` around the task would give it windows of windows)."""
        L = self.layout
        have = (env.obs_dims["robot"], human_signal_dim(env, self.human_signal), env.act_dims["robot"])
        want = (L.obs_dim, L.human_act_dim, L.robot_act_dim)
        if have != want:
            raise UsageError(f"--robot {self.path or 'PALM robot'}: its window holds robot observations, human and "
                             f"robot actions of sizes {want}, but this env's are {have}; give the robot the plain "
                             f"task of its env {self.env_id}")
        return PalmSession(self.policy, L, env.num_envs, getattr(env, "scripted_human", False), self.human_signal,
                           getattr(env, "human_pose_scale", 1.0))

    def act(self, obs, deterministic: bool = True, rng=None):
        raise TypeError("a PALM robot acts on its window of the episode: call begin(env) at the env's reset and act "
                        "through the session it returns (hrirobust.envs.assistive.wrappers.partner_session)")


def load_palm_partner(path: str, agent: str = "robot", what: str = "--robot") -> PalmPartner:
    """The palm-model artifact at `path` as a partner (the "palm-model" loader of
    `hrirobust.humans.partners.load_partner`); a PALM model is a robot, so any other agent is a
    usage error."""
    from hrirobust.palm.artifact import human_signal_of, load_model

    if agent != "robot":
        raise UsageError(f"{what} {path} is a PALM robot (a palm-model artifact), not a {agent} policy; "
                         f"give it as --robot, and a {agent} policy as {what}")
    policy, _, meta = load_model(path, what)
    return PalmPartner(policy, meta["env_id"], meta.get("env_kwargs"), str(path), human_signal_of(meta))
