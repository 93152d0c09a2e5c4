"""A scripted Reacher expert (Jacobian-transpose PD control), for when no trained one exists.

Acts like a `Policy` for `rollout` (`act(obs, deterministic, rng)`, `obs_dim`, `env_id`). It is
a stand-in expert for benchmarks and smoke runs; the thesis' pipeline uses an RL expert.
"""

from __future__ import annotations

import numpy as np

L1, L2 = 0.1, 0.11  # link lengths of gymnasium's reacher.xml (shoulder-elbow, elbow-fingertip)


class ReacherPD:
    """tau = -kp J(q)^T (fingertip - target) - kd qdot, clipped to the action box."""

    env_id = "hrirobust/Reacher-v0"
    obs_dim = 10
    discrete = False

    def __init__(self, kp: float = 60.0, kd: float = 0.2):
        self.kp, self.kd = kp, kd

    def act(self, obs: np.ndarray, deterministic: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float64).reshape(-1, self.obs_dim)
        c1, c2, s1, s2 = o[:, 0], o[:, 1], o[:, 2], o[:, 3]
        qdot, diff = o[:, 6:8], o[:, 8:10]
        c12, s12 = c1 * c2 - s1 * s2, s1 * c2 + c1 * s2  # cos/sin(q1 + q2)
        j11, j12 = -L1 * s1 - L2 * s12, -L2 * s12
        j21, j22 = L1 * c1 + L2 * c12, L2 * c12
        tau1 = -self.kp * (j11 * diff[:, 0] + j21 * diff[:, 1]) - self.kd * qdot[:, 0]
        tau2 = -self.kp * (j12 * diff[:, 0] + j22 * diff[:, 1]) - self.kd * qdot[:, 1]
        return np.clip(np.stack([tau1, tau2], axis=1), -1.0, 1.0).astype(np.float32)
