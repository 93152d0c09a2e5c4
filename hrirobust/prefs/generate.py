"""prefs-generate: noise-injected expert rollouts (or RL checkpoints), labelled by a teacher.

The thesis' method: roll an expert out with epsilon-greedy noise for epsilon in
{0, 0.2, ..., 1} (equal numbers of episodes per epsilon), hold out disjoint validation and test
trajectory sets generated the same way, and label all pairs inside each set. The alternative it
compares against (`source="checkpoints"`, Brown et al.'s T-REX) rolls out several policy
checkpoints without noise.

As in the papers, one test set serves every size: the held-out (val, test) trajectories come from
their own random stream, seeded by `seed` alone, so S, M and L of one seed share them (and their
pairs and labels) exactly; `heldout` copies them from another preference set instead. Every split
holds equal numbers of trajectories per noise level (checkpoint), `dataset.stratum_counts`. The
dataset's trajectories are ordered val, test, train (each in blocks per noise level).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from hrirobust.core import progress
from hrirobust.core.config import check_positive
from hrirobust.core.errors import UsageError, warn
from hrirobust.core.trajectories import Trajectories
from hrirobust.prefs.dataset import (
    HELDOUT_LABELS,
    PreferenceDataset,
    check_split_sizes,
    label_splits,
    strata_of,
    stratum_counts,
)
from hrirobust.prefs.teachers import KINDS, make_teacher

SOURCES = ("noise", "checkpoints", "trajectories")
SIZES = {"S": 40, "M": 120, "L": 324}
"""Training-set sizes in trajectories (all pairs: 780, 7,140, 52,326)."""


@dataclasses.dataclass(frozen=True)
class GenerateConfig:
    env: str = "hrirobust/Reacher-v0"
    """Env id; every policy must have been trained on it."""
    size: str = "M"
    """Training trajectories: S (40), M (120), L (324) or a number."""
    val: int = 60
    """Validation trajectories (disjoint from training and test)."""
    test: int = 60
    """Test trajectories (60 give 1,770 pairs)."""
    source: str = "noise"
    """noise: epsilon-greedy rollouts of one expert; checkpoints: plain rollouts of several
    policies; trajectories: label existing trajectory artifacts (no rollouts)."""
    epsilons: tuple[float, ...] = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
    """Noise levels for source=noise (probability of a uniformly random action)."""
    teacher: str = "oracle"
    """oracle, stochastic, myopic, skip, mistakes or equal."""
    beta: float | None = None
    """Stochastic teacher's rationality (preset 1)."""
    gamma: float | None = None
    """Myopic teacher's discount (preset 0.99)."""
    skip_threshold: float | None = None
    """Skip teacher's threshold, a fraction of the mean true return (preset 0.1)."""
    equal_threshold: float | None = None
    """Equal teacher's margin, a fraction of |mean true return| (preset 0.1)."""
    mistake_eps: float | None = None
    """Mistakes teacher's flip probability (preset 0.1)."""
    max_steps: int | None = None
    """Cut episodes at this many steps (default: the env's limit; Reacher 50)."""
    heldout_labels: str = "oracle"
    """Who labels val and test: oracle (the papers' evaluation, default) or teacher (the training
    teacher, from its own random stream)."""
    seed: int = 0
    """Seed of the rollouts, the split and the teacher (held-out and training data draw from
    separate streams of it, so the held-out set does not depend on the size)."""

    def __post_init__(self):
        if self.source not in SOURCES:
            raise UsageError(f"--source {self.source!r} is not one of {', '.join(SOURCES)}")
        if self.teacher not in KINDS:
            raise UsageError(f"--teacher {self.teacher!r} is not one of {', '.join(KINDS)}")
        if not self.epsilons or any(not 0 <= e <= 1 for e in self.epsilons):
            raise UsageError(f"--epsilons {','.join(map(str, self.epsilons))}: give values in [0, 1]")
        if self.heldout_labels not in HELDOUT_LABELS:
            raise UsageError(f"--heldout-labels {self.heldout_labels!r} is not one of {', '.join(HELDOUT_LABELS)}")
        check_positive(self, "max_steps")
        n_train(self.size)

    @property
    def n_total(self) -> int:
        return n_train(self.size) + self.val + self.test


