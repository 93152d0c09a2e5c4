"""The PALM env stack: the vector env a PALM robot trains, adapts and is evaluated in.

One concern: building that env from a population's members. One vector env holds every human:
`MixtureVecEnv` draws a member per row and episode, `HistoryVecEnv` gives the robot its window,
and `PalmTrainVecEnv` appends the training tail (`hrirobust.palm.model.TailLayout`): the row's
member's co-optimised expert robot action, queried DAgger-style on the learner's own state with
the observation that expert was trained on (`expert_obs`), the human's action of the step (L_pred's
target, as the window records it: `hrirobust.palm.history`), the last reward and RMA's ID. The
trainer (`hrirobust.palm.train`) and adaptation and evaluation
(`hrirobust.palm.evaluate`) both build it with `build_train_env`; neither imports the other.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from hrirobust.core.errors import UsageError
from hrirobust.humans.mixture import MixtureVecEnv, base_env, batched_partners, population_members
from hrirobust.palm.history import HistoryVecEnv, window_actions
from hrirobust.palm.model import TailLayout


def task_of(env_id: str) -> str:
    from hrirobust.envs.assistive import TWO_AGENT

    if env_id not in TWO_AGENT:
        raise UsageError(f"population env {env_id!r} is not a two-agent assistive env")
    return TWO_AGENT[env_id]


def learner_env_kwargs(env_id: str, pop_env_kwargs: dict) -> dict:
    """The robot's env: the population's env kwargs; on itch the robot does not observe the
    itch (thesis ch. 5: it must infer it), whatever its experts saw."""
    kw = dict(pop_env_kwargs)
    if task_of(env_id) == "itch":
        kw["robot_observes_target"] = False
    return kw


def make_task(env_id: str, num_envs: int, env_kwargs: dict):
    from hrirobust.envs.assistive.wrappers import _task_cls

    try:
        return _task_cls(task_of(env_id))(int(num_envs), **env_kwargs)
    except TypeError as e:
        raise UsageError(f"{env_id}: bad env parameter ({e})") from e


def expert_obs(task: str, learner_obs: np.ndarray, hidden: dict, expert_dim: int) -> np.ndarray:
    """The observation a member's co-optimised expert was trained on, rebuilt from the learner's
    (N, d) observation and the rows' hidden parameters: on itch an expert trained with
    `robot_observes_target` also saw tool - target and the target (the itch's world position)."""
    d = learner_obs.shape[1]
    if expert_dim == d:
        return learner_obs
    if task == "itch" and expert_dim == d + 6:
        target = np.asarray(hidden["itch_pos"], dtype=np.float64)
        tool = learner_obs[:, :3]
        return np.concatenate([learner_obs[:, :7], tool - target, target, learner_obs[:, 7:]], 1)
    raise UsageError(f"the population's expert robots observe {expert_dim} dims and the learner {d}; "
                     "no rebuild is known for that pair")


def ident_table(method: str, task: str, members: list[dict]) -> np.ndarray:
    """RMA's given ID per member (M, k): hidden parameters (itch s, theta, arm, c_p; or alpha_H,
    k_H, c_p) or a one-hot of the training human; (M, 0) for the other methods."""
    M = len(members)
    if method == "rma-onehot":
        return np.eye(M)
    if method != "rma-param":
        return np.zeros((M, 0))
    rows = []
    for m in members:
        p = m["params"]
        if task == "itch":
            from hrirobust.envs.assistive.itch import S_SPLIT

            rows.append([p["itch_s"], p["itch_theta"], float(p["itch_s"] >= S_SPLIT), m["c_p"]])
        elif task == "reacher":
            rows.append([p["alpha_h"], p["k_h"], m["c_p"]])
        else:
            rows.append([m["c_p"]])
    return np.asarray(rows, dtype=np.float64)


class PalmTrainVecEnv(gym.vector.VectorEnv):
    """A `MixtureVecEnv` over a `HistoryVecEnv`, whose robot observation is the window plus the
    training tail (see the module docstring). `experts` (the members' expert robots acting per
    row, `humans.mixture.batched_partners`) None leaves the expert actions zero (adaptation and
    evaluation need none)."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, mixture: MixtureVecEnv, task: str, experts, ident: np.ndarray):
        self.mixture = mixture
        self.hist = mixture.env
        self.base = base_env(mixture)
        self.layout = self.hist.layout
        self.tail = TailLayout(self.layout.robot_act_dim, self.layout.human_act_dim, ident.shape[1])
        self.task, self.experts, self.ident = task, experts, ident
        self.num_envs = mixture.num_envs
        full = self.layout.dim + self.tail.dim
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (full,), np.float64)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.single_action_space = mixture.single_action_space
        self.action_space = mixture.action_space
        self.feature_names, self.feature_tags = mixture.feature_names, mixture.feature_tags
        self.reward_terms = mixture.reward_terms
        self.max_episode_steps = mixture.max_episode_steps
        self._prev_r = np.zeros(self.num_envs)

    @property
    def unwrapped(self):
        return self

    def _tail(self, window: np.ndarray) -> np.ndarray:
        T, N = self.tail, self.num_envs
        out = np.zeros((N, T.dim))
        idx = self.mixture.partner_index
        if self.experts is not None:
            cur = window[:, self.layout.current]
            eo = expert_obs(self.task, cur, self.base.hidden_params(), self.experts.obs_dim)
            out[:, T.expert] = self.experts.act(eo, idx, deterministic=True)
        if self.hist.human_signal == "action":  # L_pred's target, the human's next action, is known now
            scripted = getattr(self.base, "scripted_human", False)
            out[:, T.human] = self.base.human_force() if scripted else self.mixture.next_partner_action
        out[:, T.reward] = self._prev_r
        out[:, T.ident] = self.ident[idx]
        return np.concatenate([window, out], 1)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.mixture.reset(seed=seed, options=options)
        self._prev_r[:] = 0.0
        return self._tail(obs), info

    def step(self, actions):
        obs, rew, term, trunc, info = self.mixture.step(actions)
        done = np.asarray(term) | np.asarray(trunc)
        self._prev_r = np.where(done, 0.0, np.asarray(rew, dtype=np.float64))
        info = dict(info)
        if "final_obs" in info:
            info["final_obs"] = np.concatenate([info["final_obs"], np.zeros((self.num_envs, self.tail.dim))], 1)
        if self.hist.human_signal == "pose":
            a_h, _ = window_actions({"robot": actions}, info, self.num_envs, "pose",
                                    pose_scale=getattr(self.base, "human_pose_scale", 1.0))
            s = self.layout.dim + self.tail.human.start
            info["late_obs"] = (s, s + self.tail.human_act_dim, a_h)
        return self._tail(obs), rew, term, trunc, info

    def close(self, **kwargs):
        self.mixture.close()


def patch_late(stored: np.ndarray, info: dict) -> None:
    """Write a step's late target (`info["late_obs"]`, the module docstring) into `stored`
    (N, dim), the observations that step followed."""
    late = info.get("late_obs")
    if late is not None:
        s, e, v = late
        stored[:, s:e] = v


def build_train_env(env_id: str, env_kwargs: dict, members: list[dict], num_envs: int, window: int,
                    method: str, seed: int, experts: bool = True, assign: np.ndarray | None = None,
                    deterministic_partners: bool = True, ident_dim: int | None = None,
                    human_signal: str = "pose") -> PalmTrainVecEnv:
    """The training env of `members` (population rows with "human" and "robot" policies).

    `ident_dim` (evaluation, adaptation) gives RMA's ID slot that size, all zeros: a deployed
    robot reads no ID, and new humans have none."""
    task = task_of(env_id)
    hist = HistoryVecEnv(make_task(env_id, num_envs, env_kwargs), window, human_signal)
    mix = MixtureVecEnv(hist, population_members(members), rng=np.random.default_rng([seed, 3]),
                        deterministic=deterministic_partners, assign=assign)
    # the members' experts acting per row: co-optimised policies stacked, or scripted controllers
    ex = batched_partners([m["robot"] for m in members], members[0]["robot"].act_dim) if experts else None
    ident = ident_table(method, task, members) if ident_dim is None else np.zeros((len(members), int(ident_dim)))
    return PalmTrainVecEnv(mix, task, ex, ident)
