"""`hrirobust/Feeding-v0`: the arm brings a spoon with 8 food particles to the person's mouth.

The particles (spheres of radius 0.005 m, free bodies) start in the spoon's bowl. Each step, from
MuJoCo state and contacts (Assistive Gym's rules, Erickson et al. 2020):

* delivered: a particle within 0.03 m of the mouth scores +20 and leaves the scene;
* spilled: a particle more than 0.1 m from the spoon scores -5 and leaves the scene;
* hit: a particle still in play that touches the person costs -1, once per particle.

A particle that leaves is parked on the floor far from the scene (so it no longer interacts).
Success: at least 75% of the particles delivered. The person moves their head (3 joints,
`head_x/y/z`); the arm stays at rest.

Reward terms (their sum is the reward), with weights w from `reward_weights` (`WEIGHTS`, or a
mapping overriding them): distance -w |mouth - spoon| (1), action -w |a_robot| (0.01), food
w (+20 per particle delivered, -5 per particle spilled) (1), and the preference terms velocity
-w |spoon velocity| (0.25), force_nontarget -w (robot force on the person - spoon force on the
person) (0.01), high_force -w spoon force when it is 10 N or more (0.05), food_hit -w per particle
hitting the person (1), food_velocity -w (sum of the speeds of particles entering the mouth) (1);
human_action -c_p |a_human|^2 (thesis eq. 5.3, on the human's action as the policy outputs it,
clipped to [-1, 1]; c_p = `human_action_penalty`).

Observations. Robot (25): spoon position (3), spoon orientation (4), spoon - mouth (3), 7 joint
angles, head centre position (3), head orientation (4), robot force on the person (1). Human (10):
3 head joint angles, spoon position (3), spoon - mouth (3), robot force on the person (1). Hidden
parameters (`reset` and step `info`): `human_action_penalty`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hrirobust.envs.assistive.core import (
    CONTROL_DT,
    MujocoTask,
    StepOut,
    TwoAgentEnv,
    resolve_weights,
)

N_FOOD = 8
MOUTH_RADIUS = 0.03
SPILL_DISTANCE = 0.1
FORCE_LIMIT = 10.0
PARK = np.array([50.0, 50.0, 0.005])
# particle spots in the tool body's frame: a 2 x 4 grid on the bowl
_SPOTS = np.array([[0.0085, y, z] for y in (-0.007, 0.007) for z in (0.132, 0.144, 0.156, 0.168)])

WEIGHTS = {"distance": 1.0, "action": 0.01, "food": 1.0, "velocity": 0.25, "force_nontarget": 0.01,
           "high_force": 0.05, "food_hit": 1.0, "food_velocity": 1.0}

HUMAN_JOINTS = ("head_x", "head_y", "head_z")
REWARD_TERMS = ("reward_distance", "reward_action", "reward_food", "reward_velocity", "reward_force_nontarget",
                "reward_high_force", "reward_food_hit", "reward_food_velocity", "reward_human_action")


def _xyz(name):
    return tuple(f"{name}_{c}" for c in "xyz")


FEATURES = (
    [(n, "causal") for n in _xyz("spoon_minus_target")]
    + [("spoon_force_on_human", "causal")]
    + [(f"action_{i}", "causal") for i in range(7)]
    + [("foods_in_mouth", "causal"), ("foods_on_floor", "causal"), ("foods_hit_human", "causal"),
       ("sum_food_mouth_vel", "causal")]
    + [(n, "causal") for n in _xyz("prev_spoon_pos")]
    + [("robot_force_on_human", "causal")]
    + [(n, "distractor") for n in _xyz("spoon_pos")]
    + [(f"spoon_orient_{c}", "distractor") for c in "wxyz"]
    + [(f"robot_joint_{i}", "distractor") for i in range(7)]
    + [(n, "distractor") for n in _xyz("head_pos")]
    + [(f"head_orient_{c}", "distractor") for c in "wxyz"]
)


class FeedingVecEnv(MujocoTask):
    """Batched feeding (see the module docstring)."""

    scene = "scene_feeding.xml"
    human_joints = HUMAN_JOINTS
    feature_names = tuple(n for n, _ in FEATURES)
    feature_tags = tuple(t for _, t in FEATURES)
    reward_terms = REWARD_TERMS
    force_keys = ("force_on_human", "spoon_force")
    human_pose_dim = 3
    human_pose_scale = 0.01
    contact_pairs = {  # in this order: `_advance` reads the first two totals by position
        "robot_human": ("subtree:robot_base", "subtree:torso"),
        "spoon_human": ("body:tool", "subtree:torso"),
        "food_human": (tuple(f"body:food{k}" for k in range(N_FOOD)), "subtree:torso", 1),  # slot k: food k
    }

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, autoreset: bool = True,
                 render_mode: str | None = None, human_action_penalty: float = 0.0, robot_noise: float = 0.03,
                 human_noise: float = 0.1, success_fraction: float = 0.75,
                 reward_weights: str | dict | None = None, physics_threads: int | None = None):
        self.c_p = float(human_action_penalty)
        self.weights = resolve_weights(reward_weights, WEIGHTS, {"default": WEIGHTS})
        self.robot_noise, self.human_noise = float(robot_noise), float(human_noise)
        self.success_fraction = float(success_fraction)
        self.obs_dims = {"robot": 25, "human": 10}
        self.act_dims = {"robot": 7, "human": 3}
        super().__init__(num_envs, max_episode_steps, autoreset, render_mode, physics_threads)
        m, n = self.model, self.num_envs
        self.food_bodies = np.array([m.body(f"food{k}").id for k in range(N_FOOD)])
        self.food_qadr = np.array([m.joint(f"food{k}").qposadr[0] for k in range(N_FOOD)])
        self.food_dadr = np.array([m.joint(f"food{k}").dofadr[0] for k in range(N_FOOD)])
        self.geom_food = np.full(m.ngeom, -1)
        for k, b in enumerate(self.food_bodies):
            self.geom_food[m.geom_bodyid == b] = k
        self.geom_is_food = self.geom_food >= 0
        self.mouth_site = m.site("mouth").id
        self.head_body = m.body("head").id
        self.head_site = m.site("head_center").id
        self.status = np.zeros((n, N_FOOD), dtype=np.int64)  # 0 in play, 1 delivered, 2 spilled
        self.hit = np.zeros((n, N_FOOD), dtype=bool)
        self.force_on_human = np.zeros(n)
        self.spoon_force = np.zeros(n)
        self.prev_spoon = np.zeros((n, 3))

    def _reset_rows(self, rows: np.ndarray) -> None:
        m = self.model
        for i in rows:
            i = int(i)
            self._reset_physics(i, self.robot_noise, self.human_noise)
            d = self.datas[i]
            R, p = d.xmat[self.tool_body].reshape(3, 3), d.xpos[self.tool_body]
            spots = _SPOTS + self._np_random.uniform(-0.001, 0.001, _SPOTS.shape) * [0, 1, 1]
            for k, a in enumerate(self.food_qadr):
                d.qpos[a:a + 3] = p + R @ spots[k]
                d.qpos[a + 3:a + 7] = (1, 0, 0, 0)
            mujoco.mj_forward(m, d)
        self.status[rows] = 0
        self.hit[rows] = False
        self.force_on_human[rows] = 0.0
        self.spoon_force[rows] = 0.0
        self._read_state()
        self.prev_spoon[rows] = self.spoon[rows]

    def _read_state(self) -> None:
        physics = self._stepper
        physics.sync()  # envs changed through datas[i] (resets)
        site_xpos, xquat = physics.view("site_xpos"), physics.view("xquat")
        self.qpos = physics.qpos.copy()
        self.spoon = site_xpos[:, self.tool_site].copy()
        self.spoon_quat = xquat[:, self.tool_body].copy()
        self.mouth = site_xpos[:, self.mouth_site].copy()
        self.head_pos = site_xpos[:, self.head_site].copy()
        self.head_quat = xquat[:, self.head_body].copy()
        self.food = physics.view("xpos")[:, self.food_bodies]  # (N, 8, 3)
        self.food_vel = physics.qvel[:, self.food_dadr[:, None] + np.arange(3)]  # (N, 8, 3)

    def _observe(self) -> dict[str, np.ndarray]:
        diff = self.spoon - self.mouth
        robot = [self.spoon, self.spoon_quat, diff, self.qpos[:, self.r_qadr], self.head_pos, self.head_quat,
                 self.force_on_human[:, None]]
        human = [self.qpos[:, self.h_qadr], self.spoon, diff, self.force_on_human[:, None]]
        return {"robot": np.concatenate(robot, 1), "human": np.concatenate(human, 1)}

    def _advance(self, a_robot: np.ndarray, a_human: np.ndarray) -> StepOut:
        prev_spoon = self.prev_spoon.copy()
        self._apply_and_step(a_robot, a_human)
        self._read_state()
        active = self.status == 0
        d_mouth = np.linalg.norm(self.food - self.mouth[:, None], axis=2)
        d_spoon = np.linalg.norm(self.food - self.spoon[:, None], axis=2)
        delivered = active & (d_mouth < MOUTH_RADIUS)
        spilled = active & ~delivered & (d_spoon > SPILL_DISTANCE)
        c = self.contact_sensors.read(self._stepper)  # contact sensors of all envs, no loop over envs
        self.force_on_human, self.spoon_force = c.totals[:, 0], c.totals[:, 1]  # contact_pairs order
        touching = c.valid("food_human")[:, :N_FOOD]  # (N, 8): food k touches the person
        hit_now = active & ~delivered & ~self.hit & touching
        self.hit |= hit_now
        speed = np.linalg.norm(self.food_vel, axis=2)
        self.status[delivered] = 1
        self.status[spilled] = 2
        gone = delivered | spilled
        if gone.any():
            for i, k in zip(*np.nonzero(gone)):
                d, a = self.datas[i], self.food_qadr[k]
                d.qpos[a:a + 3] = PARK + (0.05 * k, 0.05 * i, 0.0)
                d.qpos[a + 3:a + 7] = (1, 0, 0, 0)
                d.qvel[self.food_dadr[k]:self.food_dadr[k] + 6] = 0.0
        n_del, n_spill, n_hit = delivered.sum(1), spilled.sum(1), hit_now.sum(1)
        mouth_vel = (speed * delivered).sum(1)
        diff = self.spoon - self.mouth
        vel = np.linalg.norm(self.spoon - prev_spoon, axis=1) / CONTROL_DT
        f_s, w = self.spoon_force, self.weights
        dist = np.linalg.norm(diff, axis=1)
        terms = {
            "reward_distance": -w["distance"] * dist,
            "reward_action": -w["action"] * np.linalg.norm(a_robot, axis=1),
            "reward_food": w["food"] * (20.0 * n_del - 5.0 * n_spill),
            "reward_velocity": -w["velocity"] * vel,
            "reward_force_nontarget": -w["force_nontarget"] * np.maximum(self.force_on_human - f_s, 0.0),
            "reward_high_force": -w["high_force"] * f_s * (f_s >= FORCE_LIMIT),
            "reward_food_hit": -w["food_hit"] * n_hit,
            "reward_food_velocity": -w["food_velocity"] * mouth_vel,
            "reward_human_action": -self.c_p * np.square(a_human).sum(1),
        }
        features = np.concatenate([
            diff, f_s[:, None], a_robot, n_del[:, None], n_spill[:, None], n_hit[:, None], mouth_vel[:, None],
            prev_spoon, self.force_on_human[:, None], self.spoon, self.spoon_quat, self.qpos[:, self.r_qadr],
            self.head_pos, self.head_quat], 1).astype(np.float32)
        self.prev_spoon = self.spoon.copy()
        total_del = (self.status == 1).sum(1)
        extra = {
            "delivered": total_del, "spilled": (self.status == 2).sum(1), "hit_human": self.hit.sum(1),
            "force_on_human": self.force_on_human.copy(), "spoon_force": f_s.copy(), "distance": dist,
        }
        return StepOut(self._observe(), terms, features, total_del >= self.success_fraction * N_FOOD, extra)

    def human_pose(self) -> np.ndarray:
        """(N, 3) the head centre's position."""
        return self.head_pos.copy()

    def hidden_params(self) -> dict[str, np.ndarray]:
        return {"human_action_penalty": np.full(self.num_envs, self.c_p)}


class FeedingEnv(TwoAgentEnv):
    vec_cls = FeedingVecEnv