def n_train(size: str) -> int:
    s = str(size).strip().upper()
    if s in SIZES:
        return SIZES[s]
    if s.isdigit() and int(s) >= 2:
        return int(s)
    raise UsageError(f"--size {size!r}: give S (40), M (120), L (324) or a number of trajectories >= 2")


def check_policy(policy, path: str, env_id: str) -> None:
    """A policy of another env or of the wrong observation size is a UsageError."""
    from hrirobust.rl.vec import make_vec_env

    if getattr(policy, "env_id", env_id) != env_id:
        raise UsageError(f"--policy {path} was trained on {policy.env_id!r}, not --env {env_id!r}; "
                         "give a policy of this env")
    env = make_vec_env(env_id, 1)
    try:
        shape = env.single_observation_space.shape
    finally:
        env.close()
    want = int(np.prod(shape))
    if policy.obs_dim != want:
        raise UsageError(f"--policy {path} takes observations of size {policy.obs_dim}, but {env_id} "
                         f"gives {want}; give a policy trained on {env_id}")


STREAMS = ("heldout_rollouts", "train_rollouts", "heldout_labels", "train_labels")
"""The independent random streams spawned from the seed's generator, in this order."""


def streams(rng: np.random.Generator) -> dict[str, np.random.Generator]:
    return dict(zip(STREAMS, rng.spawn(len(STREAMS))))


def _jobs(policies: Sequence, cfg: GenerateConfig) -> list[tuple]:
    if cfg.source == "noise":
        if len(policies) != 1:
            raise UsageError(f"--source noise rolls out one expert; got {len(policies)} --policy "
                             "(use --source checkpoints for several)")
        return [(policies[0], e) for e in cfg.epsilons]
    if len(policies) < 2:
        raise UsageError("--source checkpoints needs at least 2 --policy artifacts (RL checkpoints)")
    return [(p, 0.0) for p in policies]


def heldout_of(ds: PreferenceDataset, cfg: GenerateConfig, path: str = "--heldout-from") -> tuple[Trajectories, int, int]:
    """The val and test trajectories of an existing preference set (val first), checked against
    this run's env and features; returns them and the two counts."""
    t = ds.trajectories
    if t.env_id != cfg.env:
        raise UsageError(f"--heldout-from {path} holds {t.env_id!r} preferences, not --env {cfg.env!r}; "
                         "give a preference set of this env")
    val, test = ds.splits["val"].index, ds.splits["test"].index
    return t.subset(np.concatenate([val, test])), len(val), len(test)


def _check_heldout_features(held: Trajectories, names: Sequence[str], path: str) -> None:
    if tuple(held.feature_names) != tuple(names):
        raise UsageError(f"--heldout-from {path} has {len(held.feature_names)} features, not this data's "
                         f"{len(names)} (or in another order): made with another version of the env; "
                         "regenerate it, or drop --heldout-from")


def _env_feature_names(env_id: str) -> tuple[str, ...]:
    from hrirobust.rl.vec import make_vec_env

    env = make_vec_env(env_id, 1)
    try:
        return tuple(env.feature_names or ())
    finally:
        env.close()


