"""`rigid-naturalness`: train a naturalness measure on canonical vs other states and score
held-out episodes of both (thesis §6.4); writes the "rigid-naturalness" artifact.

The measures are in `hrirobust.rigid.measures`, the key features per env in
`hrirobust.rigid.features`.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import numpy as np

from hrirobust.core.artifacts import write_artifact
from hrirobust.core.config import check_positive, check_seed
from hrirobust.core.errors import UsageError
from hrirobust.core.trajectories import PairTrajectories
from hrirobust.rigid.features import check_compatible, key_feature_names, key_features_from_obs
from hrirobust.rigid.measures import METHODS, MeasureConfig, make_measure, save_measure

__all__ = ["KIND", "SCHEMA", "NaturalnessConfig", "score_naturalness"]

KIND = "rigid-naturalness"
SCHEMA = 1


@dataclasses.dataclass
class NaturalnessConfig:
    """Settings of `rigid-naturalness` (`score_naturalness`)."""

    method: str = "lsgan"
    """lsgan, kl or mmd."""
    steps: int = 500
    """Discriminator updates (MMD: one)."""
    heldout: float = 0.25
    """Fraction of each set's episodes kept out of training and scored (at least one episode of a
    set of two or more; a one-episode set is scored in-sample)."""
    baseline_noise: float = 1.0
    """Without --other: the measure is trained against the canonical states jittered by Gaussian
    noise of this many canonical standard deviations per feature (a sanity baseline)."""
    seed: int = 0
    measure: MeasureConfig = dataclasses.field(default_factory=MeasureConfig)
    """The measure's settings (`--set measure.noise_scale=0`); its seed is `seed`."""

    def __post_init__(self):
        if self.method not in METHODS:
            raise UsageError(f"--method {self.method!r} is not a naturalness measure; use one of {', '.join(METHODS)}")
        check_positive(self, "steps", "baseline_noise")
        if not 0.0 <= self.heldout < 1.0:
            raise UsageError(f"config key 'heldout' = {self.heldout} must be in [0, 1)")
        check_seed(self.seed)


def _split(n: int, frac: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(train, heldout) episode indices; heldout empty for one episode or frac 0."""
    k = 0 if n < 2 or frac <= 0 else min(n - 1, max(1, int(round(frac * n))))
    perm = rng.permutation(n)
    return np.sort(perm[k:]), np.sort(perm[:k])


def _states(trajs: PairTrajectories, episodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Key features of the real steps of `episodes`, and the episode of each state."""
    x = key_features_from_obs(trajs.env_id, trajs.human_obs[episodes], trajs.human_next_obs[episodes])
    mask = trajs.mask[episodes]
    ep = np.broadcast_to(episodes[:, None], mask.shape)
    return np.ascontiguousarray(x[mask]), ep[mask]


def score_naturalness(cfg: NaturalnessConfig, canonical_path: str | os.PathLike, out: str | os.PathLike,
                      other_path: str | os.PathLike | None = None) -> dict[str, Any]:
    """Train a measure on canonical vs other states and score held-out episodes of both.

    Writes a "rigid-naturalness" artifact: the measure (`measure.npz`, `load_measure` reads it)
    and `scores.npz` (p_canonical, cost and episode of every scored state of each set).

    Returns:
        The metrics: naturalness of the held-out canonical and other states, mean costs, the
        divergence estimate, and counts.
    """
    from hrirobust.core.trajectories import load_pair_trajectories

    canon = load_pair_trajectories(canonical_path, "--canonical")
    names = key_feature_names(canon.env_id)  # an env without key features is refused here
    other = None
    if other_path is not None:
        other = load_pair_trajectories(other_path, "--other")
        check_compatible(canon, other)
    key_features_from_obs(canon.env_id, canon.human_obs[:1, :1], canon.human_next_obs[:1, :1])  # obs size check
    rng = np.random.default_rng(cfg.seed)
    c_train, c_held = _split(len(canon), cfg.heldout, rng)
    xc, _ = _states(canon, c_train)
    xc_held, ep_c = _states(canon, c_held) if c_held.size else _states(canon, c_train)
    if other is not None:
        o_train, o_held = _split(len(other), cfg.heldout, rng)
        xo, _ = _states(other, o_train)
        xo_held, ep_o = _states(other, o_held) if o_held.size else _states(other, o_train)
        baseline = "trajectories"
    else:
        sd = xc.std(0)
        xo = (xc + cfg.baseline_noise * sd * rng.standard_normal(xc.shape)).astype(np.float32)
        xo_held = (xc_held + cfg.baseline_noise * sd * rng.standard_normal(xc_held.shape)).astype(np.float32)
        ep_o = ep_c
        baseline = "noise"
    if len(xc) < 2 or len(xo) < 2:
        raise UsageError("--canonical/--other: need at least two real steps in each set to train a measure")
    mcfg = dataclasses.replace(cfg.measure, seed=cfg.seed)
    measure = make_measure(cfg.method, len(names), **dataclasses.asdict(mcfg))
    from hrirobust.core.device import torch_threads

    with torch_threads(1):
        stats = measure.fit(xc, xo, cfg.steps)
        pc, po = measure.p_canonical(xc_held), measure.p_canonical(xo_held)
        cc, co = measure.cost(xc_held), measure.cost(xo_held)
        div = measure.divergence(xc_held, xo_held) if len(xc_held) > 1 and len(xo_held) > 1 else float("nan")
    metrics = {
        "method": cfg.method, "env": canon.env_id, "baseline": baseline, "n_features": len(names),
        "canonical_states": int(len(xc)), "other_states": int(len(xo)),
        "scored_canonical_states": int(len(xc_held)), "scored_other_states": int(len(xo_held)),
        "naturalness_canonical": round(float((pc > 0.5).mean()), 4),
        "naturalness_other": round(float((po > 0.5).mean()), 4),
        "cost_canonical_mean": round(float(cc.mean()), 5), "cost_other_mean": round(float(co.mean()), 5),
        "divergence": round(div, 5) if np.isfinite(div) else None,
        **{f"final_{k}": round(float(v), 5) for k, v in stats.items() if k != "updates"},
    }
    inputs = [canonical_path] + ([other_path] if other_path is not None else [])
    with write_artifact(out, KIND, SCHEMA, config=cfg, inputs=inputs) as w:
        save_measure(w, measure)
        w.save_npz({"canonical_p": pc, "canonical_cost": cc, "canonical_episode": ep_c,
                    "other_p": po, "other_cost": co, "other_episode": ep_o}, "scores.npz")
        w.meta.update(env_id=canon.env_id, env_kwargs=canon.env_kwargs, feature_names=list(names),
                      baseline=baseline, canonical_train_episodes=c_train.tolist(),
                      canonical_scored_episodes=(c_held if c_held.size else c_train).tolist())
        w.metrics.update(metrics)
    return metrics
