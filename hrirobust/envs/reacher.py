"""`hrirobust/Reacher-v0`: gymnasium's MuJoCo Reacher-v5 with the thesis' named features (§3.6).

Two registrations of the same physics share one id:

* `ReacherEnv`, the single env (`gymnasium.make`): gymnasium's `reacher_v5.ReacherEnv` plus
  `info["features"]`, `info["reward_terms"]`, `info["distance"]` and `info["success"]`.
* `ReacherVecEnv`, a batched vector env (`gymnasium.make_vec(..., vectorization_mode=
  "vector_entry_point")` or `hrirobust.rl.vec.make_vec_env`): N `MjData` stepped in one
  process without gymnasium's wrapper stack, same-step autoreset. It reproduces the single env
  step for step, bit for bit (a test checks it), including gymnasium's habit of reading body
  positions after `mj_step`, i.e. from the kinematics before the last sub-step. The physics is
  MuJoCo's batch API (`mujoco.batch.Batch`, MuJoCo >= 4): every env is a state row, and one call
  steps them all on a C thread pool (`physics_threads`, default $HRIROBUST_PHYSICS_THREADS or 1),
  bit-identical to a loop of `mj_step` at any thread count. No geom of the Reacher can touch another,
  so the batch's model skips collision detection (`physics.skip_collisions`: bit-identical, ~17% of
  a step's cost; gymnasium's single env still runs it). (`mujoco.rollout` was tried: slower
  here, and it drops MuJoCo's warm start; Python threads over per-env `mj_step` calls gain little,
  since a Reacher step is ~14 us and the threads trade the GIL 64 times per vector step.)

True reward = reward_dist + reward_ctrl = -|fingertip - target| - |action|^2 (thesis eq. for
Reacher, Reacher-v5's weights 1 and 1). Episodes last 50 steps. Success: the fingertip is within
`SUCCESS_DISTANCE` (0.05 m, a quarter of the target disc's radius 0.2 m; the thesis does not state
its threshold) of the target at the final step; `info["success"]` holds the test for the current
step, so an episode's success is its last step's value.
"""

from __future__ import annotations

import os

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco import reacher_v5
from mujoco.batch import Batch

from hrirobust.envs.physics import physics_threads as physics_threads_for
from hrirobust.envs.physics import skip_collisions

ENV_ID = "hrirobust/Reacher-v0"
EPISODE_STEPS = 50
SUCCESS_DISTANCE = 0.05
FRAME_SKIP = 2

FEATURE_NAMES = (
    "diff_x", "diff_y", "diff_z",          # fingertip - target (3)
    "torque_1", "torque_2",                # action (2)
    "cos_1", "cos_2", "sin_1", "sin_2",    # joint angles (2 + 2)
    "target_x", "target_y",                # target coordinates (2)
    "vel_1", "vel_2",                      # joint angular velocities (2)
)
FEATURE_TAGS = ("causal",) * 5 + ("distractor",) * 8
REWARD_TERMS = ("reward_dist", "reward_ctrl")

_XML = os.path.join(os.path.dirname(reacher_v5.__file__), "assets", "reacher.xml")


def reacher_features(qpos: np.ndarray, qvel: np.ndarray, diff: np.ndarray, action: np.ndarray) -> np.ndarray:
    """Feature rows from batched state: qpos (N, 4), qvel (N, 4), diff (N, 3), action (N, 2)."""
    theta = qpos[:, :2]
    return np.concatenate(
        [diff, action, np.cos(theta), np.sin(theta), qpos[:, 2:4], qvel[:, :2]], axis=1
    ).astype(np.float32)  # (N, 13)


def reacher_reward_terms(diff: np.ndarray, action: np.ndarray) -> dict[str, np.ndarray]:
    """Named reward terms (N,) each; their sum is the true reward."""
    return {"reward_dist": -np.linalg.norm(diff, axis=-1), "reward_ctrl": -np.square(action).sum(-1)}


class ReacherEnv(reacher_v5.ReacherEnv):
    """Single Reacher env with named features and reward terms in `info`."""

    feature_names = FEATURE_NAMES
    feature_tags = FEATURE_TAGS
    reward_terms = REWARD_TERMS

    def __init__(self, **kwargs):
        kwargs.setdefault("frame_skip", FRAME_SKIP)
        super().__init__(**kwargs)

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        obs, _, terminated, truncated, _ = super().step(action)
        diff = (self.get_body_com("fingertip") - self.get_body_com("target"))[None]
        terms = {k: float(v[0]) for k, v in reacher_reward_terms(diff, action[None]).items()}
        reward = terms["reward_dist"] + terms["reward_ctrl"]
        dist = float(np.linalg.norm(diff))
        info = {
            **terms,
            "reward_terms": terms,
            "features": reacher_features(self.data.qpos[None], self.data.qvel[None], diff, action[None])[0],
            "distance": dist,
            "success": dist < SUCCESS_DISTANCE,
        }
        return obs, reward, terminated, truncated, info