def generate_trajectories(policies: Sequence, cfg: GenerateConfig, st: dict[str, np.random.Generator],
                          heldout: tuple[Trajectories, int, int] | None = None,
                          heldout_path: str = "") -> tuple[Trajectories, dict[str, np.ndarray]]:
    """All trajectories, ordered val, test, train, and the split indices.

    Per noise level (checkpoint) the held-out episodes are rolled out from the "heldout_rollouts"
    stream and the training episodes from "train_rollouts" of `st` (`streams`), in the
    per-stratum numbers of `stratum_counts`. `heldout` (trajectories, n_val, n_test) replaces the
    held-out rollouts."""
    from hrirobust.rl.rollout import rollout

    jobs = _jobs(policies, cfg)
    n_val, n_test = (cfg.val, cfg.test) if heldout is None else heldout[1:]
    check_split_sizes(n_val + n_test + n_train(cfg.size), n_val, n_test)
    counts = stratum_counts(n_val, n_test, n_train(cfg.size), len(jobs))
    val_parts, test_parts, train_parts = [], [], []
    with progress.task("rollouts", total=2 * len(jobs)) as bar:
        for j, (policy, eps) in enumerate(jobs):
            nv, nt = counts["val"][j], counts["test"][j]
            if heldout is None and nv + nt:
                held = rollout(policy, cfg.env, nv + nt, st["heldout_rollouts"], epsilon=eps, max_steps=cfg.max_steps)
                val_parts += [held.subset(np.arange(nv))] if nv else []
                test_parts += [held.subset(np.arange(nv, nv + nt))] if nt else []
            bar.advance(1)
        for j, (policy, eps) in enumerate(jobs):
            if counts["train"][j]:
                train_parts.append(rollout(policy, cfg.env, counts["train"][j], st["train_rollouts"], epsilon=eps,
                                           max_steps=cfg.max_steps))
            bar.advance(1)
    train = Trajectories.concat(train_parts)
    if heldout is not None:
        _warn_strata(heldout[0], train, heldout_path)
        val_parts, test_parts = [heldout[0].subset(np.arange(n_val))], [heldout[0].subset(np.arange(n_val, n_val + n_test))]
    return _ordered(val_parts, test_parts, train_parts if heldout is None else [train])


def _ordered(val_parts, test_parts, train_parts) -> tuple[Trajectories, dict[str, np.ndarray]]:
    parts = {"val": val_parts, "test": test_parts, "train": train_parts}
    trajs = Trajectories.concat([p for name in ("val", "test", "train") for p in parts[name]])
    sizes = [sum(len(p) for p in parts[name]) for name in ("val", "test", "train")]
    edges = np.cumsum([0, *sizes])
    index = {name: np.arange(edges[i], edges[i + 1]) for i, name in enumerate(("val", "test", "train"))}
    return trajs, index


def _warn_strata(held: Trajectories, train: Trajectories, path: str) -> None:
    a, b = (set(np.unique(np.round(strata_of(t), 6)).tolist()) for t in (held, train))
    if a != b:
        warn(f"--heldout-from {path}: its noise levels ({', '.join(f'{e:g}' for e in sorted(a))}) are not "
             f"this run's ({', '.join(f'{e:g}' for e in sorted(b))}), so the splits are not balanced over the same levels")


def generate(policies: Sequence, cfg: GenerateConfig, rng: np.random.Generator,
             heldout: PreferenceDataset | None = None, heldout_path: str = "--heldout-from") -> PreferenceDataset:
    """Roll out, split and label: the whole prefs-generate for `source` noise or checkpoints.
    `heldout`: take val and test from this preference set (relabelled as this run labels them)."""
    st = streams(rng)
    held = None
    if heldout is not None:
        held = _heldout_checked(heldout, cfg, heldout_path)
        _check_heldout_features(held[0], _env_feature_names(cfg.env), heldout_path)
    trajs, parts = generate_trajectories(policies, cfg, st, held, heldout_path)
    return _label(trajs, parts, cfg, st, None if held is None else heldout_path)


def _heldout_checked(ds: PreferenceDataset, cfg: GenerateConfig, path: str) -> tuple[Trajectories, int, int]:
    held = heldout_of(ds, cfg, path)
    if (held[1], held[2]) != (cfg.val, cfg.test):
        warn(f"--heldout-from {path}: its {held[1]} val and {held[2]} test trajectories are used "
             f"(not --val {cfg.val} --test {cfg.test})")
    return held


def _label(trajs: Trajectories, parts: dict[str, np.ndarray], cfg: GenerateConfig,
           st: dict[str, np.random.Generator], heldout_from: str | None = None) -> PreferenceDataset:
    ds = label_splits(trajs, parts, make_cfg_teacher(cfg), st["heldout_labels"], st["train_labels"],
                      cfg.heldout_labels)
    return dataclasses.replace(ds, heldout_from=heldout_from)


