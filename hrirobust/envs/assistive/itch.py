"""`hrirobust/ItchScratching-v0`: a wheelchair-mounted 7-DoF arm with a scratcher and a seated person.

Itch point. It lies on the skin of the right upper arm or forearm capsule, given by `s` in [0, 1]
along the arm from shoulder to wrist (upper arm 0.279 m, forearm 0.257 m, so s < 0.52 is the upper
arm) and `theta` around the limb (0: front at the home posture, -pi/2: the outer, lateral side).
Regions for held-out splits (thesis §5.4, Fig. 5.5): `q1`..`q4`, four equal portions of s from
shoulder to wrist. `itch_mode` "around" samples theta uniformly, "line" puts every itch on the
lateral line (theta = -pi/2), "exposed" samples the half of the limb that faces the robot
(theta in [-0.7 pi, 0.3 pi]: front, lateral and top, not the side against the body or the armrest),
which a robot can reach without the person moving (the static-human envs use it), and
"two_point" is RIGID's setting (thesis §6.6): the middle of the forearm or the middle of the upper
arm, drawn per episode with equal chance, on the lateral line (§6.6 does not say which side; the
lateral one faces the robot); `itch_region` keeps the points inside its regions. Fixed
`itch_s`/`itch_theta` give one human of a population.

Scratch (Assistive Gym's scratch_itch.py): a step scores when the tool touches the skin within
0.025 m of the itch point, the contact point has moved more than 0.01 m (on the skin, in the
limb's frame) since the last scored scratch, and the tool's force at the target is below 10 N.
Success: at least 25 scratches in the episode (`success_scratches`). Assistive Gym compares
world positions of the contact point; the limb's frame counts skin sliding under the tool (either
agent moving) and not a tool carried along by a moving arm.

Reward terms (their sum is the reward), with weights w from `reward_weights` (`WEIGHTS`, the
defaults, or a preset of `PRESETS`, or a mapping overriding the defaults):

* distance        -w |target - tool|                                     (w = 1)
* action          -w |a_robot|                                           (w = 0.01)
* scratch         +w per scored scratch                                  (w = 5)
* velocity        -w |tool velocity|                                     (w = 0.25)
* force_nontarget -w (robot force on the human - tool force at target)   (w = 0.01)
* high_force      -w force at the target when it is 10 N or more         (w = 0.05)
* contact_nonarm  -w robot force on the person anywhere but the arms     (w = 0)
* human_action    -c_p |a_human|^2 (thesis eq. 5.3, on the human's action as the policy outputs
  it, clipped to [-1, 1]; c_p = `human_action_penalty`, 0 by default).

Preset "rigid" (thesis §6.6 raises the distance penalty and adds a penalty for robot contact
anywhere but the human's arms, without numbers): distance w = 2 (doubled) and contact_nonarm
w = 0.05 per N (the weight Assistive Gym gives high forces at the target); our choices. RIGID's
whole setting is `itch_mode="two_point", reward_weights="rigid", max_episode_steps=100,
robot_observes_target=False`.

Features (`FEATURES`, 45): the thesis' 43 in its order, then `force_at_target` and `force_nonarm`,
so that every robot reward term is a function of one feature row (`reward.epic`'s true reward).

Observations. Robot (30): tool position (3), tool orientation quaternion (4), tool - target (3),
target (3), 7 joint angles, shoulder (3), elbow (3), wrist (3), tool force (1);
`robot_observes_target=False` drops the two target entries (24 dims) for the thesis' ch. 5/6
setting where the robot must infer the itch. Human (34; Assistive Gym's human observation, the
person knows their itch in every mode): tool position (3), tool orientation (4), tool - target
(3), target (3), 10 joint angles, shoulder (3), elbow (3), wrist (3), robot force on the human
(1), tool force at the target (1). Hidden parameters are in `reset`'s and each step's `info`
(`hidden_params`): `itch_pos`, `itch_s`, `itch_theta`, `human_action_penalty`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hrirobust.core.errors import UsageError
from hrirobust.envs.assistive.core import (
    CONTROL_DT,
    MujocoTask,
    StepOut,
    TwoAgentEnv,
    norm_rows,
    resolve_weights,
)
from hrirobust.envs.assistive.itch_geometry import (  # noqa: F401  (names of this module too)
    FORE_LEN,
    FORE_R,
    HUMAN_JOINTS,
    S_SPLIT,
    UPPER_LEN,
    UPPER_R,
    itch_local,
)

REGIONS = {"q1": (0.0, 0.25), "q2": (0.25, 0.5), "q3": (0.5, 0.75), "q4": (0.75, 1.0), "all": (0.0, 1.0)}
LATERAL = -np.pi / 2
EXPOSED = (-0.7 * np.pi, 0.3 * np.pi)
ITCH_MODES = ("around", "line", "exposed", "two_point")
HUMAN_STARTS = ("home", "present")
"""Where a human's episode starts: the home posture, or the posture that presents its itch to
the robot (`itch_posture.presenting_posture`; the home posture where the itch already faces it)."""
TWO_POINTS = (S_SPLIT / 2, S_SPLIT + (1 - S_SPLIT) / 2)
"""s of the middle of the upper arm and of the forearm (itch_mode "two_point")."""
SCRATCH_RADIUS = 0.025
SCRATCH_MOVE = 0.01
FORCE_LIMIT = 10.0
WEIGHTS = {"distance": 1.0, "action": 0.01, "scratch": 5.0, "velocity": 0.25, "force_nontarget": 0.01,
           "high_force": 0.05, "contact_nonarm": 0.0}
PRESETS = {"default": {}, "rigid": {"distance": 2.0, "contact_nonarm": 0.05}}
"""Reward-weight presets: the weights each overrides in `WEIGHTS` (`core.config.preset`'s form)."""

TRUNK_GEOMS = ("pelvis", "abdomen", "chest", "thigh_right", "thigh_left", "shin_right", "shin_left")
"""The torso body's collision geoms that are not the left arm."""
REWARD_TERMS = ("reward_distance", "reward_action", "reward_scratch", "reward_velocity",
                "reward_force_nontarget", "reward_high_force", "reward_contact_nonarm", "reward_human_action")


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
    # not in the thesis' 43: the two forces the reward reads that no other feature carries, so that
    # the reward is a function of one feature row (EPIC to the true reward, `reward.epic`)
    + [("force_at_target", "causal"), ("force_nonarm", "causal")]
)
"""Per-step features: the thesis' 43 (§3.6: 19 causal, 23 distractor, the `scratched` indicator)
in its order, then `force_at_target` (the tool's force near the itch: force_nontarget and
high_force) and `force_nonarm` (robot force on the person off the arms: contact_nonarm, weight 0
but in the "rigid" preset). Every reward term of the robot (all but human_action) is a function of
one row: distance of tool_minus_target, action of action_*, scratch of scratched, velocity of
tool_pos - prev_tool_pos, the force terms of robot_force_on_human and the two forces."""


