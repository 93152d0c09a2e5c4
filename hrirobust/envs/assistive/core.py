"""Two-agent batched task base: a same-step-autoreset vector env and its single-env view.

A task subclasses `TwoAgentVecEnv` and implements `_reset_rows(rows)` and `_advance(a_robot,
a_human) -> StepOut` over all N envs at once. The base class owns the gymnasium plumbing:
`Dict` spaces keyed "robot"/"human", action clipping, the reward as the sum of named terms,
time limits and same-step autoreset (`info["final_obs"]` holds {agent: (N, dim)} last
observations of episodes that ended). `TwoAgentEnv` is the plain `gymnasium.Env` over one row,
for `gymnasium.make`.

`MujocoTask` adds what the MuJoCo tasks share: N `MjData` of one scene, joint-position servos
driven by joint-angle deltas (REFERENCE.md: actions clipped to [-1, 1] and scaled by 0.05 rad
per step, the servo target then held for 5 control sub-steps of 0.02 s, i.e. 0.1 s and 10
MuJoCo steps of 0.01 s), contact-force sums between named geom groups, and rendering.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

from hrirobust.envs.physics import BatchStepper

ASSETS = Path(__file__).parent / "assets"
AGENTS = ("robot", "human")
ACTION_SCALE = 0.05
"""Joint-angle delta (rad) of a full action (REFERENCE.md)."""
CONTROL_DT = 0.1
"""Seconds per env step: 5 control sub-steps of 0.02 s."""


@dataclasses.dataclass
class StepOut:
    obs: dict[str, np.ndarray]
    """{agent: (N, dim)} observations after the step."""
    terms: dict[str, np.ndarray]
    """Named reward terms, (N,) each; the reward is their sum."""
    features: np.ndarray
    """(N, n_features) float32."""
    success: np.ndarray
    """(N,) bool: the episode's success so far (an episode's success is its last step's value)."""
    extra: dict[str, np.ndarray]
    """Other per-step info: counts, privileged human parameters, ..."""


