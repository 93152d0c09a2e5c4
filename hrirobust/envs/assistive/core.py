"""Two-agent batched task base: a same-step-autoreset vector env and its single-env view.

A task subclasses `TwoAgentVecEnv` and implements `_reset_rows(rows)`, `_observe()`,
`_advance(a_robot, a_human) -> StepOut` over all N envs at once, and `hidden_params()`. The base
class owns the gymnasium plumbing: `Dict` spaces keyed "robot"/"human", action clipping, the
reward as the sum of named terms, time limits and same-step autoreset. `TwoAgentEnv` is the plain
`gymnasium.Env` over one row, for `gymnasium.make`.

Info. `reset` returns the hidden parameters of the new episodes (`hidden_params()`: itch
position, c_p, alpha_H, ...). Each step's `info` describes the step just taken, in every row
(hrirobust's vector-env contract, `hrirobust.rl.vec`): reward terms, features, success and the
hidden parameters of the episode that step belonged to. Where episodes ended and were reset in
the same step, `info["final_obs"]` holds {agent: (N, dim)} last observations and
`info["reset_params"]` the hidden parameters of the episodes the returned observations begin
(all rows; rows that were not reset repeat their current parameters). Gymnasium's own
`SyncVectorEnv` does it the other way round (the reset rows' `info` is the new episode's, the
finished step's goes to `info["final_info"]`); here consumers read features and success of the
last step of an episode where they read every other step's. Without autoreset (the single envs)
an env truncates at its own `max_episode_steps` and stays there until `reset`.

The human's action as a robot can see it (thesis §5.3, footnote: "the change in the person's
Cartesian pose, which can be tracked externally", not their joint command or force). A task with
`human_pose_dim > 0` gives `human_pose()` (N, human_pose_dim), the person's tracked points, and
every step's `info["human_pose_change"]`, the change of those points over the step just taken
(in metres; where an episode ended, over its last step); `human_pose_scale` is a typical
per-step change, the unit PALM's window records it in.

`MujocoTask` adds what the MuJoCo tasks share: N `MjData` of one scene, joint-position servos,
contact-force sums between named geom groups, and rendering. Control follows Assistive Gym
(Erickson et al. 2020, `AssistiveEnv.take_step`): actions are clipped to [-1, 1] and each step
sets every joint's servo target from the joint's *measured* angle, target = q + 0.05 a, held for
the step's 0.1 s (10 MuJoCo steps of 0.01 s). Targets are not accumulated: with zero action the
target is where the joint is, so pressing into the person does not wind force up (the servo gains
in `assets/` are discussed in docs/assistive.md). A static partner (`hold_still`) keeps the
targets of its reset posture instead, as Assistive Gym's non-controllable humans do.
"""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

from hrirobust.core.config import preset as lookup_preset
from hrirobust.core.errors import UsageError
from hrirobust.envs.physics import BatchStepper, ContactSensors, contact_forces

ASSETS = Path(__file__).parent / "assets"
AGENTS = ("robot", "human")
ACTION_SCALE = 0.05
"""Servo target offset (rad) from the measured joint angle of a full action."""
CONTROL_DT = 0.1
"""Seconds per env step: 5 control sub-steps of 0.02 s."""


def resolve_weights(given, defaults: dict[str, float], presets: dict[str, dict[str, float]]) -> dict[str, float]:
    """A task's reward weights from its `reward_weights` argument: None (the defaults), a preset
    name (a preset overrides some defaults, `core.config.preset`), or {term: weight} overriding
    the defaults. Unknown names are usage errors."""
    if given is None:
        return dict(defaults)
    if isinstance(given, str):
        return {**defaults, **lookup_preset(presets, given, "reward_weights", "; or give a mapping {term: weight}")}
    if not isinstance(given, dict):
        raise UsageError(f"reward_weights must be a preset name or a mapping, not {given!r}")
    unknown = [k for k in given if k not in defaults]
    if unknown:
        raise UsageError(f"reward_weights: unknown term {unknown[0]!r}; terms: {', '.join(defaults)}")
    return {**defaults, **{k: float(v) for k, v in given.items()}}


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
    """Other per-step info: counts, forces, distances, ... (hidden parameters come from
    `hidden_params()`)."""
    reward: np.ndarray | None = None
    """(N,) the sum of the terms where the task computed it, bit for bit `sum_terms`'s (the terms
    as the rows of one (terms, N) array `t` in `reward_terms` order: `np.add.reduce(t, 0)`),
    else None and the base class adds them."""


def clip_unit(a: np.ndarray) -> np.ndarray:
    """A new array of `a` clipped to [-1, 1]: `np.clip(a, -1, 1)`'s values with two ufunc calls
    (np.clip's Python layer costs more than the clipping at these sizes)."""
    out = np.minimum(a, 1.0)
    return np.maximum(out, -1.0, out=out)