class ItchScratchingVecEnv(MujocoTask):
    """Batched itch scratching (see the module docstring)."""

    scene = "scene_itch.xml"
    human_joints = HUMAN_JOINTS
    feature_names = tuple(n for n, _ in FEATURES)
    feature_tags = tuple(t for _, t in FEATURES)
    reward_terms = REWARD_TERMS
    contact_obs = {"robot": (-1,), "human": (-2, -1)}
    force_keys = ("tool_force", "force_at_target", "force_on_human", "force_nonarm")
    human_pose_dim = 9
    human_pose_scale = 0.01
    """Per-step changes of the arm's points under random actions: std 0.001-0.010 m."""
    contact_pairs = {  # in this order: `_contacts` reads the first three totals by position
        "tool": ("body:tool", None),
        "robot_human": ("subtree:robot_base", "subtree:torso"),
        # the person but for the arms (geom_is_nonarm): head and neck, trunk and legs
        "robot_nonarm": ("subtree:robot_base", ("body:head", *(f"geom:{g}" for g in TRUNK_GEOMS)), 2),
        "tool_arm": ("body:tool", ("body:right_upper_arm", "body:right_forearm")),
    }

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, autoreset: bool = True,
                 render_mode: str | None = None, itch_region: str | list | tuple = "all",
                 itch_mode: str = "around", itch_s: float | None = None, itch_theta: float | None = None,
                 human_action_penalty: float = 0.0, robot_observes_target: bool = True,
                 success_scratches: int = 25, robot_noise: float = 0.05, human_noise: float = 0.05,
                 reward_weights: str | dict | None = None, physics_threads: int | None = None,
                 human_start: str = "home"):
        regions = [itch_region] if isinstance(itch_region, str) else list(itch_region)
        bad = [r for r in regions if r not in REGIONS]
        if bad or not regions:
            raise UsageError(f"itch_region {itch_region!r}: use one or more of {', '.join(REGIONS)}")
        if itch_mode not in ITCH_MODES:
            raise UsageError(f"itch_mode {itch_mode!r}: use one of {', '.join(ITCH_MODES)}")
        if (itch_s is None) != (itch_theta is None):
            raise UsageError("give both itch_s and itch_theta, or neither")
        if human_start not in HUMAN_STARTS:
            raise UsageError(f"human_start {human_start!r}: use one of {', '.join(HUMAN_STARTS)}")
        self.human_start = human_start
        if itch_s is not None and not 0.0 <= itch_s <= 1.0:
            raise UsageError(f"itch_s {itch_s} must be in [0, 1]")
        self.two_points = [s for s in TWO_POINTS if any(REGIONS[r][0] <= s < REGIONS[r][1] for r in regions)]
        if itch_mode == "two_point" and not self.two_points:
            raise UsageError(f"itch_region {itch_region!r} holds neither two_point itch (s = "
                             f"{TWO_POINTS[0]:.2f} in q2, {TWO_POINTS[1]:.2f} in q4)")
        self.regions = regions
        self.itch_mode = itch_mode
        self.fixed_itch = None if itch_s is None else (float(itch_s), float(itch_theta))
        self.c_p = float(human_action_penalty)
        self.weights = resolve_weights(reward_weights, WEIGHTS, PRESETS)
        w = self.weights
        self._signed_weights = np.array([-w["distance"], -w["action"], w["scratch"], -w["velocity"],
                                         -w["force_nontarget"], -w["high_force"], -w["contact_nonarm"], 1.0])[:, None]
        self.robot_observes_target = bool(robot_observes_target)
        self.success_scratches = int(success_scratches)
        self.robot_noise, self.human_noise = float(robot_noise), float(human_noise)
        self.obs_dims = {"robot": 30 if robot_observes_target else 24, "human": 34}
        self.act_dims = {"robot": 7, "human": len(HUMAN_JOINTS)}
        super().__init__(num_envs, max_episode_steps, autoreset, render_mode, physics_threads)
        m, n = self.model, self.num_envs
        self.limb_bodies = np.array([m.body("right_upper_arm").id, m.body("right_forearm").id])
        self.geom_is_arm = np.isin(m.geom_bodyid, self.limb_bodies) & (m.geom_contype > 0)
        # "the arms" of §6.6: both arms' upper arm, forearm and hand (the left arm is part of the torso body)
        arms = np.isin(m.geom_bodyid, [m.body(b).id for b in ("right_upper_arm", "right_forearm", "right_hand")])
        arms |= np.isin(np.arange(m.ngeom), [m.geom(g).id for g in ("upper_arm_left", "forearm_left")])
        self.geom_is_nonarm = self.geom_is_human & ~arms
        self.sites = np.array([m.site(s).id for s in ("right_shoulder", "right_elbow", "right_wrist")])
        self._site_ids = np.array([self.tool_site, *self.sites])
        self._rows_nbody = np.arange(n) * m.nbody  # row offsets into the (N * nbody, ...) body fields
        self.itch_s, self.itch_theta = np.zeros(n), np.zeros(n)
        self.c_p_rows = np.full(n, self.c_p)
        self.itch_limb, self.itch_pt = np.zeros(n, dtype=np.int64), np.zeros((n, 3))
        self._limb_rows = self._rows_nbody + self.limb_bodies[self.itch_limb]
        self.last_scratch = np.full((n, 3), np.nan)  # limb-frame point of the last scored scratch
        self.scratches = np.zeros(n, dtype=np.int64)
        self.prev_tool = np.zeros((n, 3))
        self.prev_force = np.zeros(n)
        self.tool_force = np.zeros(n)
        self.force_on_human = np.zeros(n)
        self.force_at_target = np.zeros(n)
        self.force_nonarm = np.zeros(n)

    def _sample_itch(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        rng = self._np_random
        if self.fixed_itch is not None:
            return np.full(k, self.fixed_itch[0]), np.full(k, self.fixed_itch[1])
        if self.itch_mode == "two_point":
            return np.asarray(self.two_points)[rng.integers(0, len(self.two_points), k)], np.full(k, LATERAL)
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
        per_row = self._row_params(rows)  # a population mixture's member of each row
        s, theta = per_row.get("itch_s", s), per_row.get("itch_theta", theta)
        self.c_p_rows[rows] = per_row.get("human_action_penalty", self.c_p)
        self.itch_s[rows], self.itch_theta[rows] = s, theta
        if self.human_start == "present":
            for i, si, ti in zip(rows, np.broadcast_to(s, rows.shape), np.broadcast_to(theta, rows.shape)):
                self._present(int(i), float(si), float(ti))
        self.itch_limb[rows], self.itch_pt[rows] = itch_local(s, theta)
        self._limb_rows = self._rows_nbody + self.limb_bodies[self.itch_limb]
        self.last_scratch[rows] = np.nan
        # new arrays, not writes into the old ones: the last step's info holds those
        self.scratches = self.scratches.copy()
        self.scratches[rows] = 0
        for name in ("prev_force", "tool_force", "force_on_human", "force_at_target", "force_nonarm"):
            a = getattr(self, name).copy()
            a[rows] = 0.0
            setattr(self, name, a)
        self._read_state()
        self.prev_tool[rows] = self.tool_pos[rows]

    def _present(self, i: int, s: float, theta: float) -> None:
        """Env i's human from its reset posture (home plus noise) to the presenting posture of its
        itch plus the same noise (`itch_posture`; servo targets where the joints are)."""
        from hrirobust.envs.assistive.itch_posture import presenting_posture

        m, d = self.model, self.datas[i]
        lo, hi = m.jnt_range[m.actuator_trnid[self.h_act, 0]].T
        home = m.key_qpos[self.home][self.h_qadr]
        d.qpos[self.h_qadr] = np.clip(d.qpos[self.h_qadr] + presenting_posture(s, theta) - home, lo, hi)
        d.ctrl[self.h_act] = d.qpos[self.h_qadr]
        self.ctrl[i] = d.ctrl
        mujoco.mj_forward(m, d)

    def _read_state(self) -> None:
        """Batched copies of what observations, rewards and features need."""
        physics = self._stepper
        physics.sync()  # envs changed through datas[i] (resets, place_tool): written back
        site_xpos = physics.view("site_xpos")
        self.qpos = q = physics.view("qpos").copy()
        self._q_robot, self._q_human = q[:, self._r_q], q[:, self._h_q]
        sites = site_xpos.take(self._site_ids, axis=1)  # (N, 4, 3): the tool tip, then the joints
        self.tool_pos, self.joints = sites[:, 0], sites[:, 1:]  # (N, 3), (N, 3, 3)
        self._joints9 = self.joints.reshape(-1, 9)
        self.tool_quat = physics.view("xquat")[:, self.tool_body].copy()
        limb = self._limb_rows  # each row's itchy limb in the (N * nbody, ...) body fields
        self.limb_pos = physics.view("xpos").reshape(-1, 3).take(limb, axis=0)
        self.limb_mat = physics.view("xmat").reshape(-1, 9).take(limb, axis=0).reshape(-1, 3, 3)
        self.target = self.limb_pos + np.einsum("nij,nj->ni", self.limb_mat, self.itch_pt)
        self._diff = self.tool_pos - self.target

    def _observe(self) -> dict[str, np.ndarray]:
        diff, j9 = self._diff, self._joints9
        parts = [self.tool_pos, self.tool_quat]
        if self.robot_observes_target:
            parts += [diff, self.target]
        parts += [self._q_robot, j9, self.tool_force[:, None]]
        human = [self.tool_pos, self.tool_quat, diff, self.target, self._q_human, j9,
                 self.force_on_human[:, None], self.force_at_target[:, None]]
        return {"robot": np.concatenate(parts, 1), "human": np.concatenate(human, 1)}

    def human_pose(self) -> np.ndarray:
        """(N, 9) the right arm's shoulder, elbow and wrist positions."""
        return self.joints.reshape(self.num_envs, 9).copy()

    def hidden_params(self) -> dict[str, np.ndarray]:
        return {"itch_pos": self.target.copy(), "itch_s": self.itch_s.copy(), "itch_theta": self.itch_theta.copy(),
                "human_action_penalty": self.c_p_rows.copy()}

    def _contacts(self) -> np.ndarray:
        """Per env: tool force, robot force on the human (anywhere, and off the arms), tool force at
        the target; returns scratched (N,)."""
        c = self.contact_sensors.read(self._stepper)  # contact sensors of all envs, no loop over envs
        totals = c.totals  # (N, pairs) in contact_pairs order
        self.tool_force, self.force_on_human, self.force_nonarm = totals[:, 0], totals[:, 1], totals[:, 2]
        if not np.count_nonzero(c.valid("tool_arm")):  # the tool touches no arm
            self.force_at_target = np.zeros(self.num_envs)
            return np.zeros(self.num_envs, dtype=bool)
        _, f_arm, pos, valid, _ = c["tool_arm"]  # (N, slots), (N, slots, 3), (N, slots)
        near = valid & (norm_rows(pos - self.target[:, None], axis=2) < SCRATCH_RADIUS)
        self.force_at_target = f_at = (f_arm * near).sum(1)
        hit = near.any(1)
        w = (f_arm + 1e-9) * near  # force-weighted contact point near the itch
        p = (pos * w[:, :, None]).sum(1) / np.where(hit, w.sum(1), 1.0)[:, None]
        local = np.einsum("nji,nj->ni", self.limb_mat, p - self.limb_pos)  # in the limb's frame
        last = self.last_scratch
        moved = np.isnan(last[:, 0]) | (norm_rows(local - last, axis=1) > SCRATCH_MOVE)
        scratched = hit & moved & (f_at < FORCE_LIMIT)
        self.last_scratch[scratched] = local[scratched]
        return scratched

    def _advance(self, a_robot: np.ndarray, a_human: np.ndarray) -> StepOut:
        # the arrays of the last step: each step makes new ones (resets write the new rows of
        # the new ones, after this step)
        prev_tool, prev_force = self.prev_tool, self.tool_force
        self._apply_and_step(a_robot, a_human)
        self._read_state()
        scratched = self._contacts()
        self.scratches = self.scratches + scratched  # a new array: the info of this step holds it
        diff, tool_pos = self._diff, self.tool_pos
        f_t, f_h, f_tool, f_nonarm = self.force_at_target, self.force_on_human, self.tool_force, self.force_nonarm
        # the reward terms as the rows of one (terms, N) array, in REWARD_TERMS order: raw values
        # times their weights, each term the very operations of -w * value (the rows are the
        # stacked arrays `np.sum(..., axis=0)` would add, so the reward is its sum bit for bit)
        x = np.empty((len(REWARD_TERMS), self.num_envs))
        dist = norm_rows(diff, out=x[0])
        norm_rows(a_robot, out=x[1])
        x[2] = scratched
        np.divide(norm_rows(tool_pos - prev_tool), CONTROL_DT, out=x[3])  # velocity
        np.maximum(f_h - f_t, 0.0, out=x[4])
        x[5], x[6] = f_t, f_nonarm
        np.add.reduce(np.square(a_human), 1, out=x[7])
        t = x * self._signed_weights  # (terms, 1): -w, but +w for the scratch bonus
        t[5] *= f_t >= FORCE_LIMIT
        np.multiply(-self.c_p_rows, x[7], out=t[7])
        terms = dict(zip(REWARD_TERMS, t))
        features = np.concatenate([
            tool_pos, diff, f_tool[:, None], a_robot, prev_tool, f_h[:, None], prev_force[:, None], self.tool_quat,
            self.target, self._q_robot, self._joints9, scratched[:, None], f_t[:, None], f_nonarm[:, None]],
            1, dtype=np.float32)
        self.prev_tool = tool_pos.copy()
        # the step's own arrays, without copies: nothing writes into them later (a reset makes
        # new ones)
        extra = {"scratched": scratched, "scratches": self.scratches, "tool_force": f_tool, "force_at_target": f_t,
                 "force_on_human": f_h, "force_nonarm": f_nonarm, "distance": dist}
        return StepOut(self._observe(), terms, features, self.scratches >= self.success_scratches, extra,
                       reward=np.add.reduce(t, 0))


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