class TwoAgentVecEnv(gym.vector.VectorEnv):
    """N copies of a two-agent task stepped together; same-step autoreset."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}
    feature_names: tuple[str, ...] = ()
    feature_tags: tuple[str, ...] = ()
    reward_terms: tuple[str, ...] = ()
    default_episode_steps = 200
    obs_dims: dict[str, int] = {}
    act_dims: dict[str, int] = {}
    contact_obs: dict[str, tuple[int, ...]] = {"robot": (-1,), "human": (-1,)}
    """Observation elements that are contact forces or flags: zero until something touches."""

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, autoreset: bool = True,
                 render_mode: str | None = None):
        self.num_envs = int(num_envs)
        if self.num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        self.max_episode_steps = int(max_episode_steps or self.default_episode_steps)
        self.autoreset = autoreset
        self.render_mode = render_mode
        self.single_observation_space = gym.spaces.Dict(
            {a: gym.spaces.Box(-np.inf, np.inf, (self.obs_dims[a],), np.float64) for a in AGENTS})
        self.single_action_space = gym.spaces.Dict(
            {a: gym.spaces.Box(-1.0, 1.0, (self.act_dims[a],), np.float32) for a in AGENTS})
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._np_random = np.random.default_rng()
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._obs: dict[str, np.ndarray] | None = None

    # -- for subclasses --
    def _reset_rows(self, rows: np.ndarray) -> None:
        raise NotImplementedError

    def _observe(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _advance(self, a_robot: np.ndarray, a_human: np.ndarray) -> StepOut:
        raise NotImplementedError

    # -- gymnasium API --
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._np_random = np.random.default_rng(seed)
        rows = np.arange(self.num_envs)
        self._reset_rows(rows)
        self._elapsed[:] = 0
        self._obs = self._observe()
        return {k: v.copy() for k, v in self._obs.items()}, self._reset_info()

    def _reset_info(self) -> dict:
        return {}

    def step(self, actions):
        a_r = np.clip(np.asarray(actions["robot"], dtype=np.float64).reshape(self.num_envs, -1), -1.0, 1.0)
        a_h = np.clip(np.asarray(actions["human"], dtype=np.float64).reshape(self.num_envs, -1), -1.0, 1.0)
        out = self._advance(a_r, a_h)
        reward = np.sum([out.terms[k] for k in self.reward_terms], axis=0)
        self._elapsed += 1
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = (self._elapsed >= self.max_episode_steps) if self.autoreset else terminated.copy()
        info = {"reward_terms": out.terms, "features": out.features, "success": out.success, **out.extra}
        obs = out.obs
        if truncated.any():
            info["final_obs"] = {k: v.copy() for k, v in obs.items()}
            rows = np.flatnonzero(truncated)
            self._reset_rows(rows)
            self._elapsed[rows] = 0
            obs = self._observe()
        self._obs = obs
        return {k: v.copy() for k, v in obs.items()}, reward, terminated, truncated, info

    def render(self):
        return self.render_frame(0)

    def render_frame(self, row: int = 0, width: int = 480, height: int = 360) -> np.ndarray:
        raise NotImplementedError


class TwoAgentEnv(gym.Env):
    """One env of a `TwoAgentVecEnv` class, for `gymnasium.make` (time limit: gymnasium's TimeLimit)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(1 / CONTROL_DT)}
    vec_cls: type[TwoAgentVecEnv] = TwoAgentVecEnv

    def __init__(self, render_mode: str | None = None, **kwargs):
        self.vec = self.vec_cls(1, autoreset=False, render_mode=render_mode, **kwargs)
        self.render_mode = render_mode
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space
        self.feature_names = self.vec.feature_names
        self.feature_tags = self.vec.feature_tags
        self.reward_terms = self.vec.reward_terms

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = reset_vec_of_one(self, seed, options)
        return {k: v[0] for k, v in obs.items()}, _row(info)

    def step(self, action):
        act = {k: np.asarray(v)[None] for k, v in action.items()}
        obs, rew, term, trunc, info = self.vec.step(act)
        info = _row(info)
        info.update(info.pop("reward_terms"))
        info["reward_terms"] = {k: info[k] for k in self.reward_terms}
        return {k: v[0] for k, v in obs.items()}, float(rew[0]), bool(term[0]), bool(trunc[0]), info

    def render(self):
        return self.vec.render_frame(0)

    def close(self):
        self.vec.close()


def reset_vec_of_one(env: gym.Env, seed: int | None, options: dict | None):
    """Reset a single env's one-row vector env `env.vec`: with the caller's seed, else (first
    reset only) a seed drawn from the env's own `np_random`, so unseeded envs differ and later
    resets continue the vector env's stream."""
    gym.Env.reset(env, seed=seed)
    if seed is None and not getattr(env, "_seeded", False):
        seed = int(env.np_random.integers(2**31))
    env._seeded = True
    return env.vec.reset(seed=seed, options=options)


def _row(info: dict) -> dict:
    out = {}
    for k, v in info.items():
        if isinstance(v, dict):
            out[k] = {kk: _scalar(vv[0]) for kk, vv in v.items()}
        else:
            out[k] = _scalar(np.asarray(v)[0])
    return out


def _scalar(x):
    x = np.asarray(x)
    return x.item() if x.ndim == 0 else x


class MujocoTask(TwoAgentVecEnv):
    """N `MjData` of one scene; joint-delta servo control of the robot's and the human's joints."""

    scene = ""
    robot_joints = tuple(f"robot_j{i}" for i in range(1, 8))
    human_joints: tuple[str, ...] = ()
    substeps = 10

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, autoreset: bool = True,
                 render_mode: str | None = None, physics_threads: int | None = None):
        self.model = mujoco.MjModel.from_xml_path(str(ASSETS / self.scene))
        m = self.model
        self.substeps = int(round(CONTROL_DT / m.opt.timestep))
        self.datas = [mujoco.MjData(m) for _ in range(int(num_envs))]
        self._stepper = BatchStepper(m, self.datas, physics_threads)
        self.home = m.key("home").id
        joint_act = {m.jnt_qposadr[m.actuator_trnid[i, 0]]: i for i in range(m.nu)}
        self.r_qadr = np.array([m.joint(n).qposadr[0] for n in self.robot_joints])
        self.h_qadr = np.array([m.joint(n).qposadr[0] for n in self.human_joints])
        self.r_act = np.array([joint_act[a] for a in self.r_qadr])
        self.h_act = np.array([joint_act[a] for a in self.h_qadr])
        self.ctrl_lo, self.ctrl_hi = m.actuator_ctrlrange.T.copy()
        self.ctrl = np.zeros((int(num_envs), m.nu))  # (N, nu) servo targets
        bodies = lambda names: np.array([m.body(n).id for n in names])  # noqa: E731
        self.human_bodies = bodies(["torso", "head", "right_pecs", "right_upper_arm", "right_forearm", "right_hand"])
        self.robot_bodies = np.array([b for b in range(m.nbody) if m.body(b).name.startswith("robot_")] + [m.body("tool").id])
        self.geom_is_human = np.isin(m.geom_bodyid, self.human_bodies) & (m.geom_contype > 0)
        self.geom_is_robot = np.isin(m.geom_bodyid, self.robot_bodies) & (m.geom_contype > 0)
        self.geom_is_tool = (m.geom_bodyid == m.body("tool").id) & (m.geom_contype > 0)
        self.tool_site = m.site("tool_tip").id
        self.tool_body = m.body("tool").id
        self._renderer = None
        super().__init__(num_envs, max_episode_steps, autoreset, render_mode)

    def _reset_physics(self, i: int, r_noise: float, h_noise: float) -> None:
        """Home keyframe plus uniform joint noise on the robot and the human's controlled joints."""
        m, d, rng = self.model, self.datas[i], self._np_random
        mujoco.mj_resetDataKeyframe(m, d, self.home)
        d.qpos[self.r_qadr] += rng.uniform(-r_noise, r_noise, len(self.r_qadr))
        d.qpos[self.h_qadr] += rng.uniform(-h_noise, h_noise, len(self.h_qadr))
        lo, hi = m.jnt_range[m.actuator_trnid[:, 0]].T
        qa = m.jnt_qposadr[m.actuator_trnid[:, 0]]
        d.qpos[qa] = np.clip(d.qpos[qa], lo, hi)
        d.ctrl[:] = d.qpos[qa]
        self.ctrl[i] = d.ctrl
        mujoco.mj_forward(m, d)

    def _apply_and_step(self, a_robot: np.ndarray, a_human: np.ndarray) -> None:
        """Move the servo targets by the scaled actions and simulate one control step (0.1 s)."""
        c = self.ctrl
        c[:, self.r_act] += ACTION_SCALE * a_robot
        if len(self.h_act):
            c[:, self.h_act] += ACTION_SCALE * a_human
        np.clip(c, self.ctrl_lo, self.ctrl_hi, out=c)
        self._stepper.step(c, self.substeps)

    def contact_forces(self, d: mujoco.MjData, group_a: np.ndarray, group_b: np.ndarray):
        """Normal forces (k,), positions (k, 3) and geom pairs (k, 2) of contacts between two geom groups."""
        n = d.ncon
        if n == 0:
            return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 2), dtype=np.int64)
        g = d.contact.geom[:n]
        sel = (group_a[g[:, 0]] & group_b[g[:, 1]]) | (group_b[g[:, 0]] & group_a[g[:, 1]])
        idx = np.flatnonzero(sel)
        f = np.zeros(len(idx))
        f6 = np.zeros(6)
        for j, c in enumerate(idx):
            mujoco.mj_contactForce(self.model, d, int(c), f6)
            f[j] = f6[0]
        return f, d.contact.pos[idx].copy(), g[idx].copy()

    def render_frame(self, row: int = 0, width: int = 480, height: int = 360) -> np.ndarray:
        os.environ.setdefault("MUJOCO_GL", "egl")
        if self._renderer is None or (self._renderer.width, self._renderer.height) != (width, height):
            self._renderer = mujoco.Renderer(self.model, height, width)
            self._camera = mujoco.MjvCamera()
            self._camera.lookat[:] = (0.1, -0.2, 0.8)
            self._camera.distance, self._camera.azimuth, self._camera.elevation = 1.9, 150.0, -20.0
            self._vopt = mujoco.MjvOption()
            self._vopt.geomgroup[:] = (1, 1, 1, 1, 0, 0)  # visual (2) and collision (3) primitives
        self._renderer.update_scene(self.datas[row], camera=self._camera, scene_option=self._vopt)
        return self._renderer.render().copy()

    def close(self, **kwargs):
        self._stepper.close()
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
