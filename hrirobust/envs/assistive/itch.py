"""`hrirobust/ItchScratching-v0`: a wheelchair-mounted 7-DoF arm with a scratcher and a seated person.

Itch point. It lies on the skin of the right upper arm or forearm capsule, given by `s` in [0, 1]
along the arm from shoulder to wrist (upper arm 0.279 m, forearm 0.257 m, so s < 0.52 is the upper
arm) and `theta` around the limb (0: front at the home posture, -pi/2: the outer, lateral side).
Regions for held-out splits (thesis §5.4, Fig. 5.5): `q1`..`q4`, four equal portions of s from
shoulder to wrist; `itch_mode` "around" samples theta uniformly, "line" puts every itch on the
lateral line (theta = -pi/2), "exposed" samples the half of the limb that faces the robot
(theta in [-0.7 pi, 0.3 pi]: front, lateral and top, not the side against the body or the armrest),
which a robot can reach without the person moving (the static-human envs use it). Fixed
`itch_s`/`itch_theta` give one human of a population.

Scratch (REFERENCE.md): a step scores +5 when the tool touches the skin within 0.025 m of the itch
point, the contact point has moved more than 0.01 m (on the skin, in the limb's frame) since the
last scored scratch, and the tool's force at the target is below 10 N. Success: at least 25
scratches in the episode (`success_scratches`).

Reward terms (their sum is the reward): distance -|target - tool|, action -0.01 |a_robot|,
scratch, and the preference terms velocity -0.25 |tool velocity|, force_nontarget
-0.01 (total robot force on the human - tool force at the target), high_force -0.05 force at the
target when it is 10 N or more; human_action -c_p |0.05 a_human|^2 (thesis eq. 5.3, on the
applied joint-angle delta; c_p = `human_action_penalty`, 0 by default).

Observations. Robot (30): tool position (3), tool orientation quaternion (4), tool - target (3),
target (3), 7 joint angles, shoulder (3), elbow (3), wrist (3), tool force (1);
`robot_observes_target=False` drops the two target entries (24 dims) for the thesis' ch. 5/6
setting where the robot must infer the itch. Human (14): 10 joint angles, tool position (3),
total force on the human (1). Privileged human parameters are in `info` only: `itch_pos`,
`itch_s`, `itch_theta`, `human_action_penalty`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hrirobust.envs.assistive.core import ACTION_SCALE, CONTROL_DT, MujocoTask, StepOut, TwoAgentEnv

UPPER_LEN, UPPER_R = 0.279, 0.043
FORE_LEN, FORE_R = 0.257, 0.033
S_SPLIT = UPPER_LEN / (UPPER_LEN + FORE_LEN)
REGIONS = {"q1": (0.0, 0.25), "q2": (0.25, 0.5), "q3": (0.5, 0.75), "q4": (0.75, 1.0), "all": (0.0, 1.0)}
LATERAL = -np.pi / 2
EXPOSED = (-0.7 * np.pi, 0.3 * np.pi)
ITCH_MODES = ("around", "line", "exposed")
SCRATCH_RADIUS = 0.025
SCRATCH_MOVE = 0.01
FORCE_LIMIT = 10.0
SCRATCH_REWARD = 5.0

HUMAN_JOINTS = ("right_pecs_x", "right_pecs_y", "right_pecs_z", "right_shoulder_x", "right_shoulder_y",
                "right_shoulder_z", "right_elbow", "right_forearm_roll", "right_wrist_x", "right_wrist_y")
REWARD_TERMS = ("reward_distance", "reward_action", "reward_scratch", "reward_velocity",
                "reward_force_nontarget", "reward_high_force", "reward_human_action")


def _xyz(name):
    return tuple(f"{name}_{c}" for c in "xyz")


FEATURES = (
    [(n, "causal") for n in _xyz("tool_pos")]
    + [(n, "causal") for n in _xyz("tool_minus_target")]
    + [("tool_force", "causal")]
    + [(f"action_{i}", "causal") for i in range(7)]
    + [(n, "causal") for n in _xyz("prev_tool_pos")]
    + [("robot_force_on_human", "causal"), ("prev_tool_force", "causal")]
    + [(f"tool_orient_{c}", "distractor") for c in "wxyz"]
    + [(n, "distractor") for n in _xyz("target_pos")]
    + [(f"robot_joint_{i}", "distractor") for i in range(7)]
    + [(n, "distractor") for n in _xyz("shoulder_pos") + _xyz("elbow_pos") + _xyz("wrist_pos")]
    + [("scratched", "indicator")]
)


def itch_local(s: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Limb index (0 upper arm, 1 forearm) and the point in that limb's body frame, for (k,) s, theta."""
    s, theta = np.asarray(s, float), np.asarray(theta, float)
    fore = s >= S_SPLIT
    length = np.where(fore, FORE_LEN, UPPER_LEN)
    radius = np.where(fore, FORE_R, UPPER_R)
    u = np.where(fore, (s - S_SPLIT) / (1 - S_SPLIT), s / S_SPLIT)
    # keep off the hemispherical caps, where "along the limb" stops meaning anything
    z = -np.clip(u, 0.05, 0.95) * length
    return fore.astype(np.int64), np.stack([radius * np.cos(theta), radius * np.sin(theta), z], -1)


