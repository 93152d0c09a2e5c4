"""`hrirobust/AssistiveReacher-v0`: the 2-D assistive reacher of thesis §5.4, batched in numpy.

A two-link robot arm (links 0.5 m, base at the origin) must move a point human to a hidden target
at (d cos alpha_H, d sin alpha_H), d = 0.6. The human knows alpha_H; the robot does not. Two
dynamics: `dynamics="hold"` with `human_step=0` is thesis §5.4 as described below (PALM's
populations, recipes/palm-reacher.yaml); `dynamics="carry"`, the default, is this env's first
version, kept because RIGID's reacher pairs and results were made with it (see the end). Modelling
choices of "hold", where the thesis (§5.4, Fig. 5.4) leaves them open:

* The human is scripted, as in the thesis ("once the robot initiates contact, the human applies a
  force k_H (cos(alpha_H + pi/2), sin(alpha_H + pi/2))"): with `human_step=0` it does not walk,
  the partner policy's action has no effect on the motion, and c_p only scales a reward term the
  policy can zero. The default, `human_step` 0.01, lets the human's action also move it by 0.01
  a_human m per step: RIGID's adversarial humans (thesis ch. 6) need a policy that acts. The force
  is the human's effective action: `human_force()` (N, 2) is the force of the coming step,
  `info["human_force"]` that of the step just taken (zero out of contact), and `scripted_human` is
  True when `human_step` is 0 (PALM's window and L_pred then use the force as the human's action).
* Contact (fingertip closer than 0.06 m to the human) makes the robot hold the human: while held,
  the human keeps its offset from the fingertip and moves with it, and the push acts on the
  coupled pair: after the commanded joint step the arm yields so that its fingertip moves by 0.02
  force m (inverse kinematics, elbow kept). The pair thus drifts by the push unless the robot's
  command cancels it: the commanded tip motion plus the push is what the human does, so the robot
  reads the push (and alpha_H, 90 degrees from it) off the drift and must counter it to carry the
  human to the target. The hold cannot be lost while `human_step` is 0 (a walking human can step
  out of it).
* Reward terms, with weights from `reward_weights` (a mapping overriding `WEIGHTS`): distance -w
  |human - target| (1); reach -w |fingertip - human| before contact (0.5; the distance term cannot
  tell the robot where the human is, so without it PPO sees no signal until it touches the human
  by chance); action -w |a_robot|^2 (0.01); human_action -c_p |a_human|^2 (thesis eq. 5.3, on the
  human's action as the policy outputs it, clipped to [-1, 1]; c_p = `human_action_penalty`).
  Success: the human is within 0.1 m of the target (the step's value; an episode's success is its
  last step's).
* Joint step 0.25 rad per unit action, 40 steps per episode (thesis). Arm and human start
  uniformly at random (joint angles, human within 0.2-0.6 m of the base).

`dynamics="carry"`: while touching, the human moves with the fingertip *plus* the push, 0.02 k_H m
per step relative to it, so no command can cancel the push and contact is lost within a few steps;
joint step 0.1 rad; no reach term (its weight defaults to 0).

Hidden parameters: alpha_H in [-pi, pi], k_H in [0.5, 1.5] sampled per episode (`alpha_range`,
`k_range`), or fixed with `alpha_h` / `k_h` for one human of a population; they and c_p are in
`reset`'s and each step's `info` (`alpha_h`, `k_h`, `human_action_penalty`).

Observations. Robot (11): cos and sin of the 2 joint angles (4), fingertip (2), human position
(2), the human's displacement over the last step (2), contact flag (1). Human (7): own position
(2), target - position (2), fingertip - position (2), contact flag (1).
"""

from __future__ import annotations

import numpy as np

from hrirobust.core.errors import UsageError
from hrirobust.envs.assistive.core import StepOut, TwoAgentEnv, TwoAgentVecEnv, resolve_weights

