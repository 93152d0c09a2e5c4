"""Which environment to show the designer next: information gain, random, or difficulty.

Information gain (eq. 4.3, one-step look-ahead with the next proxy set to w*): for a candidate
M, each particle w_j in turn plays w* and the proxy it would give, w~ = w_j; the belief is
reweighted by the likelihood of that proxy, and the score is the entropy now minus the mean
entropy after, the likelihood being the designer model's at the designer's beta (for the
|M| the new proxy covers). In joint mode the new proxy replaces the current joint one, so the
particles are reweighted by the ratio of the two likelihoods. This needs the trajectory of every particle on every candidate (N_p x N_cand
plans, one batch) and of the normaliser weights on every candidate; in joint mode the proxy
also covers the environments designed so far, so each particle is planned on those too.
"""

from __future__ import annotations

import numpy as np
import torch

from hrirobust.core.errors import UsageError
from hrirobust.envs.driving import core
from hrirobust.ird.belief import ENTROPIES, ParticleBelief, entropy, histogram_entropy
from hrirobust.ird.likelihood import DesignerModel
from hrirobust.ird.planner import FeatureSumCache, plan_batch

METHODS = ("infogain", "random", "difficulty")
MODES = ("joint", "independent")


def info_gain(belief: ParticleBelief, candidates: torch.Tensor, norm_full: torch.Tensor,
              cache: FeatureSumCache, mode: str = "joint", designed: torch.Tensor | None = None,
              model: DesignerModel | None = None, answers: int = 1, entropy_method: str = "exact",
              bins: int = 200) -> torch.Tensor:
    """(n_cand,) expected entropy reduction of the belief for each candidate (n_cand, 8).

    Args:
        norm_full: (K, 6) normaliser weights.
        designed: (m, 8) environments designed so far (joint mode).
        model: the designer model (its beta and outer exponent), the one the belief uses.
        answers: independent answers expected to the joint query (all set to w*).
        entropy_method: "exact" (the reweighted particle set's) or "histogram" (rdb-cl's
            per-feature histogram estimate with `bins` bins, `belief.histogram_entropy`).
    """
    if entropy_method not in ENTROPIES:
        raise UsageError(f"unknown entropy {entropy_method!r}; choose one of {', '.join(ENTROPIES)}")
    if entropy_method == "histogram":
        log_free = torch.log(belief.particles[:, belief.space.free].double())

        def ent(logw):
            return histogram_entropy(logw, log_free, bins, belief.space.log_max)
    else:
        def ent(logw):
            return entropy(logw, dim=0)
    model = model or DesignerModel()
    w = belief.space.full(belief.particles)  # (N, 6)
    n, c = w.shape[0], candidates.shape[0]
    # every particle on every candidate, one batch: (N, C, 6)
    phi = plan_batch(w.float().repeat_interleave(c, 0), candidates.repeat(n, 1), cache.cfg).feature_sums
    phi = phi.reshape(n, c, -1).double()
    norm = cache.grid(norm_full, candidates).double()  # (K, C, 6)
    base_ll = torch.zeros(n, dtype=torch.float64)
    n_envs = 1
    if mode == "joint" and designed is not None and designed.shape[0] > 0:
        m = designed.shape[0]
        base = plan_batch(w.float().repeat_interleave(m, 0), designed.repeat(n, 1),
                          cache.cfg).feature_sums.reshape(n, m, -1).sum(1).double()
        phi = phi + base[:, None]
        norm = norm + cache.grid(norm_full, designed).sum(1).double()[:, None]
        n_envs = m + 1
        # the new joint proxy replaces the current one (rdb-cl): weights new / old likelihood
        base_ll = belief.log_likelihood(belief.particles)
    h0 = ent(torch.zeros(n, dtype=torch.float64))  # the particles are equally weighted
    scores = torch.empty(c)
    for k in range(c):
        # (N candidates w_l, N proxies w_j): particle j plays w* and answers w~ = w_j
        ll = answers * model.log_likelihood(w, phi[:, k], norm[:, k], n_envs) - base_ll[:, None]
        scores[k] = float(h0 - ent(ll).mean())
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
               designed: torch.Tensor | None = None, model: DesignerModel | None = None,
               answers: int = 1, entropy_method: str = "exact", bins: int = 200) -> torch.Tensor:
    """(n_cand,) the acquisition scores of `method` (the next environment is their argmax).

    `difficulty` here ranks the candidates; the experiment's difficulty baseline follows rdb-cl
    instead (a random pick among the hardest environments of all of M_devel, `DesignState.propose`).
    """
    if check_method(method) == "infogain":
        return info_gain(belief, candidates, norm_full, cache, mode, designed, model, answers,
                         entropy_method, bins)
    if method == "difficulty":
        return difficulty_scores(candidates)
    return random_scores(candidates, rng)
