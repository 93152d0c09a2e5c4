"""PALM's interaction history as an observation: the robot sees a window of its last w steps.

`HistoryVecEnv(env, window=4)` wraps a two-agent `TwoAgentVecEnv` and replaces the robot's
observation with the window of the last `window` steps of (robot observation, human action,
robot action, valid flag), oldest first; the newest entry is the current step, whose actions are
zero (they are not taken yet; thesis ch. 5, "Additional Training and Implementation Details").
Entries before the episode's first step are all zero (valid flag 0). Windows restart at every
episode boundary, autoresets included. The human's observation is unchanged.

What "human action" is (`human_signal`):

* ``"pose"`` (the default, the thesis' §5.3 footnote: "we do not assume access to the person's
  sensorimotor action ... we define human action as change in the person's Cartesian pose, which
  can be tracked externally"): the change of the task's tracked points of the person over the
  step (`info["human_pose_change"]`: the reacher's point, the itch arm's shoulder, elbow and
  wrist), in units of the task's `human_pose_scale`. No joint command or force reaches the robot.
* ``"action"`` (the toolkit's first version, kept for comparison): the action the human's policy
  sent, clipped to [-1, 1]; where the task's human is scripted (`env.scripted_human`: the
  assistive reacher with `human_step=0`, whose policy's action moves nothing), the push the
  task applied, `info["human_force"]`.

Because it wraps the two-agent env and keeps its interface (`obs_dims`, `act_dims`, `hold_still`,
`hidden_params`, `row_params`, features, ...), a PALM robot runs unchanged wherever a robot
runs on a two-agent env: `FixedPartnerVecEnv(HistoryVecEnv(env), "robot", human)`,
`hrirobust.humans.mixture.MixtureVecEnv`, `hrirobust.rl.pair_rollout.pair_rollout_env`.
`info["final_obs"]["robot"]` is the finished episode's last window.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from hrirobust.core.errors import UsageError

HUMAN_SIGNALS = ("pose", "action")
"""What a window records as the human's action (see the module docstring)."""


@dataclasses.dataclass(frozen=True)
class WindowLayout:
    """Where things are in a window observation (flattened (window, entry) array)."""

    obs_dim: int
    """The robot's own observation (d)."""
    human_act_dim: int
    """The human-action slot: the task's `human_pose_dim` ("pose") or the human's action size."""
    robot_act_dim: int
    window: int = 4

    @property
    def entry(self) -> int:
        return self.obs_dim + self.human_act_dim + self.robot_act_dim + 1

    @property
    def dim(self) -> int:
        return self.window * self.entry

    @property
    def current(self) -> slice:
        """The current robot observation inside the flat window."""
        s = (self.window - 1) * self.entry
        return slice(s, s + self.obs_dim)

    def unflatten(self, x):
        """(B, dim) -> (B, window, entry) (numpy or torch)."""
        return x.reshape(x.shape[0], self.window, self.entry)


def human_signal_dim(env, signal: str) -> int:
    """The size of the human-action slot of `env`'s windows for `signal` (a one-line error where
    the task tracks no pose of the person)."""
    if signal not in HUMAN_SIGNALS:
        raise UsageError(f"human_signal {signal!r} is not one of {', '.join(HUMAN_SIGNALS)}")
    if signal == "action":
        return int(env.act_dims["human"])
    dim = int(getattr(env, "human_pose_dim", 0))
    if not dim:
        raise UsageError(f"{type(env).__name__} tracks no pose of the person, so a window cannot record the "
                         "change of their pose; use human_signal: action")
    return dim


