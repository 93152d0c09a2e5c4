"""EPIC distance between two rewards (Gleave et al. 2021, "Quantifying differences in reward
functions") and `reward-eval epic`.

Each reward is canonicalised on a coverage distribution,
C(R)(s,a,s') = R(s,a,s') + gamma E[R(s',A,S')] - E[R(s,A,S')] - gamma E[R(S,A,S')],
and D = sqrt((1 - rho) / 2), rho the Pearson correlation of the canonical rewards. The same
(A, S') and S samples serve both rewards, so potential shaping cancels exactly.

Rewards are `hrirobust.core.rewards.RewardFn`s, (obs, action, next_obs, features) -> (N,).
Canonicalising evaluates them on transitions that never happened, (s, A, S'), so their features
come from a `FeatureFn` (s, a, s') -> (N, F); without one a reward gets an empty (N, 0) array,
which suits rewards of (s, a, s') alone.

Rewards on feature rows (what reward-fit learns, and the true reward where the env gives it in
closed form) use `FeatureTransitions`: a row's action columns are the action and its other
columns the state after the step, so the features of (s, a, s') are row(a, s').
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence

import numpy as np

from hrirobust.core.config import check_positive
from hrirobust.core.errors import UsageError
from hrirobust.core.rewards import RewardFn
from hrirobust.core.trajectories import Trajectories
from hrirobust.reward.data import load_data, source_name
from hrirobust.reward.model import LoadedReward

FeatureFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""(s, a, s') -> (N, n_features) the features of arbitrary transitions."""


@dataclasses.dataclass(frozen=True)
class EpicConfig:
    gamma: float = 0.99
    """Discount of the canonicalisation."""
    samples: int = 1024
    """Coverage transitions canonicalised."""
    mean_samples: int = 256
    """Samples of (A, S') and S for the expectations."""

    def __post_init__(self):
        if not 0.0 <= self.gamma <= 1.0:
            raise UsageError(f"config key 'epic.gamma' = {self.gamma} must be in [0, 1]")
        check_positive(self, "samples", "mean_samples")


def no_features(s: np.ndarray, a: np.ndarray, s2: np.ndarray) -> np.ndarray:
    """(N, 0): for rewards that read (s, a, s') only."""
    return np.empty((len(s), 0), dtype=np.float32)


