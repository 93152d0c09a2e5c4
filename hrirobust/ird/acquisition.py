"""Which environment to show the designer next: information gain, random, or difficulty.

Information gain (eq. 4.3, one-step look-ahead with the next proxy set to w*): for a candidate
M, each particle w_j in turn plays w* and the proxy it would give, w~ = w_j; the belief is
reweighted by the likelihood of that proxy, and the score is the entropy now minus the mean
entropy after. This needs the trajectory of every particle on every candidate (N_p x N_cand
plans, one batch) and of the normaliser weights on every candidate; in joint mode the proxy
also covers the environments designed so far, so each particle is planned on those too.
"""

from __future__ import annotations

import numpy as np
import torch

from hrirobust.core.errors import UsageError
from hrirobust.envs.driving import core
from hrirobust.ird.belief import ParticleBelief, designer_log_likelihood, entropy
from hrirobust.ird.planner import FeatureSumCache, plan_batch

METHODS = ("infogain", "random", "difficulty")
MODES = ("joint", "independent")


def info_gain(belief: ParticleBelief, candidates: torch.Tensor, norm_full: torch.Tensor,
              cache: FeatureSumCache, mode: str = "joint", designed: torch.Tensor | None = None,
              beta: float = 1.0) -> torch.Tensor:
    """(n_cand,) expected entropy reduction of the belief for each candidate (n_cand, 8).

    Args:
        norm_full: (K, 6) normaliser weights.
        designed: (m, 8) environments designed so far (joint mode).
        beta: rationality of the inverse designer model.
    """
    w = belief.space.full(belief.particles)  # (N, 6)
    n, c = w.shape[0], candidates.shape[0]
    # every particle on every candidate, one batch: (N, C, 6)
    phi = plan_batch(w.repeat_interleave(c, 0), candidates.repeat(n, 1), cache.cfg).feature_sums
    phi = phi.reshape(n, c, -1)
    norm = cache.grid(norm_full, candidates)  # (K, C, 6)
    if mode == "joint" and designed is not None and designed.shape[0] > 0:
        base = plan_batch(w.repeat_interleave(designed.shape[0], 0), designed.repeat(n, 1),
                          cache.cfg).feature_sums.reshape(n, designed.shape[0], -1).sum(1)
        phi = phi + base[:, None]
        norm = norm + cache.grid(norm_full, designed).sum(1)[:, None]
    prior_logw = torch.zeros(n)  # the particles are equally weighted
    h0 = entropy(prior_logw)
    scores = torch.empty(c)
    for k in range(c):
        ll = designer_log_likelihood(w, phi[:, k], norm[:, k], beta)  # (N candidates w_l, N proxies w_j)
        h = entropy(prior_logw[:, None] + ll, dim=0)  # (N,) posterior entropy for each proxy
        scores[k] = h0 - h.mean()
    return scores


def difficulty_scores(candidates: torch.Tensor) -> torch.Tensor:
    """(n_cand,) sum of 1/distance from the ego car to the cars and cones."""
    return core.difficulty(candidates)


def random_scores(candidates: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    return torch.tensor(rng.uniform(size=candidates.shape[0]), dtype=torch.float32)


def check_method(method: str) -> str:
    """`method` if it is an acquisition method, else a UsageError naming the choices."""
    if method not in METHODS:
        raise UsageError(f"unknown acquisition method {method!r}; choose one of {', '.join(METHODS)}")
    return method


def scores_for(method: str, belief: ParticleBelief, candidates: torch.Tensor, norm_full: torch.Tensor,
               cache: FeatureSumCache, rng: np.random.Generator, mode: str = "joint",
               designed: torch.Tensor | None = None) -> torch.Tensor:
    """(n_cand,) the acquisition scores of `method`; the next environment is their argmax."""
    if check_method(method) == "infogain":
        return info_gain(belief, candidates, norm_full, cache, mode, designed)
    if method == "difficulty":
        return difficulty_scores(candidates)
    return random_scores(candidates, rng)