def make_cfg_teacher(cfg: GenerateConfig):
    return make_teacher(cfg.teacher, beta=cfg.beta, gamma=cfg.gamma, skip_threshold=cfg.skip_threshold,
                        equal_threshold=cfg.equal_threshold, mistake_eps=cfg.mistake_eps)


def from_trajectories(trajs: Trajectories, cfg: GenerateConfig, rng: np.random.Generator,
                      heldout: PreferenceDataset | None = None,
                      heldout_path: str = "--heldout-from") -> PreferenceDataset:
    """A dataset from existing trajectories (`source="trajectories"`): per noise level, the
    held-out trajectories drawn first (from the "heldout_rollouts" stream, so they do not depend
    on the size), then the training ones from the rest ("train_rollouts"), in `stratum_counts`'
    numbers; labelled like generated ones. `heldout`: val and test from this preference set."""
    if trajs.env_id != cfg.env:
        raise UsageError(f"--trajectories hold {trajs.env_id!r} episodes, not --env {cfg.env!r}")
    st = streams(rng)
    held = None
    if heldout is not None:
        held = _heldout_checked(heldout, cfg, heldout_path)
        _check_heldout_features(held[0], trajs.feature_names, heldout_path)
        trajs = trajs.subset(_not_in(trajs, held[0]))  # no held-out trajectory may train
    n_val, n_test = (cfg.val, cfg.test) if held is None else held[1:]
    n_tr = n_train(cfg.size)
    need = n_tr + (n_val + n_test if held is None else 0)
    if len(trajs) < need:
        raise UsageError(f"--trajectories hold {len(trajs)} episodes; --size {cfg.size} with --val "
                         f"{n_val} and --test {n_test} needs {need}")
    check_split_sizes(n_val + n_test + n_tr, n_val, n_test)
    strata = strata_of(trajs)
    keys = np.unique(strata)
    counts = stratum_counts(n_val, n_test, n_tr, len(keys))
    if held is not None:
        counts["val"], counts["test"] = [0] * len(keys), [0] * len(keys)
    val, test, train = [], [], []
    for j, key in enumerate(keys):
        members = np.flatnonzero(strata == key)
        nv, nt, ntr = counts["val"][j], counts["test"][j], counts["train"][j]
        if nv + nt + ntr > len(members):
            raise UsageError(
                f"--trajectories hold {len(members)} episodes of noise level {key:g}; balanced splits "
                f"(--size {cfg.size}, --val {n_val}, --test {n_test} over {len(keys)} levels) need {nv + nt + ntr} "
                "of it; give more trajectories of each level or lower the sizes"
            )
        h = st["heldout_rollouts"].permutation(members)[:nv + nt]
        val.append(h[:nv])
        test.append(h[nv:])
        rest = np.setdiff1d(members, h)
        train.append(np.sort(st["train_rollouts"].choice(rest, ntr, replace=False)))
    pieces = ([trajs.subset(np.concatenate(val)), trajs.subset(np.concatenate(test))] if held is None else
              [held[0].subset(np.arange(n_val)), held[0].subset(np.arange(n_val, n_val + n_test))])
    train_t = trajs.subset(np.concatenate(train))
    all_trajs, parts = _ordered([pieces[0]], [pieces[1]], [train_t])
    return _label(all_trajs, parts, cfg, st, None if held is None else heldout_path)


def _not_in(trajs: Trajectories, other: Trajectories) -> np.ndarray:
    """Indices of the trajectories of `trajs` that are not (step for step) in `other`."""
    def key(t: Trajectories, i: int) -> bytes:
        n = int(t.lengths[i])
        return np.ascontiguousarray(t.features[i, :n]).tobytes() + np.asarray(t.rewards[i, :n], np.float64).tobytes()

    seen = {key(other, i) for i in range(len(other))}
    return np.array([i for i in range(len(trajs)) if key(trajs, i) not in seen], dtype=np.int64)