def canonicalise(reward: RewardFn, s: np.ndarray, a: np.ndarray, s2: np.ndarray,
                 mean_a: np.ndarray, mean_s2: np.ndarray, mean_s: np.ndarray, gamma: float,
                 features: FeatureFn | None = None) -> np.ndarray:
    """(n,) canonically shaped rewards of n transitions.

    Args:
        s, a, s2: (n, ...) the transitions to canonicalise.
        mean_a, mean_s2: (m, ...) samples of A and S' for the expectations.
        mean_s: (m, ...) samples of S (with mean_a, mean_s2) for the constant term.
        features: the features `reward` reads of any transition (default: none).
    """
    feats = features or no_features
    n, m = len(s), len(mean_a)

    def r(s_: np.ndarray, a_: np.ndarray, s2_: np.ndarray) -> np.ndarray:
        return np.asarray(reward(s_, a_, s2_, feats(s_, a_, s2_)), dtype=np.float64)

    def expect(states: np.ndarray) -> np.ndarray:  # (k,) E_{A,S'}[R(state, A, S')]
        k = len(states)
        big_s = np.repeat(states, m, axis=0)
        big_a = np.tile(mean_a, (k,) + (1,) * (mean_a.ndim - 1))
        big_s2 = np.tile(mean_s2, (k,) + (1,) * (mean_s2.ndim - 1))
        return r(big_s, big_a, big_s2).reshape(k, m).mean(axis=1)

    here = r(s, a, s2)
    const = float(r(mean_s, mean_a, mean_s2).mean())
    chunk = max(1, 200_000 // max(m, 1))
    e_next = np.concatenate([expect(s2[i:i + chunk]) for i in range(0, n, chunk)])
    e_here = np.concatenate([expect(s[i:i + chunk]) for i in range(0, n, chunk)])
    return here + gamma * e_next - e_here - gamma * const


def pearson_distance(x: np.ndarray, y: np.ndarray) -> float:
    """sqrt((1 - rho) / 2); a constant reward has no direction, so its distance is 0.5 by convention."""
    sx, sy = x.std(), y.std()
    if sx < 1e-12 or sy < 1e-12:
        return 0.5
    rho = float(np.mean((x - x.mean()) * (y - y.mean())) / (sx * sy))
    return float(np.sqrt(max(0.0, 1.0 - min(rho, 1.0)) / 2.0))


def epic_distance(reward_a: RewardFn, reward_b: RewardFn, s: np.ndarray, a: np.ndarray,
                  s2: np.ndarray, rng: np.random.Generator, gamma: float = 0.99,
                  n_samples: int = 512, n_mean: int = 256, features: FeatureFn | None = None) -> float:
    """EPIC distance of two rewards on the coverage transitions (s, a, s').

    `n_samples` transitions are canonicalised, with `n_mean` samples of A, S' and S (drawn
    independently from the coverage marginals) for the expectations. `features` gives the
    features both rewards read of any transition; without it they get an (N, 0) array.
    """
    n = len(s)
    if n < 2:
        raise UsageError("EPIC needs at least 2 coverage transitions; give more --coverage data")
    pick = rng.choice(n, size=min(n_samples, n), replace=False)
    states = np.concatenate([s, s2])  # the state marginal: both ends of every transition
    ia = rng.choice(n, size=n_mean)
    js2, js = rng.choice(len(states), size=n_mean), rng.choice(len(states), size=n_mean)
    args = (a[ia], states[js2], states[js], gamma, features)
    ca = canonicalise(reward_a, s[pick], a[pick], s2[pick], *args)
    cb = canonicalise(reward_b, s[pick], a[pick], s2[pick], *args)
    return pearson_distance(ca, cb)


@dataclasses.dataclass(frozen=True)
class FeatureTransitions:
    """Coverage transitions in feature space; the features of (s, a, s') are row(a, s')."""

    s: np.ndarray
    """(n, n_state) state columns of the previous step's row."""
    a: np.ndarray
    """(n, n_action) action columns of this step's row."""
    s2: np.ndarray
    """(n, n_state) state columns of this step's row."""
    action_cols: np.ndarray
    state_cols: np.ndarray
    n_features: int

    def features(self, s: np.ndarray, a: np.ndarray, s2: np.ndarray) -> np.ndarray:
        """(n, n_features) the feature rows of transitions (a `FeatureFn`)."""
        x = np.empty((len(a), self.n_features), dtype=np.float32)
        x[:, self.action_cols] = a
        x[:, self.state_cols] = s2
        return x


def action_columns(trajs: Trajectories) -> np.ndarray:
    """Feature columns that equal one of the action components on every real step."""
    m = trajs.mask
    f = trajs.features[m]  # (steps, F)
    act = trajs.actions[m].astype(np.float32)  # (steps, A)
    cols = [c for c in range(f.shape[1]) if any(np.allclose(f[:, c], act[:, k], atol=1e-6)
                                              for k in range(act.shape[1]))]
    return np.asarray(cols, dtype=np.int64)


def feature_transitions(trajs: Trajectories) -> FeatureTransitions:
    """Steps t >= 1 of every episode as (state of row t-1, action of row t, state of row t)."""
    acols = action_columns(trajs)
    scols = np.setdiff1d(np.arange(trajs.features.shape[2]), acols)
    f = trajs.features
    valid = trajs.mask.copy()
    valid[:, 0] = False  # no previous row
    prev = np.roll(f, 1, axis=1)
    return FeatureTransitions(s=prev[valid][:, scols], a=f[valid][:, acols], s2=f[valid][:, scols],
                              action_cols=acols, state_cols=scols, n_features=f.shape[2])


def on_features(f: Callable[[np.ndarray], np.ndarray]) -> RewardFn:
    """The RewardFn of a per-step reward of feature rows f: (N, n_features) -> (N,)."""
    return lambda obs, action, next_obs, features: f(features)


ITCH_ROBOT_ONLY = "hrirobust/ItchScratchingStaticHuman-v0"


def true_reward_on_features(env_id: str, feature_names: Sequence[str],
                            reward_weights: str | dict | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """The env's true per-step reward as a function of feature rows, where it has a closed form.

    `reward_weights` (itch only): the env's `reward_weights` argument (a preset name or a mapping);
    None takes the weights the env id is registered with (the defaults for the static-human id).
    """
    names = list(feature_names)
    if env_id == ITCH_ROBOT_ONLY:
        return _itch_true_reward(names, reward_weights if reward_weights is not None else _registered_weights(env_id))
    if reward_weights is not None:
        raise UsageError(f"--reward true: reward weights apply to {ITCH_ROBOT_ONLY} only, not {env_id}")
    if env_id == "hrirobust/Reacher-v0":
        from hrirobust.envs.reacher import reacher_reward_terms

        di = [names.index(n) for n in ("diff_x", "diff_y", "diff_z")]
        ai = [names.index(n) for n in ("torque_1", "torque_2")]

        def reacher(x: np.ndarray) -> np.ndarray:
            terms = reacher_reward_terms(x[:, di].astype(np.float64), x[:, ai].astype(np.float64))
            return sum(terms.values())

        return reacher
    if env_id == "hrirobust/FeedingStaticHuman-v0":
        return _feeding_true_reward(names)
    if env_id == "hrirobust/ItchScratching-v0":
        raise UsageError(
            f"--reward true: {env_id}'s reward has the human's action term, which is not a feature; "
            f"use the robot-only {ITCH_ROBOT_ONLY} (closed form) or compare two learned rewards"
        )
    raise UsageError(
        f"--reward true: {env_id} has no closed-form true reward on its features (its reward "
        "depends on the previous state); compare two learned rewards instead"
    )


def _registered_weights(env_id: str):
    """The `reward_weights` an env id is registered with (None: the task's defaults)."""
    import gymnasium as gym

    from hrirobust.envs import register_envs

    register_envs()
    return (gym.spec(env_id).kwargs or {}).get("reward_weights")


def _itch_true_reward(names: list[str], reward_weights) -> Callable[[np.ndarray], np.ndarray]:
    """Itch Scratching's robot reward terms (`hrirobust.envs.assistive.itch`) recomputed from one
    feature row, with the env's weights. The human's action term is zero for the static person
    of ItchScratchingStaticHuman-v0 (zero actions), so it is left out."""
    from hrirobust.envs.assistive.core import CONTROL_DT, resolve_weights
    from hrirobust.envs.assistive.itch import FORCE_LIMIT, PRESETS, WEIGHTS

    w = resolve_weights(reward_weights, WEIGHTS, PRESETS)
    need = ("force_at_target", "force_nonarm", "scratched", "robot_force_on_human")
    missing = [n for n in need if n not in names]
    if missing:
        raise UsageError(
            f"--reward true: these {ITCH_ROBOT_ONLY} features lack {', '.join(missing)} (made before they "
            "were features); regenerate the data (prefs-generate, or roll the policy out again)"
        )
    col, diff, act, tool, prev = _tool_columns(names, "tool")

    def itch(x: np.ndarray) -> np.ndarray:
        x = x.astype(np.float64)
        f_t, f_h = x[:, col["force_at_target"]], x[:, col["robot_force_on_human"]]
        return (-w["distance"] * np.linalg.norm(x[:, diff], axis=1)
                - w["action"] * np.linalg.norm(x[:, act], axis=1)
                + w["scratch"] * x[:, col["scratched"]]
                - w["velocity"] * np.linalg.norm(x[:, tool] - x[:, prev], axis=1) / CONTROL_DT
                - w["force_nontarget"] * np.maximum(f_h - f_t, 0.0)
                - w["high_force"] * f_t * (f_t >= FORCE_LIMIT)
                - w["contact_nonarm"] * x[:, col["force_nonarm"]])

    return itch


def _tool_columns(names: list[str], tool: str) -> tuple[dict[str, int], list[int], list[int], list[int], list[int]]:
    """Column indices in an assistive task's feature rows: {name: index}, then (x, y, z) of
    `tool` - target, the robot's 7 actions, `tool`'s position and its previous position."""
    col = {n: i for i, n in enumerate(names)}
    xyz = lambda fmt: [col[fmt.format(c)] for c in "xyz"]  # noqa: E731
    return (col, xyz(tool + "_minus_target_{}"), [col[f"action_{i}"] for i in range(7)],
            xyz(tool + "_pos_{}"), xyz("prev_" + tool + "_pos_{}"))


def _feeding_true_reward(names: list[str]) -> Callable[[np.ndarray], np.ndarray]:
    """Feeding's reward terms (`hrirobust.envs.assistive.feeding`) recomputed from one feature
    row: every term is a function of that row (the row carries the previous spoon position). The
    human's action term is zero for the static person of FeedingStaticHuman-v0."""
    from hrirobust.envs.assistive.core import CONTROL_DT
    from hrirobust.envs.assistive.feeding import FORCE_LIMIT

    col, diff, act, spoon, prev = _tool_columns(names, "spoon")

    def feeding(x: np.ndarray) -> np.ndarray:
        x = x.astype(np.float64)
        f_s, f_rh = x[:, col["spoon_force_on_human"]], x[:, col["robot_force_on_human"]]
        return (-np.linalg.norm(x[:, diff], axis=1) - 0.01 * np.linalg.norm(x[:, act], axis=1)
                + 20.0 * x[:, col["foods_in_mouth"]] - 5.0 * x[:, col["foods_on_floor"]]
                - 0.25 * np.linalg.norm(x[:, spoon] - x[:, prev], axis=1) / CONTROL_DT
                - 0.01 * np.maximum(f_rh - f_s, 0.0) - 0.05 * f_s * (f_s >= FORCE_LIMIT)
                - x[:, col["foods_hit_human"]] - x[:, col["sum_food_mouth_vel"]])

    return feeding


def _reward_fn(spec: str, env_id: str, names: Sequence[str]) -> tuple[RewardFn, str]:
    """A `--reward` (an artifact path or "true") as a RewardFn on this data, and its name."""
    if spec == "true":
        return on_features(true_reward_on_features(env_id, names)), "true"
    rew = LoadedReward(spec)
    rew.check_env(env_id, "--reward")
    rew.check_features(names)
    return rew.reward_fn(), source_name(spec)


def epic_on_coverage(rewards: Sequence[str], coverage: Sequence[str | os.PathLike], cfg: EpicConfig,
                     rng: np.random.Generator, episodes: int = 50) -> dict:
    """`epic/A~B@C`: EPIC distance between two rewards (artifact paths or "true") on each
    coverage data source C (policy sources are rolled out for `episodes` episodes)."""
    if len(rewards) != 2:
        raise UsageError(f"reward-eval epic compares two rewards; got {len(rewards)} --reward (give two; "
                         "'true' is the env's true reward)")
    if not coverage:
        raise UsageError("reward-eval epic needs --coverage data (prefs, trajectories or policy artifacts)")
    first = next((r for r in rewards if r != "true"), None)
    env_id = LoadedReward(first).env_id if first else None
    out: dict = {}
    for c in coverage:
        trajs = load_data(c, episodes, rng, "--coverage")
        if env_id is not None and trajs.env_id != env_id:
            raise UsageError(f"--coverage {c} holds {trajs.env_id!r} episodes, but --reward {first} "
                             f"was learned on {env_id!r}")
        ft = feature_transitions(trajs)
        (fa, na), (fb, nb) = (_reward_fn(r, trajs.env_id, trajs.feature_names) for r in rewards)
        d = epic_distance(fa, fb, ft.s, ft.a, ft.s2, rng, gamma=cfg.gamma, n_samples=cfg.samples,
                          n_mean=cfg.mean_samples, features=ft.features)
        out[f"epic/{na}~{nb}@{source_name(c)}"] = d
    return out