def sum_terms(terms: dict[str, np.ndarray], names: tuple[str, ...]) -> np.ndarray:
    """`np.sum([terms[k] for k in names], axis=0)` of (N,) float terms, bit for bit, without
    stacking them first: for N > 1 numpy adds the rows in order, as here; for N = 1 it sums the
    one column pairwise, so that case (the single envs) stays with np.sum."""
    if len(names) < 2 or len(terms[names[0]]) == 1:
        return np.sum([terms[k] for k in names], axis=0)
    total = terms[names[0]] + terms[names[1]]
    for k in names[2:]:
        total += terms[k]
    return total


def norm_rows(x: np.ndarray, axis: int = -1, out: np.ndarray | None = None) -> np.ndarray:
    """`np.linalg.norm(x, axis=axis)` of a real array, the same computation without its checks."""
    return np.sqrt(np.add.reduce(x * x, axis=axis), out=out)


def span(idx: np.ndarray) -> slice | np.ndarray:
    """A slice for indices that are a contiguous increasing run (basic indexing, cheaper than
    a gather), else the indices."""
    idx = np.asarray(idx)
    if idx.ndim == 1 and len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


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
    force_keys: tuple[str, ...] = ()
    """Step `info` keys holding (N,) contact forces in newtons (contact flags where the task has
    no forces), which two-agent rollouts record."""
    human_pose_dim: int = 0
    """Size of `human_pose()` (0: the task tracks no pose of the person)."""
    human_pose_scale: float = 1.0
    """A typical per-step change of `human_pose()` in metres (see the module docstring)."""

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
        self.row_params = None
        """Optional per-row hidden parameters: a callable `rows -> {name: (len(rows),) array}` that
        `_reset_rows` consults for every episode it starts (names as the task's fixed-parameter
        kwargs: alpha_h / k_h, itch_s / itch_theta, and human_action_penalty); a population mixture
        (`hrirobust.humans.mixture`) draws a member per row and episode through it."""

    # -- for subclasses --
    def _reset_rows(self, rows: np.ndarray) -> None:
        raise NotImplementedError

    def _observe(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _advance(self, a_robot: np.ndarray, a_human: np.ndarray) -> StepOut:
        raise NotImplementedError

    def _row_params(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """The `row_params` hook's parameters for `rows` ({} without a hook)."""
        if self.row_params is None:
            return {}
        return {k: np.asarray(v, dtype=np.float64) for k, v in self.row_params(np.asarray(rows)).items()}

    def hidden_params(self) -> dict[str, np.ndarray]:
        """{name: (N, ...)} the hidden parameters of each row's current episode (what the human
        knows and the robot must infer): itch position, c_p, alpha_H, ..."""
        return {}

    def human_pose(self) -> np.ndarray:
        """(N, human_pose_dim) the person's tracked points now (a copy), in metres."""
        raise NotImplementedError(f"{type(self).__name__} tracks no pose of the person")

    def hold_still(self, agent: str) -> None:
        """Make `agent` a static partner that holds its reset posture (it is sent zero actions).
        Servo tasks keep its reset targets; a task without servos (the 2-D reacher) has nothing
        to hold, a zero action already leaves the agent where it is."""

    # -- gymnasium API --
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._np_random = np.random.default_rng(seed)
        rows = np.arange(self.num_envs)
        self._reset_rows(rows)
        self._elapsed[:] = 0
        self._obs = self._observe()
        if self.human_pose_dim:
            self._pose = self.human_pose()
        return {k: v.copy() for k, v in self._obs.items()}, self.hidden_params()

    def step(self, actions):
        n = self.num_envs
        a_r = clip_unit(np.asarray(actions["robot"], dtype=np.float64).reshape(n, -1))
        a_h = clip_unit(np.asarray(actions["human"], dtype=np.float64).reshape(n, -1))
        out = self._advance(a_r, a_h)
        reward = sum_terms(out.terms, self.reward_terms) if out.reward is None else out.reward
        self._elapsed += 1
        terminated = np.zeros(n, dtype=bool)
        truncated = self._elapsed >= self.max_episode_steps
        info = {"reward_terms": out.terms, "features": out.features, "success": out.success, **out.extra,
                **self.hidden_params()}
        if self.human_pose_dim:
            pose = self.human_pose()
            info["human_pose_change"] = pose - self._pose
            self._pose = pose
        # `_observe` returns new arrays and nothing keeps them: the caller gets them without copies
        obs = out.obs
        if self.autoreset and np.count_nonzero(truncated):
            info["final_obs"] = obs
            rows = np.flatnonzero(truncated)
            self._reset_rows(rows)
            self._elapsed[rows] = 0
            obs = self._observe()
            info["reset_params"] = self.hidden_params()
            if self.human_pose_dim:
                self._pose[rows] = self.human_pose()[rows]
        self._obs = obs
        return dict(obs), reward, terminated, truncated, info

    def render(self):
        return self.render_frame(0)

    def render_frame(self, row: int = 0, width: int = 480, height: int = 360) -> np.ndarray:
        raise NotImplementedError


class TwoAgentEnv(gym.Env):
    """One env of a `TwoAgentVecEnv` class, for `gymnasium.make`. It truncates at its own
    `max_episode_steps` (a population member's episode length), gymnasium's TimeLimit at the
    registration's."""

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


_private = threading.local()


def private_scene(scene: str, build):
    """What `build(model, data)` returns for a private `MjModel` / `MjData` of `ASSETS/scene` at its
    home keyframe (forward-computed): computed once per process, thread and `build`, for the
    controllers and searches that run their own kinematics (`itch_expert`, `itch_posture`)."""
    cache = _private.__dict__.setdefault("scenes", {})
    key = (scene, build)
    if key not in cache:
        m = mujoco.MjSpec.from_file(str(ASSETS / scene)).compile()
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
        mujoco.mj_forward(m, d)
        cache[key] = build(m, d)
    return cache[key]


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


def _set_targets(c: np.ndarray, act, q: np.ndarray, a: np.ndarray) -> None:
    """c[:, act] = q + ACTION_SCALE * a, in place where `act` is a slice."""
    if isinstance(act, slice):
        np.add(q, ACTION_SCALE * a, out=c[:, act])
    else:
        c[:, act] = q + ACTION_SCALE * a


class MujocoTask(TwoAgentVecEnv):
    """N `MjData` of one scene; servo targets of the robot's and the human's joints set from their
    measured angles each step (see the module docstring)."""

    scene = ""
    robot_joints = tuple(f"robot_j{i}" for i in range(1, 8))
    human_joints: tuple[str, ...] = ()
    contact_pairs: dict[str, tuple[str, str | None]] = {}
    """Contact sensors, read for all envs by `self.contact_sensors.read(self._stepper)` (`ContactSensors`)."""

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, autoreset: bool = True,
                 render_mode: str | None = None, physics_threads: int | None = None):
        spec = mujoco.MjSpec.from_file(str(ASSETS / self.scene))
        self.contact_sensors = ContactSensors(self.contact_pairs)
        self.contact_sensors.add_to(spec)  # sensors only read contacts: the physics is unchanged
        self.model = spec.compile()
        m = self.model
        self.substeps = int(round(CONTROL_DT / m.opt.timestep))
        # MuJoCo's batch API: one call steps every env; datas[i] is env i's MjData, copied on access
        self._stepper = BatchStepper(m, int(num_envs), physics_threads)
        self.datas = self._stepper.datas
        self.home = m.key("home").id
        joint_act = {m.jnt_qposadr[m.actuator_trnid[i, 0]]: i for i in range(m.nu)}
        self.r_qadr = np.array([m.joint(n).qposadr[0] for n in self.robot_joints])
        self.h_qadr = np.array([m.joint(n).qposadr[0] for n in self.human_joints])
        self.r_act = np.array([joint_act[a] for a in self.r_qadr])
        self.h_act = np.array([joint_act[a] for a in self.h_qadr])
        # the same indices as slices where they are runs, for the per-step reads and writes
        self._r_q, self._h_q, self._r_act, self._h_act = (span(i) for i in (self.r_qadr, self.h_qadr,
                                                                            self.r_act, self.h_act))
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
        self.static_agents: set[str] = set()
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

    def human_pose(self) -> np.ndarray:
        """(N, human_pose_dim) the person's tracked points now (a copy), in metres."""
        raise NotImplementedError(f"{type(self).__name__} tracks no pose of the person")

    def hold_still(self, agent: str) -> None:
        if agent not in AGENTS:
            raise ValueError(f"agent {agent!r} is not one of {AGENTS}")
        self.static_agents.add(agent)

    def _apply_and_step(self, a_robot: np.ndarray, a_human: np.ndarray) -> None:
        """Set the servo targets to the measured joint angles plus the scaled actions (a static
        agent keeps its reset targets) and simulate one control step (0.1 s)."""
        c = self.ctrl
        q = self._stepper.qpos  # (N, nq) measured, from the batch
        if "robot" not in self.static_agents:
            _set_targets(c, self._r_act, q[:, self._r_q], a_robot)
        if len(self.h_act) and "human" not in self.static_agents:
            _set_targets(c, self._h_act, q[:, self._h_q], a_human)
        np.maximum(c, self.ctrl_lo, out=c)  # np.clip(c, lo, hi) with lo <= hi
        np.minimum(c, self.ctrl_hi, out=c)
        self._stepper.step(c, self.substeps)

    def contact_forces(self, d: mujoco.MjData, group_a: np.ndarray, group_b: np.ndarray):
        """Normal forces (k,), positions (k, 3) and geom pairs (k, 2) of one env's contacts between two
        geom groups (`datas[i]`; the tasks read all envs at once through `contact_sensors`)."""
        return contact_forces(self.model, d, group_a, group_b)

    def render_frame(self, row: int = 0, width: int = 480, height: int = 360) -> np.ndarray:
        # the GL backend (MUJOCO_GL) is chosen when mujoco is imported: hrirobust.envs sets it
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
