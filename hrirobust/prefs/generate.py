"""prefs-generate: noise-injected expert rollouts (or RL checkpoints), labelled by a teacher.

The thesis' method: roll an expert out with epsilon-greedy noise for epsilon in
{0, 0.2, ..., 1} (equal numbers of episodes per epsilon), hold out disjoint validation and test
trajectory sets generated the same way, and label all pairs inside each set. The alternative it
compares against (`source="checkpoints"`, Brown et al.'s T-REX) rolls out several policy
checkpoints without noise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from hrirobust.core import progress
from hrirobust.core.config import check_positive
from hrirobust.core.errors import UsageError
from hrirobust.core.trajectories import Trajectories
from hrirobust.prefs.dataset import PreferenceDataset, build_dataset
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
    seed: int = 0
    """Seed of the rollouts, the split and the teacher."""

    def __post_init__(self):
        if self.source not in SOURCES:
            raise UsageError(f"--source {self.source!r} is not one of {', '.join(SOURCES)}")
        if self.teacher not in KINDS:
            raise UsageError(f"--teacher {self.teacher!r} is not one of {', '.join(KINDS)}")
        if not self.epsilons or any(not 0 <= e <= 1 for e in self.epsilons):
            raise UsageError(f"--epsilons {','.join(map(str, self.epsilons))}: give values in [0, 1]")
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


def split_counts(n: int, k: int) -> list[int]:
    """n items over k groups as evenly as possible (earlier groups get the remainder)."""
    return [n // k + (i < n % k) for i in range(k)]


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


def generate_trajectories(policies: Sequence, cfg: GenerateConfig, rng: np.random.Generator) -> Trajectories:
    """All trajectories (train + val + test), in blocks per noise level / checkpoint."""
    from hrirobust.rl.rollout import rollout

    if cfg.source == "noise":
        if len(policies) != 1:
            raise UsageError(f"--source noise rolls out one expert; got {len(policies)} --policy "
                             "(use --source checkpoints for several)")
        jobs = [(policies[0], e) for e in cfg.epsilons]
    else:
        if len(policies) < 2:
            raise UsageError("--source checkpoints needs at least 2 --policy artifacts (RL checkpoints)")
        jobs = [(p, 0.0) for p in policies]
    counts = split_counts(cfg.n_total, len(jobs))
    parts = []
    with progress.task("rollouts", total=len(jobs)) as bar:
        for (policy, eps), n in zip(jobs, counts):
            if n:
                parts.append(rollout(policy, cfg.env, n, rng, epsilon=eps, max_steps=cfg.max_steps))
            bar.advance(1)
    return Trajectories.concat(parts)


def generate(policies: Sequence, cfg: GenerateConfig, rng: np.random.Generator) -> PreferenceDataset:
    """Roll out, split and label: the whole prefs-generate for `source` noise or checkpoints."""
    trajs = generate_trajectories(policies, cfg, rng)
    return build_dataset(trajs, cfg.val, cfg.test, make_cfg_teacher(cfg), rng)


def make_cfg_teacher(cfg: GenerateConfig):
    return make_teacher(cfg.teacher, beta=cfg.beta, gamma=cfg.gamma, skip_threshold=cfg.skip_threshold,
                        equal_threshold=cfg.equal_threshold, mistake_eps=cfg.mistake_eps)


def from_trajectories(trajs: Trajectories, cfg: GenerateConfig, rng: np.random.Generator) -> PreferenceDataset:
    """A dataset from existing trajectories (`source="trajectories"`): a random subset of the
    size the config asks for, split and labelled like generated ones."""
    if trajs.env_id != cfg.env:
        raise UsageError(f"--trajectories hold {trajs.env_id!r} episodes, not --env {cfg.env!r}")
    if len(trajs) < cfg.n_total:
        raise UsageError(f"--trajectories hold {len(trajs)} episodes; --size {cfg.size} with --val "
                         f"{cfg.val} and --test {cfg.test} needs {cfg.n_total}")
    trajs = trajs.subset(np.sort(rng.choice(len(trajs), cfg.n_total, replace=False)))
    return build_dataset(trajs, cfg.val, cfg.test, make_cfg_teacher(cfg), rng)
