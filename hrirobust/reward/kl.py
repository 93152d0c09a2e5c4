"""Symmetric KL between two state-action distributions via a discriminator, and `reward-eval kl`.

An MLP (thesis: 128x128x128) separates samples of p (label 0) from q (label 1) with
class-balanced BCE; at the optimum its logit is log q/p, so D_KL(p||q) = -mean(logit on p) and
D_KL(q||p) = mean(logit on q), evaluated on held-out samples; the sum is reported.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hrirobust.core.config import check_positive
from hrirobust.core.device import torch_threads
from hrirobust.core.errors import UsageError
from hrirobust.core.nets import BestState, mlp, train_epoch
from hrirobust.core.rng import torch_seed
from hrirobust.core.trajectories import Trajectories
from hrirobust.reward.data import load_data, source_name


@dataclasses.dataclass(frozen=True)
class KLConfig:
    hidden: tuple[int, ...] = (128, 128, 128)
    """Discriminator hidden widths (thesis: 128x128x128)."""
    lr: float = 1e-3
    """Adam learning rate."""
    weight_decay: float = 1e-4
    """Adam weight decay."""
    batch: int = 512
    """Samples per step."""
    max_epochs: int = 50
    """Upper bound on epochs; early stopping on the held-out loss with `patience`."""
    patience: int = 5
    """Epochs without a lower held-out loss before stopping."""
    val_fraction: float = 0.3
    """Fraction of each sample set held out (early stopping and the KL estimate)."""
    threads: int = 1
    """Torch CPU threads while training (0: torch's default); the net is small, as in reward-fit."""
    trajectories: int = 50
    """`reward-eval kl`: use at most this many random trajectories of each set (thesis: 50 vs 50)."""

    def __post_init__(self):
        check_positive(self, "hidden", "lr", "batch", "max_epochs", "patience", "trajectories")
        check_positive(self, "weight_decay", "threads", allow_zero=True)
        if not 0.0 < self.val_fraction < 1.0:
            raise UsageError(f"config key 'val_fraction' = {self.val_fraction} must be in (0, 1)")


def _mlp(n_in: int, hidden: Sequence[int]) -> nn.Module:
    return mlp(n_in, hidden, 1, act=nn.ReLU)


def discriminator_kl(p: np.ndarray, q: np.ndarray, cfg: KLConfig = KLConfig(),
                     groups_p: np.ndarray | None = None, groups_q: np.ndarray | None = None,
                     seed: int = 0) -> dict:
    """Symmetric KL between the distributions of samples p (n_p, d) and q (n_q, d).

    Args:
        groups_p, groups_q: optional (n,) group ids (e.g. the trajectory of each step); the
            held-out split then keeps whole groups together, as the thesis splits trajectories.
        seed: seeds the held-out split, the initialisation and the batch order.

    Returns kl_pq, kl_qp, kl (their sum), the held-out accuracy of the discriminator and its
    held-out loss.
    """
    with torch_threads(cfg.threads):
        return _discriminator_kl(p, q, cfg, groups_p, groups_q, seed)


def _discriminator_kl(p, q, cfg: KLConfig, groups_p, groups_q, seed: int) -> dict:
    rng = np.random.default_rng(seed)

    def split(x: np.ndarray, groups: np.ndarray | None):
        g = np.arange(len(x)) if groups is None else np.asarray(groups)
        ug = np.unique(g)
        n_val = max(1, int(round(cfg.val_fraction * len(ug))))
        held = np.isin(g, rng.choice(ug, size=n_val, replace=False))
        if held.all() or not held.any():
            raise UsageError("KL: too few samples (or trajectories) to hold some out; give more data")
        return x[~held], x[held]

    ptr, pva = split(np.asarray(p, np.float32), groups_p)
    qtr, qva = split(np.asarray(q, np.float32), groups_q)
    both = np.concatenate([ptr, qtr])
    mean, std = both.mean(0), both.std(0)
    std = np.where(std > 1e-8, std, 1.0)

    def t(x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor((x - mean) / std, dtype=torch.float32)

    xtr = torch.cat([t(ptr), t(qtr)])
    ytr = torch.cat([torch.zeros(len(ptr)), torch.ones(len(qtr))])
    wtr = torch.cat([torch.full((len(ptr),), 0.5 / len(ptr)), torch.full((len(qtr),), 0.5 / len(qtr))])
    xva = torch.cat([t(pva), t(qva)])
    yva = torch.cat([torch.zeros(len(pva)), torch.ones(len(qva))])
    wva = torch.cat([torch.full((len(pva),), 0.5 / len(pva)), torch.full((len(qva),), 0.5 / len(qva))])
    with torch_seed(seed):
        net = _mlp(xtr.shape[1], cfg.hidden)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(seed)
    best = BestState(net, cfg.patience, min_delta=1e-5)
    for epoch in range(1, cfg.max_epochs + 1):
        net.train()

        def loss_of(idx):  # class-balanced BCE: each class weighs half, so the optimal logit is log q/p
            logit = net(xtr[idx]).squeeze(-1)
            return (F.binary_cross_entropy_with_logits(logit, ytr[idx], reduction="none") * wtr[idx]).sum() \
                * (len(xtr) / len(idx))

        train_epoch(torch.randperm(len(xtr), generator=gen), cfg.batch, loss_of, opt)
        net.eval()
        with torch.no_grad():
            v = float((F.binary_cross_entropy_with_logits(net(xva).squeeze(-1), yva, reduction="none") * wva).sum())
        if best.update(v, epoch):
            break
    best.restore()
    with torch.no_grad():
        lp = net(t(pva)).squeeze(-1).numpy()
        lq = net(t(qva)).squeeze(-1).numpy()
    kl_pq, kl_qp = float(-lp.mean()), float(lq.mean())
    acc = 0.5 * float((lp < 0).mean()) + 0.5 * float((lq > 0).mean())
    return {"kl_pq": kl_pq, "kl_qp": kl_qp, "kl": kl_pq + kl_qp, "discriminator_accuracy": acc,
            "heldout_loss": best.loss}


def state_action_samples(trajs: Trajectories) -> tuple[np.ndarray, np.ndarray]:
    """(steps, obs_dim + act_dim) observation-action rows of real steps, and their episode ids."""
    m = trajs.mask
    x = np.concatenate([trajs.obs, trajs.actions.astype(trajs.obs.dtype)], axis=2)[m]
    ep = np.broadcast_to(np.arange(len(trajs))[:, None], m.shape)[m]
    return x.astype(np.float32), ep


def kl_between(data: Sequence[str | os.PathLike], cfg: KLConfig, rng: np.random.Generator,
               episodes: int = 50, seed: int = 0) -> dict:
    """`kl/...`: symmetric KL between the state-action distributions of two data sources (p, q),
    at most `cfg.trajectories` random trajectories of each."""
    if len(data) != 2:
        raise UsageError(f"reward-eval kl compares two data sets; got {len(data)} --trajectories")
    p, q = (load_data(d, episodes, rng) for d in data)
    p, q = (t if len(t) <= cfg.trajectories
            else t.subset(np.sort(rng.choice(len(t), cfg.trajectories, replace=False))) for t in (p, q))
    if p.obs.shape[2] != q.obs.shape[2] or p.actions.shape[2] != q.actions.shape[2]:
        raise UsageError(f"--trajectories {data[0]} and {data[1]} have different observation/action sizes")
    xp, gp = state_action_samples(p)
    xq, gq = state_action_samples(q)
    res = discriminator_kl(xp, xq, cfg, gp, gq, seed=seed)
    return {f"kl/{k}": v for k, v in res.items()} | {
        "kl/p": source_name(data[0]), "kl/q": source_name(data[1]),
        "kl/trajectories_p": len(p), "kl/trajectories_q": len(q)}