LINK = 0.5
TARGET_DIST = 0.6
CONTACT = 0.06
PUSH = 0.02
"""Displacement (m) per step of a unit force."""
HUMAN_STEP = 0.01
"""Default `human_step` (m per unit human action); 0 is the thesis' human, who does not walk."""
ROBOT_STEP = {"hold": 0.25, "carry": 0.1}
"""Joint step (rad) per unit robot action, per `dynamics`."""
DYNAMICS = ("carry", "hold")
Q2_MAX = 2.8
"""Elbow joint limit (rad)."""
SUCCESS = 0.1
REWARD_TERMS = ("reward_distance", "reward_reach", "reward_action", "reward_human_action")
WEIGHTS = {"distance": 1.0, "reach": 0.5, "action": 0.01}
CARRY_WEIGHTS = {**WEIGHTS, "reach": 0.0}
FEATURES = (("human_minus_target_x", "causal"), ("human_minus_target_y", "causal"), ("action_0", "causal"),
            ("action_1", "causal"), ("fingertip_x", "distractor"), ("fingertip_y", "distractor"),
            ("human_x", "distractor"), ("human_y", "distractor"), ("contact", "indicator"))


def fingertip(q: np.ndarray) -> np.ndarray:
    """(N, 2) fingertip positions of joint angles (N, 2)."""
    a1, a12 = q[:, 0], q[:, 0] + q[:, 1]
    return LINK * np.stack([np.cos(a1) + np.cos(a12), np.sin(a1) + np.sin(a12)], 1)


def inverse_kinematics(p: np.ndarray, elbow: np.ndarray) -> np.ndarray:
    """(N, 2) joint angles that put the fingertip at p (N, 2), elbow bent the way `elbow` (N,)
    says (its sign); p outside the reachable ring (joint 2 within +-Q2_MAX) goes to its edge."""
    lo, hi = 2 * LINK * np.cos(Q2_MAX / 2), 2 * LINK - 1e-9
    r = np.linalg.norm(p, axis=1)
    rc = np.clip(r, lo, hi)
    p = p * (rc / np.maximum(r, 1e-12))[:, None]
    q2 = np.where(elbow < 0, -1.0, 1.0) * np.arccos(np.clip(rc ** 2 / (2 * LINK ** 2) - 1, -1.0, 1.0))
    q1 = np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(np.sin(q2), 1 + np.cos(q2))
    return np.stack([(q1 + np.pi) % (2 * np.pi) - np.pi, q2], 1)


def push_direction(alpha: np.ndarray) -> np.ndarray:
    """(N, 2) unit direction of the human's push, 90 degrees from the target's (thesis Fig. 5.4)."""
    return np.stack([np.cos(alpha + np.pi / 2), np.sin(alpha + np.pi / 2)], 1)


SCRIPTED_GAIN = 0.25
"""Largest commanded fingertip step (m) of `scripted_robot_action`: 1.00 success over 2,000
random episodes at 0.2-0.3 (0.9995 at 0.12, 0.9935 at 0.08)."""


def scripted_robot_action(robot_obs: np.ndarray, alpha_h: np.ndarray, k_h: np.ndarray,
                          gain: float = SCRIPTED_GAIN) -> np.ndarray:
    """A privileged expert for `dynamics="hold"` with `human_step=0` (thesis §5.4's reacher): it
    knows the human's hidden alpha_H and k_H. From the robot's observation (N, 11): reach the
    human, then carry them straight to the target (at most `gain` m of fingertip motion a step)
    while cancelling the push it knows (k_H times `push_direction(alpha_H)` while held), by
    inverse kinematics with the elbow kept. Returns robot actions (N, 2) in [-1, 1]."""
    obs = np.asarray(robot_obs, dtype=np.float64).reshape(-1, 11)
    n = len(obs)
    alpha = np.broadcast_to(np.asarray(alpha_h, dtype=np.float64), (n,))
    k = np.broadcast_to(np.asarray(k_h, dtype=np.float64), (n,))
    q = np.arctan2(obs[:, 2:4], obs[:, 0:2])
    tip, h, held = obs[:, 4:6], obs[:, 6:8], obs[:, 10:11] > 0.5
    target = TARGET_DIST * np.stack([np.cos(alpha), np.sin(alpha)], 1)
    dx = np.where(held, target + (tip - h), h) - tip  # the tip's goal: the human, then the target's offset
    dx *= np.minimum(1.0, gain / np.maximum(np.linalg.norm(dx, axis=1, keepdims=True), 1e-9))
    dx -= held * PUSH * k[:, None] * push_direction(alpha)
    dq = inverse_kinematics(tip + dx, q[:, 1]) - q
    dq[:, 0] = (dq[:, 0] + np.pi) % (2 * np.pi) - np.pi
    return np.clip(dq / ROBOT_STEP["hold"], -1.0, 1.0)


