"""`reward-eval`: one diagnostic of learned rewards, written as a "reward-eval" artifact.

Modes: `accuracy` on a preference set, `epic` distance between two rewards, `kl` between two
state-action distributions, `saliency` heatmaps along an episode, and `returns` of data sources
under the learned and the true reward. Each lives in its own module; `run_eval` checks the
inputs a mode needs, runs it and writes the artifact (metrics, plus the inputs' paths in meta).
Data sources are trajectories, preferences or policy artifacts (`hrirobust.reward.data`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence

from hrirobust.core.artifacts import write_artifact
from hrirobust.core.config import check_positive
from hrirobust.core.errors import UsageError
from hrirobust.core.rng import make_rng
from hrirobust.prefs.dataset import SPLITS
from hrirobust.reward.accuracy import preference_accuracy
from hrirobust.reward.epic import EpicConfig, epic_on_coverage
from hrirobust.reward.kl import KLConfig, kl_between
from hrirobust.reward.returns import compare_returns
from hrirobust.reward.saliency import saliency_of_episode

KIND = "reward-eval"
SCHEMA = 1
MODES = ("accuracy", "epic", "kl", "saliency", "returns")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    episodes: int = 50
    """Episodes rolled out when a data source is a policy artifact."""
    split: str = "test"
    """Preference split for accuracy: train, val, test or all."""
    episode: int = 0
    """Which episode of the data saliency plots."""
    seed: int = 0
    """Seed of rollouts, EPIC samples and the KL discriminator."""
    epic: EpicConfig = EpicConfig()
    """EPIC's discount and sample sizes (`--set epic.samples=2048`)."""
    kl: KLConfig = KLConfig()
    """The KL discriminator and its data (`--set kl.hidden=64,64`)."""

    def __post_init__(self):
        check_positive(self, "episodes")
        check_positive(self, "episode", allow_zero=True)
        if self.split not in SPLITS + ("all",):
            raise UsageError(f"--split {self.split!r} is not one of {', '.join(SPLITS + ('all',))}")


def run_eval(mode: str, cfg: EvalConfig, *, rewards: Sequence[str] = (), prefs: str | os.PathLike | None = None,
             coverage: Sequence[str | os.PathLike] = (), trajectories: Sequence[str | os.PathLike] = (),
             out: str | os.PathLike | None = None) -> dict:
    """Run one `mode` and return its metrics; with `out`, also write them as a reward-eval artifact.

    Args:
        rewards: reward artifact paths, or "true" for the env's true reward (epic only).
        prefs: the preference set (accuracy).
        coverage: data sources EPIC is measured on.
        trajectories: data sources (kl: two, saliency: one, returns: any).
        out: the artifact directory; saliency needs it for its heatmaps.
    """
    if mode not in MODES:
        hint = "; the report is now `hrirobust reward-table --eval DIR`" if mode == "table" else ""
        raise UsageError(f"reward-eval {mode!r}: choose one of {', '.join(MODES)}{hint}")
    rewards, data, coverage = list(rewards), [str(t) for t in trajectories], [str(c) for c in coverage]
    _check_inputs(mode, rewards, prefs, data, out, coverage)
    rng = make_rng(cfg.seed)
    if out is None:
        return _run(mode, cfg, rng, rewards, prefs, coverage, data, None)
    inputs = [r for r in rewards if r != "true"] + data + coverage + ([str(prefs)] if prefs else [])
    with write_artifact(out, KIND, SCHEMA, config=cfg, inputs=inputs) as w:
        result = _run(mode, cfg, rng, rewards, prefs, coverage, data, w.path)
        w.meta.update({"mode": mode, "rewards": rewards, "data": data, "coverage": coverage,
                       "prefs": str(prefs) if prefs else None})
        w.metrics.update(result)
    return {"out": str(out), **result}


USES = {"accuracy": ("--reward", "--prefs"), "epic": ("--reward", "--coverage"),
        "kl": ("--reward", "--trajectories"), "saliency": ("--reward", "--trajectories"),
        "returns": ("--reward", "--trajectories")}
"""The inputs each mode reads (kl's --reward only names the table row its KL belongs to)."""


def _check_inputs(mode, rewards, prefs, data, out, coverage=()) -> None:
    given = {"--reward": rewards, "--prefs": prefs is not None, "--coverage": coverage, "--trajectories": data}
    unused = [opt for opt, v in given.items() if v and opt not in USES[mode]]
    if unused:
        raise UsageError(f"reward-eval {mode} does not read {' or '.join(unused)}; it reads "
                         f"{' and '.join(USES[mode])} (drop the option or choose another mode)")
    if mode in ("accuracy", "saliency", "returns") and len(rewards) != 1:
        raise UsageError(f"reward-eval {mode} needs exactly one --reward; got {len(rewards)}")
    if mode == "accuracy" and prefs is None:
        raise UsageError("reward-eval accuracy needs --prefs (a preference dataset)")
    if mode == "saliency":
        if out is None:
            raise UsageError("reward-eval saliency needs --out DIR for its PNG heatmaps")
        if len(data) != 1:
            raise UsageError(f"reward-eval saliency needs one --trajectories; got {len(data)}")
    if mode == "returns" and not data:
        raise UsageError("reward-eval returns needs --trajectories (policies or trajectory sets)")


def _run(mode, cfg: EvalConfig, rng, rewards, prefs, coverage, data, out_dir) -> dict:
    if mode == "accuracy":
        return preference_accuracy(rewards[0], prefs, cfg.split)
    if mode == "epic":
        return epic_on_coverage(rewards, coverage, cfg.epic, rng, cfg.episodes)
    if mode == "kl":
        return kl_between(data, cfg.kl, rng, cfg.episodes, seed=cfg.seed)
    if mode == "saliency":
        return saliency_of_episode(rewards[0], data[0], out_dir, rng, cfg.episodes, cfg.episode)
    return compare_returns(rewards[0], data, rng, cfg.episodes)
