"""Key features: the parts of the human's observation a naturalness measure sees, per env.

As thesis §6.4 ("How to compute the natural-adversarial curve on a new domain": robot pose,
velocities and contact forces; observation-only, memory-less discriminator) asks, they are read
from the human's observation before and after each step, so the adversary's PPO can compute
them from its own transitions. Per env (`KEY_FEATURES`):

* ItchScratching-v0 (human obs 34): robot pose = tool position and orientation (7); human pose =
  10 arm joint angles and the shoulder, elbow and wrist positions (19); velocities (per step) of
  the tool position and of the joint angles (13); contact forces = robot force on the human and
  tool force at the itch (2). 41 features. Left out: the itch target and tool - target, which
  carry the hidden itch point rather than how the person moves.
* AssistiveReacher-v0 (human obs 7): fingertip (the robot's pose, from fingertip - human + human)
  and human position (4), their per-step velocities (4), contact flag (1). 9 features. Left out:
  target - human (the hidden target).
* Feeding-v0 (human obs 10): spoon position (3), head joint angles (3), their per-step velocities
  (6), robot force on the person (1). 13 features. Left out: spoon - mouth.

Velocities need the observation after the step; with autoreset envs, pass the final observation
of an episode's last step, not the next episode's first.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from hrirobust.core.errors import UsageError
from hrirobust.core.trajectories import PairTrajectories

if TYPE_CHECKING:
    from hrirobust.rigid.measures import Measure

__all__ = ["KeySpec", "KEY_FEATURES", "key_feature_names", "key_features_from_obs", "key_features",
           "state_cost_fn", "check_compatible"]


@dataclasses.dataclass(frozen=True)
class KeySpec:
    """Which columns of the human observation are key features: `state` columns as they are,
    `velocity` columns as (next - now) per step; `derived(obs) -> (..., k)` adds computed ones."""

    state: tuple[tuple[str, int], ...]
    velocity: tuple[tuple[str, int], ...]
    derived: tuple[str, ...] = ()
    derive: Callable[[np.ndarray], np.ndarray] | None = None
    derived_velocity: bool = False


def _cols(prefix: str, start: int, n: int, names: Sequence[str] | None = None) -> tuple[tuple[str, int], ...]:
    names = names if names is not None else [str(i) for i in range(n)]
    return tuple((f"{prefix}_{s}", start + i) for i, s in enumerate(names))


_ITCH_JOINTS = ("pecs_x", "pecs_y", "pecs_z", "shoulder_x", "shoulder_y", "shoulder_z", "elbow", "forearm_roll",
                "wrist_x", "wrist_y")
_XYZ = ("x", "y", "z")

KEY_FEATURES: dict[str, KeySpec] = {
    "hrirobust/ItchScratching-v0": KeySpec(
        state=(_cols("tool_pos", 0, 3, _XYZ) + _cols("tool_orient", 3, 4, "wxyz") + _cols("joint", 13, 10, _ITCH_JOINTS)
               + _cols("shoulder_pos", 23, 3, _XYZ) + _cols("elbow_pos", 26, 3, _XYZ) + _cols("wrist_pos", 29, 3, _XYZ)
               + (("force_on_human", 32), ("force_at_target", 33))),
        velocity=_cols("vel_tool_pos", 0, 3, _XYZ) + _cols("vel_joint", 13, 10, _ITCH_JOINTS)),
    "hrirobust/AssistiveReacher-v0": KeySpec(
        state=_cols("human_pos", 0, 2, "xy") + (("contact", 6),),
        velocity=_cols("vel_human_pos", 0, 2, "xy"),
        derived=("fingertip_x", "fingertip_y"),
        derive=lambda o: o[..., 4:6] + o[..., 0:2],
        derived_velocity=True),
    "hrirobust/Feeding-v0": KeySpec(
        state=_cols("spoon_pos", 3, 3, _XYZ) + _cols("head_joint", 0, 3, _XYZ) + (("force_on_human", 9),),
        velocity=_cols("vel_spoon_pos", 3, 3, _XYZ) + _cols("vel_head_joint", 0, 3, _XYZ)),
}


def _spec(env_id: str) -> KeySpec:
    if env_id not in KEY_FEATURES:
        raise UsageError(f"no naturalness key features for env {env_id!r}; RIGID supports "
                         f"{', '.join(KEY_FEATURES)}")
    return KEY_FEATURES[env_id]


def key_feature_names(env_id: str) -> tuple[str, ...]:
    """Names of the key features of `env_id`, in column order."""
    s = _spec(env_id)
    names = [n for n, _ in s.state] + list(s.derived) + [n for n, _ in s.velocity]
    if s.derived_velocity:
        names += [f"vel_{n}" for n in s.derived]
    return tuple(names)


def key_features_from_obs(env_id: str, human_obs: np.ndarray, human_next_obs: np.ndarray) -> np.ndarray:
    """(..., F) float32 key features from the human's observation before and after each step."""
    s = _spec(env_id)
    o, o2 = np.asarray(human_obs, np.float32), np.asarray(human_next_obs, np.float32)
    if o.shape != o2.shape:
        raise ValueError(f"human_obs {o.shape} and human_next_obs {o2.shape} differ")
    need = 1 + max(c for _, c in s.state + s.velocity)
    if o.shape[-1] < need:
        raise UsageError(f"the human observation has {o.shape[-1]} dims but {env_id}'s key features need {need}; "
                         "the trajectories are not from this env")
    parts = [o[..., [c for _, c in s.state]]]
    if s.derive is not None:
        parts.append(s.derive(o))
    vel = [c for _, c in s.velocity]
    parts.append(o2[..., vel] - o[..., vel])
    if s.derived_velocity and s.derive is not None:
        parts.append(s.derive(o2) - s.derive(o))
    return np.concatenate(parts, -1).astype(np.float32)


def key_features(trajs: PairTrajectories) -> np.ndarray:
    """(N_real_steps, F) key features of every real step of a two-agent rollout artifact."""
    x = key_features_from_obs(trajs.env_id, trajs.human_obs, trajs.human_next_obs)
    return np.ascontiguousarray(x[trajs.mask])


def state_cost_fn(measure: Measure, env_id: str) -> Callable[..., np.ndarray]:
    """`fn(obs, action, next_obs, features) -> (N,)` the measure's cost of the human's transitions
    (the `RewardFn` signature, on the human agent's observations)."""
    names = key_feature_names(env_id)
    if len(names) != measure.n_features:
        raise UsageError(f"the measure has {measure.n_features} features but {env_id} has {len(names)}; "
                         "train it on this env's trajectories")

    def fn(obs, action, next_obs, features=None):
        return measure.cost(key_features_from_obs(env_id, obs, next_obs))

    return fn


def check_compatible(canonical: PairTrajectories, other: PairTrajectories, what: str = "--other") -> None:
    """UsageError unless `other` is from the same env as `canonical`, with the same observations."""
    if other.env_id != canonical.env_id:
        raise UsageError(f"{what} is from {other.env_id} but the canonical data is from {canonical.env_id}; "
                         "give trajectories of the same env")
    if other.human_obs.shape[-1] != canonical.human_obs.shape[-1]:
        raise UsageError(f"{what} has human observations of {other.human_obs.shape[-1]} dims, the canonical "
                         f"data {canonical.human_obs.shape[-1]}; give trajectories of the same env settings")