class ReacherVecEnv(gym.vector.VectorEnv):
    """`num_envs` Reachers stepped in one process; same-step autoreset.

    When an episode ends, the returned observation is the next episode's first one and
    `info["final_obs"]` holds the last observation of the finished one; `info["features"]`,
    `info["reward_terms"]`, `info["distance"]` and `info["success"]` always describe the step
    just taken (of the finished episode where one ended).
    """

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP, "render_modes": []}
    feature_names = FEATURE_NAMES
    feature_tags = FEATURE_TAGS
    reward_terms = REWARD_TERMS

    def __init__(self, num_envs: int, max_episode_steps: int | None = None, physics_threads: int | None = None,
                 **_ignored):
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps or EPISODE_STEPS)
        self.model = mujoco.MjModel.from_xml_path(_XML)
        skip_collisions(self.model)  # no geom of the Reacher can touch another: the same steps, ~17% cheaper
        self.physics_threads = physics_threads_for(physics_threads, self.num_envs)
        # MuJoCo's batch API: every env's state is a row, stepped on a C thread pool in one call
        # (bit-identical to a loop of mj_step over one MjData per env)
        self.batch = Batch(self.model, self.num_envs, nthread=self.physics_threads)
        self.batch.reset()
        self._ctrl, self._qpos_rows, self._qvel_rows = (self.batch.bind(k) for k in ("ctrl", "qpos", "qvel"))
        self._xpos = self.batch.bind("xpos")
        self._tip = self.model.body("fingertip").id
        self._target = self.model.body("target").id
        d0 = mujoco.MjData(self.model)
        self.init_qpos = d0.qpos.copy()
        self.init_qvel = d0.qvel.copy()
        low, high = self.model.actuator_ctrlrange.T.astype(np.float32)
        self.single_action_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (10,), np.float64)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._np_random = np.random.default_rng()
        self.qpos = np.zeros((self.num_envs, self.model.nq))
        self.qvel = np.zeros((self.num_envs, self.model.nv))
        self.diff = np.zeros((self.num_envs, 3))

    # Reset draws exactly what reacher_v5.reset_model draws, in the same order, and like
    # gymnasium's set_state it keeps the rest of the state (time, warm start) as it was.
    def _reset_rows(self, rows: np.ndarray) -> None:
        rng = self._np_random
        for i in rows:
            qpos = rng.uniform(-0.1, 0.1, self.model.nq) + self.init_qpos
            while True:
                goal = rng.uniform(-0.2, 0.2, 2)
                if np.linalg.norm(goal) < 0.2:
                    break
            qpos[-2:] = goal
            qvel = self.init_qvel + rng.uniform(-0.005, 0.005, self.model.nv)
            qvel[-2:] = 0
            self._qpos_rows[i] = qpos
            self._qvel_rows[i] = qvel
        self.batch.forward(rows)  # mj_forward, as set_state does
        self._elapsed[rows] = 0
        self._read(rows)

    def _read(self, rows) -> None:
        self.qpos[rows] = self._qpos_rows[rows]
        self.qvel[rows] = self._qvel_rows[rows]
        # like gymnasium, read body positions after mj_step: MuJoCo computed them before the
        # last sub-step's integration
        self.diff[rows] = self._xpos[rows, self._tip] - self._xpos[rows, self._target]

    def _obs(self) -> np.ndarray:
        q = self.qpos
        return np.concatenate(
            [np.cos(q[:, :2]), np.sin(q[:, :2]), q[:, 2:], self.qvel[:, :2], self.diff[:, :2]], axis=1
        )  # (N, 10)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._np_random = np.random.default_rng(seed)
        self._reset_rows(np.arange(self.num_envs))
        return self._obs(), {}

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)
        self._ctrl[:] = actions
        self.batch.step(nstep=FRAME_SKIP)
        self._read(slice(None))
        self._elapsed += 1
        terms = reacher_reward_terms(self.diff, actions)
        reward = terms["reward_dist"] + terms["reward_ctrl"]
        dist = -terms["reward_dist"]
        info = {
            "reward_terms": terms,
            "features": reacher_features(self.qpos, self.qvel, self.diff, actions),
            "distance": dist,
            "success": dist < SUCCESS_DISTANCE,
        }
        obs = self._obs()
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = self._elapsed >= self.max_episode_steps
        if truncated.any():
            info["final_obs"] = obs.copy()
            self._reset_rows(np.flatnonzero(truncated))
            obs = self._obs()
        return obs, reward, terminated, truncated, info

    def close(self, **kwargs):
        self.batch = None


def make_vec(num_envs: int = 1, max_episode_steps: int | None = None, **kwargs) -> ReacherVecEnv:
    return ReacherVecEnv(num_envs, max_episode_steps=max_episode_steps, **kwargs)


REGISTRATIONS = [
    dict(
        id=ENV_ID,
        entry_point="hrirobust.envs.reacher:ReacherEnv",
        vector_entry_point="hrirobust.envs.reacher:make_vec",
        max_episode_steps=EPISODE_STEPS,
    )
]
