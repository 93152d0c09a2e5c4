"""Bradley–Terry reward fitting from pairwise preferences (thesis Alg. 1, batched).

P(tau_i < tau_j) = exp(R(tau_j)) / (exp(R(tau_i)) + exp(R(tau_j))), R the sum of per-step
rewards; the loss is cross-entropy over [R_i, R_j] against the (possibly soft) label.

Batching: a minibatch of pairs touches far fewer unique trajectories than 2 x pairs (324
trajectories make 52,326 pairs). Each step runs the net once over the batch's unique
trajectories, sums their steps into returns, and gathers the pair logits from those returns —
never a forward pass per pair. `fit_bradley_terry(..., per_pair=True)` is the thesis' Algorithm 1
as written (two forward passes and one backward per pair, gradients accumulated over the same
minibatches), kept as the reference and benchmark baseline: both follow the same optimisation
path.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

from hrirobust.core import progress
from hrirobust.core.errors import UsageError
from hrirobust.core.rng import torch_seed
from hrirobust.prefs.dataset import PairSet, PreferenceDataset
from hrirobust.reward.model import RewardNet, standardiser, torch_threads


@dataclasses.dataclass(frozen=True)
class FitConfig:
    features: str = "full"
    """Feature view: full, causal, or comma-separated feature names."""
    hidden: tuple[int, ...] = (128, 64)
    """Hidden layer widths of the reward MLP (LeakyReLU)."""
    lr: float = 1e-2
    """Adam learning rate (thesis' Reacher value; its public code used 1e-4)."""
    weight_decay: float = 1e-4
    """Adam weight decay (thesis: Reacher 1e-4, Feeding 1e-5, Itch 1e-3)."""
    batch_pairs: int = 0
    """Pairs per optimiser step; 0 picks ceil(train pairs / steps_per_epoch)."""
    steps_per_epoch: int = 16
    """Optimiser steps per epoch when batch_pairs is 0 (so S, M and L sets take alike many steps)."""
    max_epochs: int = 100
    """Upper bound on epochs over the training pairs."""
    patience: int = 10
    """Stop after this many epochs without a lower validation loss; the best net is kept."""
    seed: int = 0
    """Seed of the initialisation and the pair shuffling."""
    device: str = "cpu"
    """Torch device."""
    threads: int = 1
    """Torch CPU threads during the fit (0: torch's default). The matmuls are small, so extra
    threads mostly add hand-offs between them."""

    def __post_init__(self):
        if any(h <= 0 for h in self.hidden):
            raise UsageError(f"--hidden {','.join(map(str, self.hidden))}: widths must be positive")
        if self.lr <= 0:
            raise UsageError(f"--lr {self.lr} must be > 0")
        if self.weight_decay < 0:
            raise UsageError(f"--weight-decay {self.weight_decay} must be >= 0")
        if self.batch_pairs < 0 or self.steps_per_epoch < 1:
            raise UsageError("--batch-pairs must be >= 0 (0: auto) and steps_per_epoch >= 1")
        if self.threads < 0:
            raise UsageError(f"--set threads={self.threads} must be >= 0 (0: torch's default)")
        if self.max_epochs < 1 or self.patience < 1:
            raise UsageError("--max-epochs and --patience must be >= 1")

    def batch_size(self, n_pairs: int) -> int:
        return self.batch_pairs or max(1, -(-n_pairs // self.steps_per_epoch))


@dataclasses.dataclass
class FitResult:
    net: RewardNet
    columns: np.ndarray
    epochs: int
    best_epoch: int
    seconds: float
    history: list[dict]
    metrics: dict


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


def prepare(ds: PreferenceDataset, columns: np.ndarray, device: str = "cpu"):
    """Tensors of the dataset's feature view: x (n, T, F_view), mask (n, T)."""
    trajs = ds.trajectories
    x = torch.as_tensor(trajs.features[..., columns], dtype=torch.float32, device=device)
    mask = torch.as_tensor(trajs.mask, dtype=torch.float32, device=device)
    return x, mask


def make_net(cfg: FitConfig, ds: PreferenceDataset, columns: np.ndarray) -> RewardNet:
    train_idx = ds.splits["train"].index
    trajs = ds.trajectories
    mean, std = standardiser(trajs.features[train_idx][..., columns], trajs.mask[train_idx])
    with torch_seed(cfg.seed):
        return RewardNet(len(columns), cfg.hidden, mean, std)


def fit_bradley_terry(ds: PreferenceDataset, columns: np.ndarray, cfg: FitConfig,
                      per_pair: bool = False, epochs: int | None = None) -> FitResult:
    """Fit on `cfg.threads` torch threads; see `_fit`."""
    with torch_threads(cfg.threads):
        return _fit(ds, columns, cfg, per_pair, epochs)


def _fit(ds: PreferenceDataset, columns: np.ndarray, cfg: FitConfig, per_pair: bool,
         epochs: int | None) -> FitResult:
    """Fit a reward net to the train split, early-stopping on the validation loss.

    Args:
        columns: feature columns the net reads.
        per_pair: run the thesis' Algorithm 1 loop (one forward per pair) instead of the batched
            step; same net, same minibatches, same optimiser.
        epochs: run exactly this many epochs (no early stopping), e.g. to match another run.
    """
    device = torch.device(cfg.device)
    x, mask = prepare(ds, columns, cfg.device)
    net = make_net(cfg, ds, columns).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    train, val = ds.splits["train"], ds.splits["val"]
    if len(train) == 0:
        raise UsageError("the --prefs training split has no labelled pairs (did the teacher skip them all?)")
    pairs = torch.as_tensor(train.pairs, dtype=torch.long, device=device)
    label = torch.as_tensor(train.label, dtype=torch.float32, device=device)
    gen = torch.Generator().manual_seed(cfg.seed)
    step: Callable[[torch.Tensor], float] = (
        _per_pair_step(net, x, mask, pairs, label, opt) if per_pair
        else _batched_step(net, x, mask, pairs, label, opt)
    )
    n_epochs = epochs if epochs is not None else cfg.max_epochs
    batch = cfg.batch_size(len(pairs))
    best = (float("inf"), 0, {k: v.detach().clone() for k, v in net.state_dict().items()})
    history: list[dict] = []
    t0 = time.perf_counter()
    bad = 0
    with progress.task("reward-fit" + (" (per pair)" if per_pair else ""), total=n_epochs) as bar:
        for epoch in range(1, n_epochs + 1):
            net.train()
            order = torch.randperm(len(pairs), generator=gen).to(device)
            train_loss = 0.0
            for start in range(0, len(order), batch):
                idx = order[start:start + batch]
                train_loss += step(idx) * len(idx)
            net.eval()
            v = evaluate_pairs(net, x, mask, val)
            history.append({"epoch": epoch, "train_loss": train_loss / len(order),
                            "val_loss": v["loss"], "val_accuracy": v["accuracy"]})
            bar.advance(1, loss=history[-1]["train_loss"], val=v["loss"])
            if v["loss"] < best[0]:
                best = (v["loss"], epoch, {k: t.detach().clone() for k, t in net.state_dict().items()})
                bad = 0
            else:
                bad += 1
                if epochs is None and bad >= cfg.patience:
                    break
    seconds = time.perf_counter() - t0
    net.load_state_dict(best[2])
    net.eval()
    net = net.cpu()
    x, mask = x.cpu(), mask.cpu()
    metrics: dict = {"epochs": len(history), "best_epoch": best[1], "fit_seconds": seconds,
                     "batch_pairs": batch}
    for name, ps in ds.splits.items():
        for k, val_ in evaluate_pairs(net, x, mask, ps).items():
            metrics[f"{name}/{k}"] = val_
    return FitResult(net=net, columns=np.asarray(columns), epochs=len(history), best_epoch=best[1],
                     seconds=seconds, history=history, metrics=metrics)


def _batched_step(net, x, mask, pairs, label, opt):
    def step(idx: torch.Tensor) -> float:
        loss, _ = bt_loss_unique(net, x, mask, pairs[idx], label[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return float(loss.detach())

    return step


def _per_pair_step(net, x, mask, pairs, label, opt):
    pairs_l = pairs.tolist()
    label_l = label.tolist()

    def step(idx: torch.Tensor) -> float:
        opt.zero_grad(set_to_none=True)
        total = 0.0
        n = len(idx)
        for k in idx.tolist():  # Alg. 1: one pair at a time
            i, j = pairs_l[k]
            loss = bt_loss_per_pair(net, x, mask, i, j, label_l[k]) / n
            loss.backward()
            total += float(loss.detach())
        opt.step()
        return total

    return step