def window_actions(actions: dict, info: dict, num_envs: int, signal: str = "pose", scripted_human: bool = False,
                   pose_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(human, robot) actions of the step just taken as a window records them: the robot's
    clipped to [-1, 1]; the human's per `signal` (the module docstring): the change of their pose
    over the step in units of `pose_scale`, or the action sent (a scripted human's push)."""
    a_r = np.clip(np.asarray(actions["robot"], dtype=np.float64).reshape(num_envs, -1), -1.0, 1.0)
    if signal == "pose":
        return np.asarray(info["human_pose_change"], dtype=np.float64) / pose_scale, a_r
    if scripted_human:
        return np.asarray(info["human_force"], dtype=np.float64), a_r
    return np.clip(np.asarray(actions["human"], dtype=np.float64).reshape(num_envs, -1), -1.0, 1.0), a_r


def push_step(win: np.ndarray, layout: WindowLayout, a_h: np.ndarray, a_r: np.ndarray) -> None:
    """The step just taken completes the newest entry of windows `win` (N, window, entry) with its
    actions; the windows then move on by one, their newest entry empty (all zero)."""
    d, dh = layout.obs_dim, layout.human_act_dim
    win[:, -1, d:d + dh] = a_h
    win[:, -1, d + dh:d + dh + layout.robot_act_dim] = a_r
    win[:, :-1] = win[:, 1:].copy()
    win[:, -1] = 0.0


class HistoryVecEnv(gym.vector.VectorEnv):
    """A `TwoAgentVecEnv` whose robot observes its window of the last `window` steps."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, env, window: int = 4, human_signal: str = "pose"):
        if window < 1:
            raise ValueError(f"window {window} must be at least 1")
        self.env = env
        self.num_envs = env.num_envs
        self.human_signal = human_signal
        self.layout = WindowLayout(env.obs_dims["robot"], human_signal_dim(env, human_signal), env.act_dims["robot"],
                                   int(window))
        self.obs_dims = {**env.obs_dims, "robot": self.layout.dim}
        robot_sp = gym.spaces.Box(-np.inf, np.inf, (self.layout.dim,), np.float64)
        self.single_observation_space = gym.spaces.Dict({"robot": robot_sp, "human": env.single_observation_space["human"]})
        self.single_action_space = env.single_action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = env.action_space
        self._win = np.zeros((self.num_envs, self.layout.window, self.layout.entry))

    def __getattr__(self, name):
        # the task's interface (act_dims, feature_names, hidden_params, hold_still, row_params, ...)
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    def __setattr__(self, name, value):
        if name == "row_params":  # the task's hook lives on the task
            setattr(self.env, name, value)
        else:
            object.__setattr__(self, name, value)

    @property
    def unwrapped(self):
        return self

    def _start(self, rows: np.ndarray, robot_obs: np.ndarray) -> None:
        L = self.layout
        self._win[rows] = 0.0
        self._win[rows, -1, :L.obs_dim] = robot_obs[rows]
        self._win[rows, -1, -1] = 1.0

    def _flat(self) -> np.ndarray:
        return self._win.reshape(self.num_envs, -1).copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._start(np.arange(self.num_envs), obs["robot"])
        return {"robot": self._flat(), "human": obs["human"]}, info

    def step(self, actions):
        L = self.layout
        obs, rew, term, trunc, info = self.env.step(actions)
        a_h, a_r = window_actions(actions, info, self.num_envs, self.human_signal,
                                  getattr(self.env, "scripted_human", False), getattr(self.env, "human_pose_scale", 1.0))
        w = self._win
        d = L.obs_dim
        push_step(w, L, a_h, a_r)  # the step just taken completes the newest entry
        done = np.asarray(term) | np.asarray(trunc)
        info = dict(info)
        if "final_obs" in info:  # the finished episodes' last windows, then the new episodes' first
            w[:, -1, :d] = info["final_obs"]["robot"]
            w[:, -1, -1] = 1.0
            info["final_obs"] = {**info["final_obs"], "robot": self._flat()}
        w[:, -1, :d] = obs["robot"]
        w[:, -1, -1] = 1.0
        if done.any():
            self._start(np.flatnonzero(done), obs["robot"])
        return {"robot": self._flat(), "human": obs["human"]}, rew, term, trunc, info

    def render(self):
        return self.env.render_frame(0)

    def close(self, **kwargs):
        self.env.close()
