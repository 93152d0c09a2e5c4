"""The designer model of eq. 4.1, one object for the simulated designer, the belief and the
acquisition.

A designer with true weights w, shown environments M, gives proxy w~ with probability

    P(w~ | w, M) = exp(beta * w . Phi(w~, M)) / Z(w, M),   beta = beta_scale / |M|,

Phi(w~, M) the features of w~'s planned trajectories summed over M. Z is a sum over a finite
set of weights (the normaliser; the simulated designer picks from the same set) with the
candidate's own term added (thesis §4.3, "we include the candidate w ..."; rdb-cl
`rdb/infer/designer.py` `_normalized_likelihood`, which also divides by K + 1).

The inverse (IRD) model is this same normalised likelihood at the designer's beta, raised to an
outer exponent (1 by default): in the authors' code (rdb-cl `rdb/infer/ird_oc.py`) the IRD
log-probability is `self._beta * designer_ll(...)` with `designer_ll` evaluated at
`beta=self._designer.beta`. The thesis' "beta = 1 in the inverse model" is that outer exponent,
not a second, sharper rationality.
"""

from __future__ import annotations

import dataclasses
import math

import torch


@dataclasses.dataclass(frozen=True)
class DesignerModel:
    """Rationality of the designer model and the outer exponent of the inverse model."""

    beta_scale: float = 0.1
    """beta = beta_scale / |M| (thesis §4.3: 0.1 / |M|)."""
    inverse_exponent: float = 1.0
    """log P_IRD = inverse_exponent * log P_design (rdb-cl: 1)."""

    def beta(self, n_envs: int) -> float:
        """The designer's rationality on `n_envs` environments."""
        return self.beta_scale / max(1, int(n_envs))

    def choice_logits(self, w_true: torch.Tensor, pool_phi: torch.Tensor, n_envs: int) -> torch.Tensor:
        """(pool,) log-probabilities (unnormalised) of a designer with weights w_true (F,)
        choosing each pool member, from their feature sums pool_phi (pool, F) on the M shown."""
        return self.beta(n_envs) * (pool_phi.double() @ w_true.double())

    def log_likelihood(self, w_full: torch.Tensor, proxy_phi: torch.Tensor, norm_phi: torch.Tensor,
                       n_envs: int) -> torch.Tensor:
        """(n, m) inverse log-likelihood of m proxies (feature sums (m, F)) under n candidate
        true weights (n, F), sharing the normaliser's sums (K, F) on the same n_envs
        environments. In float64: candidate weights span many orders of magnitude."""
        beta = self.beta(n_envs)
        w = w_full.double()
        a = beta * (w @ proxy_phi.double().T)  # (n, m)
        b = beta * (w @ norm_phi.double().T)  # (n, K)
        k = norm_phi.shape[0]
        lz = torch.logaddexp(a, torch.logsumexp(b, dim=1, keepdim=True)) - math.log(k + 1)
        return self.inverse_exponent * (a - lz)

    def log_likelihood_per_norm(self, w_full: torch.Tensor, proxy_phi: torch.Tensor,
                                norm_phi: torch.Tensor, n_envs: int) -> torch.Tensor:
        """(n, m) as `log_likelihood`, but proxy j has its own normaliser sums norm_phi (m, K, F)
        (the acquisition's candidates: one normaliser per candidate environment)."""
        beta = self.beta(n_envs)
        w = w_full.double()
        a = beta * (w @ proxy_phi.double().T)  # (n, m)
        b = beta * torch.einsum("nf,mkf->nmk", w, norm_phi.double())  # (n, m, K)
        k = norm_phi.shape[1]
        lz = torch.logaddexp(a, torch.logsumexp(b, dim=2)) - math.log(k + 1)
        return self.inverse_exponent * (a - lz)