class ItchScratchingVecEnv(MujocoTask):
    """Batched itch scratching (see the module docstring)."""

    scene = "scene_itch.xml"
    human_joints = HUMAN_JOINTS
    feature_names = tuple(n for n, _ in FEATURES)
    feature_tags = tuple(t for _, t in FEATURES)
    reward_terms = REWARD_TERMS

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, autoreset: bool = True,
                 render_mode: str | None = None, itch_region: str | list | tuple = "all",
                 itch_mode: str = "around", itch_s: float | None = None, itch_theta: float | None = None,
                 human_action_penalty: float = 0.0, robot_observes_target: bool = True,
                 success_scratches: int = 25, robot_noise: float = 0.05, human_noise: float = 0.05,
                 physics_threads: int | None = None):
        regions = [itch_region] if isinstance(itch_region, str) else list(itch_region)
        bad = [r for r in regions if r not in REGIONS]
        if bad or not regions:
            raise ValueError(f"itch_region {itch_region!r}: use one or more of {', '.join(REGIONS)}")
        if itch_mode not in ITCH_MODES:
            raise ValueError(f"itch_mode {itch_mode!r}: use one of {', '.join(ITCH_MODES)}")
        if (itch_s is None) != (itch_theta is None):
            raise ValueError("give both itch_s and itch_theta, or neither")
        if itch_s is not None and not 0.0 <= itch_s <= 1.0:
            raise ValueError(f"itch_s {itch_s} must be in [0, 1]")
        self.regions = regions
        self.itch_mode = itch_mode
        self.fixed_itch = None if itch_s is None else (float(itch_s), float(itch_theta))
        self.c_p = float(human_action_penalty)
        self.robot_observes_target = bool(robot_observes_target)
        self.success_scratches = int(success_scratches)
        self.robot_noise, self.human_noise = float(robot_noise), float(human_noise)
        self.obs_dims = {"robot": 30 if robot_observes_target else 24, "human": 14}
        self.act_dims = {"robot": 7, "human": len(HUMAN_JOINTS)}
        super().__init__(num_envs, max_episode_steps, autoreset, render_mode, physics_threads)
        m, n = self.model, self.num_envs
        self.limb_bodies = np.array([m.body("right_upper_arm").id, m.body("right_forearm").id])
        self.geom_is_arm = np.isin(m.geom_bodyid, self.limb_bodies) & (m.geom_contype > 0)
        self.sites = np.array([m.site(s).id for s in ("right_shoulder", "right_elbow", "right_wrist")])
        self.itch_s, self.itch_theta = np.zeros(n), np.zeros(n)
        self.itch_limb, self.itch_pt = np.zeros(n, dtype=np.int64), np.zeros((n, 3))
        self.last_scratch = np.full((n, 3), np.nan)  # limb-frame point of the last scored scratch
        self.scratches = np.zeros(n, dtype=np.int64)
        self.prev_tool = np.zeros((n, 3))
        self.prev_force = np.zeros(n)
        self.tool_force = np.zeros(n)
        self.force_on_human = np.zeros(n)
        self.force_at_target = np.zeros(n)

    def _sample_itch(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        rng = self._np_random
        if self.fixed_itch is not None:
            return np.full(k, self.fixed_itch[0]), np.full(k, self.fixed_itch[1])
        which = rng.integers(0, len(self.regions), k)
        lo = np.array([REGIONS[self.regions[w]][0] for w in which])
        hi = np.array([REGIONS[self.regions[w]][1] for w in which])
        s = rng.uniform(lo, hi)
        if self.itch_mode == "line":
            theta = np.full(k, LATERAL)
        else:
            theta = rng.uniform(*((-np.pi, np.pi) if self.itch_mode == "around" else EXPOSED), k)
        return s, theta

    def _reset_rows(self, rows: np.ndarray) -> None:
        for i in rows:
            self._reset_physics(int(i), self.robot_noise, self.human_noise)
        s, theta = self._sample_itch(len(rows))
        self.itch_s[rows], self.itch_theta[rows] = s, theta
        self.itch_limb[rows], self.itch_pt[rows] = itch_local(s, theta)
        self.last_scratch[rows] = np.nan
        self.scratches[rows] = 0
        self.prev_force[rows] = 0.0
        self.tool_force[rows] = 0.0
        self.force_on_human[rows] = 0.0
        self.force_at_target[rows] = 0.0
        self._read_state()
        self.prev_tool[rows] = self.tool_pos[rows]

    def _read_state(self) -> None:
        """Batched copies of what observations, rewards and features need."""
        ds = self.datas
        self.qpos = np.stack([d.qpos for d in ds])
        self.tool_pos = np.stack([d.site_xpos[self.tool_site] for d in ds])
        self.tool_quat = np.stack([d.xquat[self.tool_body] for d in ds])
        self.joints = np.stack([d.site_xpos[self.sites] for d in ds])  # (N, 3, 3)
        limb = self.limb_bodies[self.itch_limb]
        self.limb_pos = np.stack([d.xpos[b] for d, b in zip(ds, limb)])
        self.limb_mat = np.stack([d.xmat[b].reshape(3, 3) for d, b in zip(ds, limb)])
        self.target = self.limb_pos + np.einsum("nij,nj->ni", self.limb_mat, self.itch_pt)

    def _observe(self) -> dict[str, np.ndarray]:
        diff = self.tool_pos - self.target
        parts = [self.tool_pos, self.tool_quat]
        if self.robot_observes_target:
            parts += [diff, self.target]
        parts += [self.qpos[:, self.r_qadr], self.joints.reshape(-1, 9), self.tool_force[:, None]]
        human = [self.qpos[:, self.h_qadr], self.tool_pos, self.force_on_human[:, None]]
        return {"robot": np.concatenate(parts, 1), "human": np.concatenate(human, 1)}

    def _contacts(self) -> np.ndarray:
        """Per env: tool force, robot force on the human, tool force at the target; returns scratched (N,)."""
        n = self.num_envs
        scratched = np.zeros(n, dtype=bool)
        everything = np.ones(self.model.ngeom, dtype=bool)
        for i, d in enumerate(self.datas):
            f_tool, _, _ = self.contact_forces(d, self.geom_is_tool, everything)
            f_rh, _, _ = self.contact_forces(d, self.geom_is_robot, self.geom_is_human)
            f_arm, pos, _ = self.contact_forces(d, self.geom_is_tool, self.geom_is_arm)
            self.tool_force[i], self.force_on_human[i] = f_tool.sum(), f_rh.sum()
            near = np.linalg.norm(pos - self.target[i], axis=1) < SCRATCH_RADIUS
            self.force_at_target[i] = f_at = f_arm[near].sum()
            if not near.any():
                continue
            w = f_arm[near] + 1e-9
            p = (pos[near] * w[:, None]).sum(0) / w.sum()
            local = self.limb_mat[i].T @ (p - self.limb_pos[i])
            last = self.last_scratch[i]
            moved = np.isnan(last[0]) or np.linalg.norm(local - last) > SCRATCH_MOVE
            if moved and f_at < FORCE_LIMIT:
                scratched[i] = True
                self.last_scratch[i] = local
        return scratched

    def _advance(self, a_robot: np.ndarray, a_human: np.ndarray) -> StepOut:
        prev_tool, prev_force = self.prev_tool.copy(), self.tool_force.copy()
        self._apply_and_step(a_robot, a_human)
        self._read_state()
        scratched = self._contacts()
        self.scratches += scratched
        diff = self.tool_pos - self.target
        vel = np.linalg.norm(self.tool_pos - prev_tool, axis=1) / CONTROL_DT
        f_t = self.force_at_target
        terms = {
            "reward_distance": -np.linalg.norm(diff, axis=1),
            "reward_action": -0.01 * np.linalg.norm(a_robot, axis=1),
            "reward_scratch": SCRATCH_REWARD * scratched,
            "reward_velocity": -0.25 * vel,
            "reward_force_nontarget": -0.01 * np.maximum(self.force_on_human - f_t, 0.0),
            "reward_high_force": -0.05 * f_t * (f_t >= FORCE_LIMIT),
            "reward_human_action": -self.c_p * np.square(ACTION_SCALE * a_human).sum(1),
        }
        features = np.concatenate([
            self.tool_pos, diff, self.tool_force[:, None], a_robot, prev_tool, self.force_on_human[:, None],
            prev_force[:, None], self.tool_quat, self.target, self.qpos[:, self.r_qadr], self.joints.reshape(-1, 9),
            scratched[:, None].astype(float)], 1).astype(np.float32)
        self.prev_tool = self.tool_pos.copy()
        extra = {
            "scratched": scratched, "scratches": self.scratches.copy(), "tool_force": self.tool_force.copy(),
            "force_at_target": f_t.copy(), "force_on_human": self.force_on_human.copy(),
            "distance": -terms["reward_distance"], "itch_pos": self.target.copy(), "itch_s": self.itch_s.copy(),
            "itch_theta": self.itch_theta.copy(), "human_action_penalty": np.full(self.num_envs, self.c_p),
        }
        return StepOut(self._observe(), terms, features, self.scratches >= self.success_scratches, extra)


class ItchScratchingEnv(TwoAgentEnv):
    vec_cls = ItchScratchingVecEnv


def place_tool(env: ItchScratchingVecEnv, row: int, depth: float) -> None:
    """Test and demo helper: put the tool tip `depth` metres into the skin at the itch point.

    Solves the robot's inverse kinematics for the tip position only (damped least squares), sets
    the joints and the servo targets there, and runs `mj_forward`.
    """
    m, d = env.model, env.datas[row]
    jdof = m.jnt_dofadr[m.actuator_trnid[env.r_act, 0]]
    for _ in range(300):
        mujoco.mj_forward(m, d)
        env._read_state()
        normal = env.limb_mat[row] @ np.array([np.cos(env.itch_theta[row]), np.sin(env.itch_theta[row]), 0.0])
        goal = env.target[row] + normal * (0.015 - depth)  # tip sphere radius 0.015
        axis = d.xmat[env.tool_body].reshape(3, 3)[:, 2]
        err = np.concatenate([goal - d.site_xpos[env.tool_site], np.cross(axis, -normal)])
        if np.linalg.norm(err) < 1e-5:
            break
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, env.tool_site)
        J = np.concatenate([jp[:, jdof], 0.3 * jr[:, jdof]])
        err[3:] *= 0.3
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), err)
        d.qpos[env.r_qadr] += 0.5 * dq
    env.ctrl[row, env.r_act] = d.qpos[env.r_qadr]
    d.ctrl[:] = env.ctrl[row]
    d.qvel[:] = 0
    mujoco.mj_forward(m, d)
    env._read_state()
    env.prev_tool[row] = env.tool_pos[row]
