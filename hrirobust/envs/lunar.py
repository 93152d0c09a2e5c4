"""`hrirobust/LunarLander-v0`: gymnasium's LunarLander (discrete) with named features (§3.6).

Features (thesis §3.6): causal — x, y, vx, vy, angle, left/right leg contact, action;
distractor — angular velocity. Observations are gymnasium's 8-dim state.

True reward = named terms (`info["reward_terms"]`) that sum to the step reward:

* `shaping` = S(s') - S(s), S = -100 |(x, y)| - 100 |(vx, vy)| - 100 |angle| + 10 leg_l + 10 leg_r
  (the thesis' shaped reward, which is gymnasium's shaping);
* `fuel_main` = -0.3 when the main engine fires, `fuel_side` = -0.03 for a side engine (the
  thesis' "-0.3 (action)", with gymnasium's side-engine cost);
* `terminal` = +100 when the lander comes to rest, -100 when it crashes or leaves the screen.
  Gymnasium *replaces* the last step's reward by ±100; here it is added, so the reward stays a
  sum of its terms. Returns differ from gymnasium's only on that step; 200 still means landed.

Success: the lander came to rest between the flags (|x| <= 0.2).

Needs Box2D (`pip install "gymnasium[box2d]"`); without it the env is still registered and
making it raises a one-line error that says so.
"""

from __future__ import annotations

import numpy as np

from hrirobust.core.errors import UsageError

ENV_ID = "hrirobust/LunarLander-v0"
EPISODE_STEPS = 1000
FEATURE_NAMES = ("x", "y", "vx", "vy", "angle", "leg_left", "leg_right", "action", "angular_velocity")
FEATURE_TAGS = ("causal",) * 8 + ("distractor",)
REWARD_TERMS = ("shaping", "fuel_main", "fuel_side", "terminal")
PAD_HALF_WIDTH = 0.2


def shaping_potential(obs: np.ndarray) -> np.ndarray:
    """S(s) for observations (..., 8)."""
    o = np.asarray(obs, dtype=np.float64)
    return (-100 * np.hypot(o[..., 0], o[..., 1]) - 100 * np.hypot(o[..., 2], o[..., 3])
            - 100 * np.abs(o[..., 4]) + 10 * o[..., 6] + 10 * o[..., 7])


def lunar_features(obs: np.ndarray, action: int) -> np.ndarray:
    o = np.asarray(obs, dtype=np.float32)
    return np.array([o[0], o[1], o[2], o[3], o[4], o[6], o[7], float(action), o[5]], dtype=np.float32)


try:
    from gymnasium.envs.box2d.lunar_lander import LunarLander as _LunarLander
except Exception:  # Box2D missing: gymnasium raises DependencyNotInstalled
    _LunarLander = None


if _LunarLander is not None:

    class LunarLanderEnv(_LunarLander):
        """Discrete LunarLander with named features and reward terms in `info`."""

        feature_names = FEATURE_NAMES
        feature_tags = FEATURE_TAGS
        reward_terms = REWARD_TERMS

        def __init__(self, **kwargs):
            kwargs["continuous"] = False
            super().__init__(**kwargs)
            self._prev_obs = None

        def reset(self, *, seed=None, options=None):
            self._prev_obs = None  # gymnasium's reset calls step(0) itself: pass that through
            obs, info = super().reset(seed=seed, options=options)
            self._prev_obs = obs
            return obs, info

        def step(self, action):
            if self._prev_obs is None:
                return super().step(action)
            a = int(action)
            obs, _, terminated, truncated, info = super().step(a)
            rest = not self.lander.awake
            crash = self.game_over or abs(float(obs[0])) >= 1.0
            terms = {
                "shaping": float(shaping_potential(obs) - shaping_potential(self._prev_obs)),
                "fuel_main": -0.3 if a == 2 else 0.0,
                "fuel_side": -0.03 if a in (1, 3) else 0.0,
                "terminal": 100.0 if rest else (-100.0 if crash else 0.0),
            }
            self._prev_obs = obs
            info = dict(info)
            info["reward_terms"] = terms
            info["features"] = lunar_features(obs, a)
            info["success"] = bool(rest and abs(float(obs[0])) <= PAD_HALF_WIDTH)
            return obs, sum(terms.values()), terminated, truncated, info

else:

    def LunarLanderEnv(**kwargs):  # noqa: N802 - stands in for the class
        raise UsageError(f"--env {ENV_ID} needs Box2D, which is not installed; "
                         "install it with: pip install \"gymnasium[box2d]\"")


def box2d_available() -> bool:
    return _LunarLander is not None


REGISTRATIONS = [
    dict(id=ENV_ID, entry_point="hrirobust.envs.lunar:LunarLanderEnv", max_episode_steps=EPISODE_STEPS)
]
