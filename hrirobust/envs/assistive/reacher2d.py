"""`hrirobust/AssistiveReacher-v0`: the 2-D assistive reacher of thesis §5.4, batched in numpy.

A two-link robot arm (links 0.5 m, base at the origin) must move a point human to a hidden target
at (d cos alpha_H, d sin alpha_H), d = 0.6. The human knows alpha_H; the robot does not. While the
fingertip touches the human (closer than 0.06 m) the human is carried along with the fingertip
and pushes with force k_H (cos(alpha_H + pi/2), sin(alpha_H + pi/2)), modelled kinematically as a
displacement of 0.02 k_H m per step, so the push direction, 90 degrees from the target, is what
reveals alpha_H (thesis Fig. 5.4). The human may also move themself by up to 0.01 m per step (their
action, 0.01 a_human). 40 steps per episode.

Hidden parameters: alpha_H in [-pi, pi], k_H in [0.5, 1.5] sampled per episode (`alpha_range`,
`k_range`), or fixed with `alpha_h` / `k_h` for one human of a population; they and c_p are in
`reset`'s and each step's `info` (`alpha_h`, `k_h`, `human_action_penalty`).

Reward terms, with weights from `reward_weights` (a mapping overriding `WEIGHTS`): distance
-w |human - target| (1), action -w |a_robot|^2 (0.01), human_action -c_p |a_human|^2 (thesis
eq. 5.3, on the human's action as the policy outputs it, clipped to [-1, 1]; c_p =
`human_action_penalty`). Success: the human is within 0.1 m of the target (the step's value; an
episode's success is its last step's).

Observations. Robot (11): cos and sin of the 2 joint angles (4), fingertip (2), human position
(2), the human's displacement over the last step (2), contact flag (1). Human (7): own position
(2), target - position (2), fingertip - position (2), contact flag (1).
"""

from __future__ import annotations

import numpy as np

from hrirobust.envs.assistive.core import StepOut, TwoAgentEnv, TwoAgentVecEnv, resolve_weights

LINK = 0.5
TARGET_DIST = 0.6
CONTACT = 0.06
PUSH = 0.02
HUMAN_STEP = 0.01
ROBOT_STEP = 0.1
SUCCESS = 0.1
REWARD_TERMS = ("reward_distance", "reward_action", "reward_human_action")
WEIGHTS = {"distance": 1.0, "action": 0.01}
FEATURES = (("human_minus_target_x", "causal"), ("human_minus_target_y", "causal"), ("action_0", "causal"),
            ("action_1", "causal"), ("fingertip_x", "distractor"), ("fingertip_y", "distractor"),
            ("human_x", "distractor"), ("human_y", "distractor"), ("contact", "indicator"))


def fingertip(q: np.ndarray) -> np.ndarray:
    """(N, 2) fingertip positions of joint angles (N, 2)."""
    a1, a12 = q[:, 0], q[:, 0] + q[:, 1]
    return LINK * np.stack([np.cos(a1) + np.cos(a12), np.sin(a1) + np.sin(a12)], 1)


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

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, autoreset: bool = True,
                 render_mode: str | None = None, alpha_range: tuple[float, float] = (-np.pi, np.pi),
                 k_range: tuple[float, float] = (0.5, 1.5), alpha_h: float | None = None,
                 k_h: float | None = None, human_action_penalty: float = 0.0,
                 reward_weights: str | dict | None = None):
        self.alpha_range, self.k_range = tuple(map(float, alpha_range)), tuple(map(float, k_range))
        self.alpha_fixed, self.k_fixed = alpha_h, k_h
        self.c_p = float(human_action_penalty)
        self.weights = resolve_weights(reward_weights, WEIGHTS, {"default": WEIGHTS})
        super().__init__(num_envs, max_episode_steps, autoreset, render_mode)
        n = self.num_envs
        self.q, self.h, self.dh = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2))
        self.alpha, self.k = np.zeros(n), np.zeros(n)
        self.c_p_rows = np.full(n, self.c_p)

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

    def _observe(self) -> dict[str, np.ndarray]:
        tip = fingertip(self.q)
        c = self._contact(tip)[:, None].astype(float)
        robot = np.concatenate([np.cos(self.q), np.sin(self.q), tip, self.h, self.dh, c], 1)
        human = np.concatenate([self.h, self.target - self.h, tip - self.h, c], 1)
        return {"robot": robot, "human": human}

    def _advance(self, a_robot: np.ndarray, a_human: np.ndarray) -> StepOut:
        tip0 = fingertip(self.q)
        touching = self._contact(tip0)
        self.q[:, 0] = (self.q[:, 0] + ROBOT_STEP * a_robot[:, 0] + np.pi) % (2 * np.pi) - np.pi
        self.q[:, 1] = np.clip(self.q[:, 1] + ROBOT_STEP * a_robot[:, 1], -2.8, 2.8)
        tip1 = fingertip(self.q)
        push = PUSH * self.k[:, None] * np.stack([np.cos(self.alpha + np.pi / 2), np.sin(self.alpha + np.pi / 2)], 1)
        move = touching[:, None] * (tip1 - tip0 + push) + HUMAN_STEP * a_human
        self.h = np.clip(self.h + move, -1.2, 1.2)
        self.dh = move
        diff = self.h - self.target
        dist = np.linalg.norm(diff, axis=1)
        terms = {
            "reward_distance": -self.weights["distance"] * dist,
            "reward_action": -self.weights["action"] * np.square(a_robot).sum(1),
            "reward_human_action": -self.c_p_rows * np.square(a_human).sum(1),
        }
        c = self._contact(tip1)
        features = np.concatenate([diff, a_robot, tip1, self.h, c[:, None]], 1).astype(np.float32)
        extra = {"distance": dist, "contact": c}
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
