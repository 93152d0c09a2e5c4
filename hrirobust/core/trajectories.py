"""Trajectory sets: the data type that rollouts, preference datasets and diagnostics share.

Stored as an artifact of kind "trajectories" (arrays in `trajectories.npz`, names and tags in
the manifest's meta). Episodes are padded to the longest; `lengths` says how many steps are real.
`PairTrajectories` (kind "pair-trajectories") holds a robot's and a human's episodes together in a
two-agent task, with contact forces, reward terms and hidden parameters.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable
from typing import Any

import numpy as np

from hrirobust.core.artifacts import check_arrays, load_artifact, write_artifact
from hrirobust.core.errors import UsageError

KIND = "trajectories"
SCHEMA = 1


def check_episode_arrays(arrays: dict[str, np.ndarray], meta: dict[str, Any], where: str,
                         steps: tuple[str, ...], episodes: tuple[str, ...], optional: tuple[str, ...] = ()) -> None:
    """Check a padded episode set's arrays against each other before anything is built from them
    (`core.artifacts.check_arrays`): `rewards` is (n, T); every name in `steps` is (n, T, ...),
    every name in `episodes` (and in `optional`, where present) is (n, ...), with `lengths`,
    `success` and `epsilon` (n,); `lengths` lie in [0, T]; n and T match the manifest's `n` and
    `horizon` where it records them. A damaged array is a one-line UsageError, never trained on."""
    flat = ("lengths", "success", "epsilon")
    shapes: dict[str, tuple] = {"rewards": ("N", "T")}
    shapes.update({k: ("N", "T", ...) for k in steps})
    shapes.update({k: ("N",) if k in flat else ("N", ...) for k in (*episodes, *(o for o in optional if o in arrays))})
    check_arrays(arrays, shapes, where)
    n, t = arrays["rewards"].shape
    for key, v in (("n", n), ("horizon", t)):
        rec = meta.get(key)
        if isinstance(rec, int) and not isinstance(rec, bool) and rec != v:
            raise UsageError(f"{where}: array 'rewards' holds {v} {'episodes' if key == 'n' else 'steps'}, but the "
                             f"manifest records {key} = {rec}; re-create the artifact")
    lengths = arrays["lengths"]
    if lengths.size and (lengths.min() < 0 or lengths.max() > t):
        raise UsageError(f"{where}: array 'lengths' holds episode lengths outside [0, {t}] (the steps of "
                         "'rewards'); re-create the artifact")


TRAJECTORY_STEPS = ("obs", "actions", "next_obs", "features")


class _Episodes:
    """What every padded episode set has: `rewards` (n, T), `lengths` (n,), `features` and
    their names and tags."""

    rewards: np.ndarray
    lengths: np.ndarray
    features: np.ndarray
    feature_names: tuple[str, ...]
    feature_tags: tuple[str, ...]

    def _check_features(self) -> None:
        if self.features.shape[2] != len(self.feature_names) or len(self.feature_names) != len(self.feature_tags):
            raise ValueError("features, feature_names and feature_tags disagree in size")

    def __len__(self) -> int:
        return self.rewards.shape[0]

    @property
    def mask(self) -> np.ndarray:
        """(n, T) True on real steps."""
        return np.arange(self.rewards.shape[1])[None, :] < self.lengths[:, None]

    @property
    def returns(self) -> np.ndarray:
        """(n,) true return of each episode."""
        return (self.rewards * self.mask).sum(axis=1)


@dataclasses.dataclass(frozen=True)
class Trajectories(_Episodes):
    """A batch of episodes, padded along time."""

    obs: np.ndarray
    """(n, T, obs_dim) observation before each step."""
    actions: np.ndarray
    """(n, T, act_dim) actions (discrete actions as (n, T, 1) integers)."""
    next_obs: np.ndarray
    """(n, T, obs_dim) observation after each step."""
    features: np.ndarray
    """(n, T, n_features) the env's named per-step features."""
    rewards: np.ndarray
    """(n, T) true per-step rewards."""
    lengths: np.ndarray
    """(n,) number of real steps of each episode."""
    feature_names: tuple[str, ...]
    feature_tags: tuple[str, ...]
    env_id: str
    success: np.ndarray | None = None
    """(n,) bool success of each episode, when the env defines success."""
    epsilon: np.ndarray | None = None
    """(n,) noise level each episode was generated with, when known."""

    def __post_init__(self):
        n, t = self.rewards.shape
        for name in ("obs", "actions", "next_obs", "features"):
            a = getattr(self, name)
            if a.ndim != 3 or a.shape[:2] != (n, t):
                raise ValueError(f"{name} has shape {a.shape}, expected ({n}, {t}, ...)")
        if self.lengths.shape != (n,):
            raise ValueError(f"lengths has shape {self.lengths.shape}, expected ({n},)")
        self._check_features()

    def subset(self, idx: Any) -> Trajectories:
        idx = np.asarray(idx)
        opt = {k: (None if getattr(self, k) is None else getattr(self, k)[idx]) for k in ("success", "epsilon")}
        return dataclasses.replace(
            self, obs=self.obs[idx], actions=self.actions[idx], next_obs=self.next_obs[idx],
            features=self.features[idx], rewards=self.rewards[idx], lengths=self.lengths[idx], **opt,
        )

    @staticmethod
    def concat(parts: Iterable[Trajectories]) -> Trajectories:
        parts = list(parts)
        t = max(p.rewards.shape[1] for p in parts)

        def pad(a: np.ndarray) -> np.ndarray:
            w = [(0, 0)] * a.ndim
            w[1] = (0, t - a.shape[1])
            return np.pad(a, w)

        first = parts[0]
        opt = {}
        for k in ("success", "epsilon"):
            vals = [getattr(p, k) for p in parts]
            opt[k] = None if any(v is None for v in vals) else np.concatenate(vals)
        return Trajectories(
            obs=np.concatenate([pad(p.obs) for p in parts]),
            actions=np.concatenate([pad(p.actions) for p in parts]),
            next_obs=np.concatenate([pad(p.next_obs) for p in parts]),
            features=np.concatenate([pad(p.features) for p in parts]),
            rewards=np.concatenate([pad(p.rewards) for p in parts]),
            lengths=np.concatenate([p.lengths for p in parts]),
            feature_names=first.feature_names, feature_tags=first.feature_tags, env_id=first.env_id,
            **opt,
        )

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: getattr(self, k) for k in ("obs", "actions", "next_obs", "features", "rewards", "lengths")}
        for k in ("success", "epsilon"):
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        return out

    def meta(self) -> dict[str, Any]:
        return {"env_id": self.env_id, "feature_names": list(self.feature_names),
                "feature_tags": list(self.feature_tags), "n": len(self),
                "horizon": int(self.rewards.shape[1])}

    @staticmethod
    def from_arrays(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Trajectories:
        return Trajectories(
            obs=arrays["obs"], actions=arrays["actions"], next_obs=arrays["next_obs"],
            features=arrays["features"], rewards=arrays["rewards"], lengths=arrays["lengths"],
            feature_names=tuple(meta["feature_names"]), feature_tags=tuple(meta["feature_tags"]),
            env_id=meta["env_id"], success=arrays.get("success"), epsilon=arrays.get("epsilon"),
        )


def save_trajectories(out: str | os.PathLike, trajs: Trajectories, config: Any = None,
                      inputs: Iterable[Any] = (), metrics: dict | None = None) -> None:
    """Write `trajs` as a "trajectories" artifact at `out`."""
    with write_artifact(out, KIND, SCHEMA, config=config, inputs=inputs) as w:
        w.save_npz(trajs.arrays(), "trajectories.npz")
        w.meta.update(trajs.meta())
        w.metrics.update(metrics or {})


def load_trajectories(path: str | os.PathLike, what: str = "--trajectories") -> Trajectories:
    art = load_artifact(path, KIND, SCHEMA, what=what)
    return trajectories_from_npz(art.load_npz("trajectories.npz"), art.meta, f"{what} {path}/trajectories.npz")


def trajectories_from_npz(arrays: dict[str, np.ndarray], meta: dict[str, Any], where: str) -> Trajectories:
    """`Trajectories.from_arrays` of a file's arrays after `check_episode_arrays`; what still disagrees
    (features against the manifest's feature names) is a UsageError naming `where`."""
    check_episode_arrays(arrays, meta, where, TRAJECTORY_STEPS, ("lengths",), ("success", "epsilon"))
    try:
        return Trajectories.from_arrays(arrays, meta)
    except (KeyError, TypeError, ValueError) as e:
        raise UsageError(f"{where}: its arrays do not match its manifest ({e}); re-create the artifact") from e


PAIR_KIND = "pair-trajectories"
PAIR_SCHEMA = 1
AGENTS = ("robot", "human")


@dataclasses.dataclass(frozen=True)
class PairTrajectories(_Episodes):
    """Episodes of a robot and a human acting together in a two-agent task, padded along time.

    Stored as an artifact of kind "pair-trajectories" (arrays in `trajectories.npz`; the dict
    fields under prefixed keys `term/NAME`, `force/NAME`, `param/NAME`). `for_agent` gives one
    agent's view as a `Trajectories`, for the single-agent verbs.
    """

    robot_obs: np.ndarray
    """(n, T, robot_obs_dim) the robot's observation before each step."""
    robot_actions: np.ndarray
    """(n, T, robot_act_dim) the robot's actions, clipped to its action space as the env applies them."""
    robot_next_obs: np.ndarray
    """(n, T, robot_obs_dim) the robot's observation after each step."""
    human_obs: np.ndarray
    """(n, T, human_obs_dim) the human's observation before each step."""
    human_actions: np.ndarray
    """(n, T, human_act_dim) the human's actions (zeros for a static human)."""
    human_next_obs: np.ndarray
    """(n, T, human_obs_dim) the human's observation after each step."""
    features: np.ndarray
    """(n, T, n_features) the env's named per-step features."""
    rewards: np.ndarray
    """(n, T) true per-step rewards (the sum of `reward_terms`)."""
    reward_terms: dict[str, np.ndarray]
    """{term: (n, T)} the named terms of the true reward."""
    forces: dict[str, np.ndarray]
    """{name: (n, T)} per-step contact forces the env reports in `info` (newtons; contact flags
    for a task without forces)."""
    lengths: np.ndarray
    """(n,) number of real steps of each episode."""
    success: np.ndarray
    """(n,) bool success of each episode (its last step's value)."""
    params: dict[str, np.ndarray]
    """{name: (n, ...)} each episode's hidden parameters as it began (itch_s, itch_theta, alpha_h,
    human_action_penalty, ...: the keys of the env's `reset` info)."""
    feature_names: tuple[str, ...]
    feature_tags: tuple[str, ...]
    env_id: str
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    """The task parameters the env was built with (a population member's, when one was given)."""

    def __post_init__(self):
        n, t = self.rewards.shape
        for name in ("robot_obs", "robot_actions", "robot_next_obs", "human_obs", "human_actions",
                     "human_next_obs", "features"):
            a = getattr(self, name)
            if a.ndim != 3 or a.shape[:2] != (n, t):
                raise ValueError(f"{name} has shape {a.shape}, expected ({n}, {t}, ...)")
        for agent in AGENTS:
            o, o2 = getattr(self, f"{agent}_obs"), getattr(self, f"{agent}_next_obs")
            if o.shape != o2.shape:
                raise ValueError(f"{agent}_next_obs has shape {o2.shape}, expected {o.shape}")
        for field in ("reward_terms", "forces"):
            for k, a in getattr(self, field).items():
                if a.shape != (n, t):
                    raise ValueError(f"{field}[{k!r}] has shape {a.shape}, expected ({n}, {t})")
        for k, a in self.params.items():
            if a.ndim < 1 or a.shape[0] != n:
                raise ValueError(f"params[{k!r}] has shape {a.shape}, expected ({n}, ...)")
        for name in ("lengths", "success"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"{name} has shape {getattr(self, name).shape}, expected ({n},)")
        self._check_features()

    def for_agent(self, agent: str) -> Trajectories:
        """One agent's view: its observations and actions with the shared features, rewards,
        lengths and success (what the single-agent verbs read)."""
        if agent not in AGENTS:
            raise ValueError(f"agent {agent!r} is not one of {AGENTS}")
        return Trajectories(
            obs=getattr(self, f"{agent}_obs"), actions=getattr(self, f"{agent}_actions"),
            next_obs=getattr(self, f"{agent}_next_obs"), features=self.features, rewards=self.rewards,
            lengths=self.lengths, feature_names=self.feature_names, feature_tags=self.feature_tags,
            env_id=self.env_id, success=self.success)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {f"{a}_{k}": getattr(self, f"{a}_{k}") for a in AGENTS for k in ("obs", "actions", "next_obs")}
        out.update(features=self.features, rewards=self.rewards, lengths=self.lengths, success=self.success)
        for prefix, d in (("term", self.reward_terms), ("force", self.forces), ("param", self.params)):
            out.update({f"{prefix}/{k}": v for k, v in d.items()})
        return out

    def meta(self) -> dict[str, Any]:
        return {"env_id": self.env_id, "env_kwargs": dict(self.env_kwargs),
                "feature_names": list(self.feature_names), "feature_tags": list(self.feature_tags),
                "reward_terms": list(self.reward_terms), "forces": list(self.forces), "params": list(self.params),
                "n": len(self), "horizon": int(self.rewards.shape[1])}

    @staticmethod
    def from_arrays(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> PairTrajectories:
        def group(prefix: str, names) -> dict[str, np.ndarray]:
            return {k: arrays[f"{prefix}/{k}"] for k in names}

        return PairTrajectories(
            **{f"{a}_{k}": arrays[f"{a}_{k}"] for a in AGENTS for k in ("obs", "actions", "next_obs")},
            features=arrays["features"], rewards=arrays["rewards"], lengths=arrays["lengths"],
            success=arrays["success"], reward_terms=group("term", meta["reward_terms"]),
            forces=group("force", meta["forces"]), params=group("param", meta["params"]),
            feature_names=tuple(meta["feature_names"]), feature_tags=tuple(meta["feature_tags"]),
            env_id=meta["env_id"], env_kwargs=dict(meta.get("env_kwargs") or {}),
        )


def save_pair_trajectories(out: str | os.PathLike, trajs: PairTrajectories, config: Any = None,
                           inputs: Iterable[Any] = (), metrics: dict | None = None) -> None:
    """Write `trajs` as a "pair-trajectories" artifact at `out`."""
    with write_artifact(out, PAIR_KIND, PAIR_SCHEMA, config=config, inputs=inputs) as w:
        w.save_npz(trajs.arrays(), "trajectories.npz")
        w.meta.update(trajs.meta())
        w.metrics.update(metrics or {})


def load_pair_trajectories(path: str | os.PathLike, what: str = "--trajectories") -> PairTrajectories:
    art = load_artifact(path, PAIR_KIND, PAIR_SCHEMA, what=what)
    arrays = art.load_npz("trajectories.npz")
    steps = tuple(f"{a}_{k}" for a in AGENTS for k in ("obs", "actions", "next_obs")) + ("features",)
    groups = tuple(f"{p}/{k}" for p, key in (("term", "reward_terms"), ("force", "forces"), ("param", "params"))
                   for k in (art.meta.get(key) or []) if isinstance(k, str))
    check_episode_arrays(arrays, art.meta, f"{what} {path}/trajectories.npz", steps, ("lengths", "success", *groups))
    try:
        return PairTrajectories.from_arrays(arrays, art.meta)
    except (KeyError, ValueError) as e:
        raise UsageError(f"{what} {path}: its arrays do not match its manifest ({e}); re-create it") from e