class AssistiveReacherVecEnv(TwoAgentVecEnv):
    """Batched assistive reacher (see the module docstring)."""

    default_episode_steps = 40
    feature_names = tuple(n for n, _ in FEATURES)
    feature_tags = tuple(t for _, t in FEATURES)
    reward_terms = REWARD_TERMS
    obs_dims = {"robot": 11, "human": 7}
    act_dims = {"robot": 2, "human": 2}
    contact_obs = {"robot": (10,), "human": (6,)}
    force_keys = ("contact",)
    human_pose_dim = 2
    human_pose_scale = 0.05
    """The std of a held human's displacement under random robot actions is 0.066-0.077 m."""

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, autoreset: bool = True,
                 render_mode: str | None = None, alpha_range: tuple[float, float] = (-np.pi, np.pi),
                 k_range: tuple[float, float] = (0.5, 1.5), alpha_h: float | None = None,
                 k_h: float | None = None, human_action_penalty: float = 0.0,
                 reward_weights: str | dict | None = None, human_step: float = HUMAN_STEP,
                 dynamics: str = "carry"):
        if dynamics not in DYNAMICS:
            raise UsageError(f"dynamics {dynamics!r} is not one of {', '.join(DYNAMICS)}")
        self.dynamics = dynamics
        self.alpha_range, self.k_range = tuple(map(float, alpha_range)), tuple(map(float, k_range))
        self.alpha_fixed, self.k_fixed = alpha_h, k_h
        self.c_p = float(human_action_penalty)
        self.human_step = float(human_step)
        defaults = WEIGHTS if dynamics == "hold" else CARRY_WEIGHTS
        self.weights = resolve_weights(reward_weights, defaults, {"default": defaults})
        super().__init__(num_envs, max_episode_steps, autoreset, render_mode)
        n = self.num_envs
        self.q, self.h, self.dh = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2))
        self.alpha, self.k = np.zeros(n), np.zeros(n)
        self.c_p_rows = np.full(n, self.c_p)

    @property
    def scripted_human(self) -> bool:
        """True when the human's policy cannot move it: its effective action is the push."""
        return self.human_step == 0.0

    def _reset_rows(self, rows: np.ndarray) -> None:
        rng, k = self._np_random, len(rows)
        self.alpha[rows] = self.alpha_fixed if self.alpha_fixed is not None else rng.uniform(*self.alpha_range, k)
        self.k[rows] = self.k_fixed if self.k_fixed is not None else rng.uniform(*self.k_range, k)
        per_row = self._row_params(rows)  # a population mixture's member of each row
        self.alpha[rows] = per_row.get("alpha_h", self.alpha[rows])
        self.k[rows] = per_row.get("k_h", self.k[rows])
        self.c_p_rows[rows] = per_row.get("human_action_penalty", self.c_p)
        self.q[rows] = np.stack([rng.uniform(-np.pi, np.pi, k), rng.uniform(0.3, 2.5, k)], 1)
        r, phi = np.sqrt(rng.uniform(0.04, 0.36, k)), rng.uniform(-np.pi, np.pi, k)
        self.h[rows] = np.stack([r * np.cos(phi), r * np.sin(phi)], 1)
        self.dh[rows] = 0.0

    @property
    def target(self) -> np.ndarray:
        return TARGET_DIST * np.stack([np.cos(self.alpha), np.sin(self.alpha)], 1)

    def _contact(self, tip: np.ndarray) -> np.ndarray:
        return np.linalg.norm(tip - self.h, axis=1) < CONTACT

    def human_force(self) -> np.ndarray:
        """(N, 2) the force the human applies in the coming step: k_H times the push direction
        while the robot holds them, else zero."""
        c = self._contact(fingertip(self.q))
        return c[:, None] * self.k[:, None] * push_direction(self.alpha)

    def human_pose(self) -> np.ndarray:
        """(N, 2) the human's position."""
        return self.h.copy()

    def _observe(self) -> dict[str, np.ndarray]:
        tip = fingertip(self.q)
        c = self._contact(tip)[:, None].astype(float)
        robot = np.concatenate([np.cos(self.q), np.sin(self.q), tip, self.h, self.dh, c], 1)
        human = np.concatenate([self.h, self.target - self.h, tip - self.h, c], 1)
        return {"robot": robot, "human": human}

    def _advance(self, a_robot: np.ndarray, a_human: np.ndarray) -> StepOut:
        tip0 = fingertip(self.q)
        held = self._contact(tip0)
        force = held[:, None] * self.k[:, None] * push_direction(self.alpha)
        step = ROBOT_STEP[self.dynamics]
        self.q[:, 0] = (self.q[:, 0] + step * a_robot[:, 0] + np.pi) % (2 * np.pi) - np.pi
        self.q[:, 1] = np.clip(self.q[:, 1] + step * a_robot[:, 1], -Q2_MAX, Q2_MAX)
        h0 = self.h
        if self.dynamics == "hold":
            # the push moves the held pair: the arm yields, its fingertip displaced by the push
            moved = inverse_kinematics(fingertip(self.q) + PUSH * force, self.q[:, 1])
            self.q = np.where(held[:, None], moved, self.q)
            tip1 = fingertip(self.q)
            carried = np.where(held[:, None], tip1 + (h0 - tip0), h0)  # the offset to the tip is kept
        else:  # carried along by the tip, pushed relative to it
            tip1 = fingertip(self.q)
            carried = h0 + held[:, None] * (tip1 - tip0 + PUSH * force)
        self.h = np.clip(carried + self.human_step * a_human, -1.2, 1.2)
        self.dh = self.h - h0
        diff = self.h - self.target
        dist = np.linalg.norm(diff, axis=1)
        c = self._contact(tip1)
        terms = {
            "reward_distance": -self.weights["distance"] * dist,
            "reward_reach": -self.weights["reach"] * (~c) * np.linalg.norm(tip1 - self.h, axis=1),
            "reward_action": -self.weights["action"] * np.square(a_robot).sum(1),
            "reward_human_action": -self.c_p_rows * np.square(a_human).sum(1),
        }
        features = np.concatenate([diff, a_robot, tip1, self.h, c[:, None]], 1).astype(np.float32)
        extra = {"distance": dist, "contact": c, "human_force": force}
        return StepOut(self._observe(), terms, features, dist < SUCCESS, extra)

    def hidden_params(self) -> dict[str, np.ndarray]:
        return {"alpha_h": self.alpha.copy(), "k_h": self.k.copy(),
                "human_action_penalty": self.c_p_rows.copy()}

    def render_frame(self, row: int = 0, width: int = 360, height: int = 360) -> np.ndarray:
        """A top-down picture: arm (grey), human (blue), hidden target (red)."""
        img = np.full((height, width, 3), 245, dtype=np.uint8)
        scale = min(width, height) / 2.6

        def px(p):
            return np.array([width / 2 + p[0] * scale, height / 2 - p[1] * scale])

        yy, xx = np.mgrid[0:height, 0:width]

        def disc(p, r, color):
            c = px(p)
            img[(xx - c[0]) ** 2 + (yy - c[1]) ** 2 <= (r * scale) ** 2] = color

        def segment(p, q, r, color):
            a, b = px(p), px(q)
            ab = b - a
            t = np.clip(((xx - a[0]) * ab[0] + (yy - a[1]) * ab[1]) / max(ab @ ab, 1e-9), 0, 1)
            dx, dy = xx - (a[0] + t * ab[0]), yy - (a[1] + t * ab[1])
            img[dx * dx + dy * dy <= (r * scale) ** 2] = color

        q = self.q[row]
        elbow = LINK * np.array([np.cos(q[0]), np.sin(q[0])])
        tip = fingertip(self.q[row:row + 1])[0]
        disc(self.target[row], SUCCESS, (250, 190, 190))
        segment(np.zeros(2), elbow, 0.025, (90, 90, 100))
        segment(elbow, tip, 0.02, (90, 90, 100))
        disc(self.h[row], 0.04, (40, 90, 200))
        return img


class AssistiveReacherEnv(TwoAgentEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    vec_cls = AssistiveReacherVecEnv
