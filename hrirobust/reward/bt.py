"""The Bradley–Terry loss of a reward net on preference pairs, and its loss and accuracy on a split.

P(tau_i < tau_j) = exp(R(tau_j)) / (exp(R(tau_i)) + exp(R(tau_j))), R the sum of per-step
rewards; the loss is cross-entropy over [R_i, R_j] against the (possibly soft) label. Every fit
schedule (`reward.fit`) and `reward-eval accuracy` use these.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from hrirobust.prefs.dataset import PairSet
from hrirobust.reward.model import RewardNet


def bt_loss_unique(net: RewardNet, x: torch.Tensor, mask: torch.Tensor, pairs: torch.Tensor,
                   label: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean Bradley–Terry loss of `pairs` and their (m, 2) logits, one forward per unique trajectory.

    Args:
        x: (n, T, F) features of all trajectories; mask: (n, T).
        pairs: (m, 2) long indices into x; label: (m,) probability that the second is preferred.
    """
    uniq, inv = torch.unique(pairs, return_inverse=True)  # inv: (m, 2) positions in uniq
    returns = net.returns(x[uniq], mask[uniq])  # (u,)
    logits = returns[inv]  # (m, 2)
    target = torch.stack([1 - label, label], dim=1)
    return F.cross_entropy(logits, target), logits


def bt_loss_per_pair(net: RewardNet, x: torch.Tensor, mask: torch.Tensor, i: int, j: int,
                     label: float) -> torch.Tensor:
    """Alg. 1's inner step: the loss of one pair, two forward passes."""
    r_i = net.returns(x[i:i + 1], mask[i:i + 1])
    r_j = net.returns(x[j:j + 1], mask[j:j + 1])
    logits = torch.cat([r_i, r_j])[None]  # (1, 2)
    target = torch.tensor([[1 - label, label]], dtype=logits.dtype)
    return F.cross_entropy(logits, target)


def evaluate_pairs(net: RewardNet, x: torch.Tensor, mask: torch.Tensor, ps: PairSet) -> dict:
    """Loss and accuracy of `net` on a split (accuracy against hard labels; soft labels excluded).

    Returns loss, accuracy (teacher labels) and oracle_accuracy (rational labels).
    """
    if len(ps) == 0:
        return {"loss": float("nan"), "accuracy": float("nan"), "oracle_accuracy": float("nan")}
    with torch.no_grad():
        returns = net.returns(x, mask)  # (n,) every trajectory once
        pairs = torch.as_tensor(ps.pairs, dtype=torch.long)
        d = (returns[pairs[:, 1]] - returns[pairs[:, 0]]).numpy()  # logit of "j preferred"
    label, oracle = ps.label, ps.oracle
    # -log sigmoid, stably: softplus(-d) for label 1, softplus(d) for label 0
    loss = float(np.mean(label * np.logaddexp(0, -d) + (1 - label) * np.logaddexp(0, d)))
    return {"loss": loss, "accuracy": _accuracy(d, label), "oracle_accuracy": _accuracy(d, oracle)}


def _accuracy(d: np.ndarray, label: np.ndarray) -> float:
    hard = label != 0.5
    if not hard.any():
        return float("nan")
    return float(((d[hard] > 0) == (label[hard] > 0.5)).mean())
