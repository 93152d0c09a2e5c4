"""Bradley–Terry reward fitting from pairwise preferences (thesis Alg. 1).

P(tau_i < tau_j) = exp(R(tau_j)) / (exp(R(tau_i)) + exp(R(tau_j))), R the sum of per-step
rewards; the loss is cross-entropy over [R_i, R_j] against the (possibly soft) label.

Three schedules (`FitConfig.schedule`), the same net, loss, Adam and early stopping:

* ``thesis`` — the papers' loop (`learn_reward` in trex/model.py of the public code of Tien et
  al. 2023 and Freedman et al. 2021): every epoch the training pairs are shuffled and **one Adam
  step is taken per pair** (52,326 steps per epoch on the L set). `inputs="auto"` then feeds the
  raw features, as that code does. The loop is sequential by nature; it runs a hand-derived
  forward/backward and Adam step in NumPy (`ThesisLoop`), checked step by step against the
  same loop written with autograd and `torch.optim.Adam` (`reference=True`), which is the
  papers' code path.
* ``batched`` (default, fast) — `steps_per_epoch` large-batch steps per epoch on standardised
  inputs. A minibatch of pairs touches far fewer unique trajectories than 2 x pairs (324
  trajectories make 52,326 pairs): each step runs the net once over the batch's unique
  trajectories, sums their steps into returns and gathers the pair logits from those returns.
* ``accumulate`` — the batched schedule with Alg. 1's per-pair forward/backward passes, their
  gradients accumulated into each of the same steps: the reference the batched step is checked
  against (same optimisation path, not the papers' schedule).

The schedules are different optimisers of the same loss: one step per pair takes ~3,000x more,
much smaller-batch steps than `batched`, and (with raw inputs) learns a different reward.

This module is the fit: its config, the data it trains on, the epoch loop with validation and
early stopping, and the batched and accumulate steps. The loss is `reward.bt`; the thesis
schedule's per-pair loop is `reward.thesis_loop`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np
import torch

from hrirobust.core import progress
from hrirobust.core.device import torch_threads
from hrirobust.core.errors import UsageError
from hrirobust.core.nets import BestState
from hrirobust.core.rng import torch_seed
from hrirobust.prefs.dataset import PreferenceDataset
from hrirobust.reward.bt import bt_loss_per_pair, bt_loss_unique, evaluate_pairs
from hrirobust.reward.model import RewardNet, standardiser
from hrirobust.reward.thesis_loop import ThesisLoop, ThesisReference

SCHEDULES = ("batched", "thesis", "accumulate")
INPUTS = ("auto", "standardised", "raw")

__all__ = ["FitConfig", "FitResult", "ThesisLoop", "ThesisReference", "bt_loss_per_pair", "bt_loss_unique",
           "cfg_steps", "evaluate_pairs", "fit_bradley_terry", "make_net", "prepare"]


@dataclasses.dataclass(frozen=True)
class FitConfig:
    features: str = "full"
    """Feature view: full, causal, or comma-separated feature names."""
    hidden: tuple[int, ...] = (128, 64)
    """Hidden layer widths of the reward MLP (LeakyReLU)."""
    lr: float = 1e-2
    """Adam learning rate (thesis' Reacher value; Feeding and Itch 1e-3)."""
    weight_decay: float = 1e-4
    """Adam weight decay, coupled L2 as torch.optim.Adam's (thesis: Reacher 1e-4, Feeding 1e-5,
    Itch 1e-3)."""
    schedule: str = "batched"
    """batched: steps_per_epoch large-batch steps per epoch (fast); thesis: one Adam step per pair
    in a fresh shuffle every epoch (the papers' learn_reward loop); accumulate: the batched steps
    with per-pair passes accumulated (reference for batched)."""
    inputs: str = "auto"
    """standardised (the training steps' mean and std, fixed in the net), raw (the papers' code),
    or auto: raw for the thesis schedule, standardised otherwise."""
    batch_pairs: int = 0
    """Pairs per optimiser step (batched, accumulate); 0 picks ceil(train pairs / steps_per_epoch)."""
    steps_per_epoch: int = 16
    """Optimiser steps per epoch when batch_pairs is 0 (so S, M and L sets take alike many steps)."""
    max_epochs: int = 100
    """Upper bound on epochs over the training pairs (the papers: 100)."""
    patience: int = 10
    """Stop after this many epochs without a lower validation loss; the best net is kept."""
    seed: int = 0
    """Seed of the initialisation and the pair shuffling."""
    device: str = "cpu"
    """Torch device (the thesis schedule runs on the CPU in NumPy)."""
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
        if self.schedule not in SCHEDULES:
            raise UsageError(f"--schedule {self.schedule!r}: use one of {', '.join(SCHEDULES)}")
        if self.inputs not in INPUTS:
            raise UsageError(f"--inputs {self.inputs!r}: use one of {', '.join(INPUTS)}")
        if self.batch_pairs < 0 or self.steps_per_epoch < 1:
            raise UsageError("--batch-pairs must be >= 0 (0: auto) and steps_per_epoch >= 1")
        if self.threads < 0:
            raise UsageError(f"--set threads={self.threads} must be >= 0 (0: torch's default)")
        if self.max_epochs < 1 or self.patience < 1:
            raise UsageError("--max-epochs and --patience must be >= 1")

    def batch_size(self, n_pairs: int) -> int:
        if self.schedule == "thesis":
            return 1
        return self.batch_pairs or max(1, -(-n_pairs // self.steps_per_epoch))

    @property
    def resolved_inputs(self) -> str:
        """standardised or raw (auto resolved by the schedule)."""
        if self.inputs != "auto":
            return self.inputs
        return "raw" if self.schedule == "thesis" else "standardised"


@dataclasses.dataclass
class FitResult:
    net: RewardNet
    columns: np.ndarray
    epochs: int
    best_epoch: int
    seconds: float
    history: list[dict]
    metrics: dict
    meta: dict = dataclasses.field(default_factory=dict)
    """schedule, inputs (raw or standardised, as the net scales them) and warm_start."""


def prepare(ds: PreferenceDataset, columns: np.ndarray, device: str = "cpu"):
    """Tensors of the dataset's feature view: x (n, T, F_view), mask (n, T)."""
    trajs = ds.trajectories
    x = torch.as_tensor(trajs.features[..., columns], dtype=torch.float32, device=device)
    mask = torch.as_tensor(trajs.mask, dtype=torch.float32, device=device)
    return x, mask


def make_net(cfg: FitConfig, ds: PreferenceDataset, columns: np.ndarray,
             init: RewardNet | None = None) -> RewardNet:
    """A fresh net (seeded; standardiser from the training steps unless inputs are raw), or a copy
    of `init` (warm start: its weights and its input scaling)."""
    if init is not None:
        net = RewardNet(len(columns), cfg.hidden)
        try:
            net.load_state_dict(init.state_dict())
        except RuntimeError as e:
            raise UsageError(f"--init: the reward's net does not match --hidden/--features ({e})") from e
        return net
    mean = std = None
    if cfg.resolved_inputs == "standardised":
        train_idx = ds.splits["train"].index
        trajs = ds.trajectories
        mean, std = standardiser(trajs.features[train_idx][..., columns], trajs.mask[train_idx])
    with torch_seed(cfg.seed):
        return RewardNet(len(columns), cfg.hidden, mean, std)


def fit_bradley_terry(ds: PreferenceDataset, columns: np.ndarray, cfg: FitConfig, epochs: int | None = None,
                      init: RewardNet | None = None, reference: bool = False) -> FitResult:
    """Fit on `cfg.threads` torch threads; see `_fit`.

    Args:
        epochs: run exactly this many epochs (no early stopping), e.g. to match another run.
        init: warm-start from this net (iterative learning; `reward-fit --init`).
        reference: thesis schedule only: run it with autograd and torch.optim.Adam, one pair at
            a time (the papers' code path) instead of the NumPy loop.
    """
    with torch_threads(cfg.threads):
        return _fit(ds, columns, cfg, epochs, init, reference)


def _fit(ds: PreferenceDataset, columns: np.ndarray, cfg: FitConfig, epochs: int | None,
         init: RewardNet | None, reference: bool) -> FitResult:
    """Fit a reward net to the train split, early-stopping on the validation loss."""
    train, val = ds.splits["train"], ds.splits["val"]
    if len(train) == 0:
        raise UsageError("the --prefs training split has no labelled pairs (did the teacher skip them all?)")
    if len(val) == 0:
        # early stopping needs a validation loss; without one the untrained net would be kept
        raise UsageError("the --prefs validation split has no labelled pairs; regenerate with --val >= 2 "
                         "(or a teacher that keeps some of its pairs)")
    thesis = cfg.schedule == "thesis"
    device = torch.device("cpu" if thesis else cfg.device)
    x, mask = prepare(ds, columns, str(device))
    net = make_net(cfg, ds, columns, init).to(device)
    pairs = torch.as_tensor(train.pairs, dtype=torch.long, device=device)
    label = torch.as_tensor(train.label, dtype=torch.float32, device=device)
    run_epoch: Callable[[], float]
    if thesis:
        loop = (ThesisReference if reference else ThesisLoop)(net, x, mask, train.pairs, train.label, cfg)
        run_epoch = loop.epoch
    else:
        opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        step = (_per_pair_step if cfg.schedule == "accumulate" else _batched_step)(net, x, mask, pairs, label, opt)
        run_epoch = _minibatch_epochs(step, len(pairs), cfg.batch_size(len(pairs)), cfg.seed, device)
    n_epochs = epochs if epochs is not None else cfg.max_epochs
    # the papers' rule counts an equal loss as no worse (learn_reward: `val_loss > min`)
    best = BestState(net, None if epochs is not None else cfg.patience, ties_improve=thesis)
    history: list[dict] = []
    t0 = time.perf_counter()
    with progress.task(f"reward-fit ({cfg.schedule})", total=n_epochs) as bar:
        for epoch in range(1, n_epochs + 1):
            net.train()
            train_loss = run_epoch()
            net.eval()
            v = evaluate_pairs(net, x, mask, val)
            history.append({"epoch": epoch, "train_loss": train_loss,
                            "val_loss": v["loss"], "val_accuracy": v["accuracy"]})
            bar.advance(1, loss=train_loss, val=v["loss"])
            if best.update(v["loss"], epoch):
                break
    seconds = time.perf_counter() - t0
    best.restore()
    net.eval()
    net = net.cpu()
    x, mask = x.cpu(), mask.cpu()
    metrics: dict = {"epochs": len(history), "best_epoch": best.epoch, "fit_seconds": seconds,
                     "batch_pairs": cfg.batch_size(len(pairs)),
                     "optimizer_steps": cfg_steps(cfg, len(pairs)) * len(history)}
    for name, ps in ds.splits.items():
        for k, val_ in evaluate_pairs(net, x, mask, ps).items():
            metrics[f"{name}/{k}"] = val_
    inputs = ("raw" if bool((net.mean == 0).all() and (net.std == 1).all()) else "standardised")
    return FitResult(net=net, columns=np.asarray(columns), epochs=len(history), best_epoch=best.epoch,
                     seconds=seconds, history=history, metrics=metrics,
                     meta={"schedule": cfg.schedule, "inputs": inputs, "warm_start": init is not None})


def cfg_steps(cfg: FitConfig, n_pairs: int) -> int:
    """Optimiser steps per epoch of `cfg`'s schedule on `n_pairs` training pairs."""
    return -(-n_pairs // cfg.batch_size(n_pairs))


def _minibatch_epochs(step: Callable[[torch.Tensor], float], n: int, batch: int, seed: int,
                      device: torch.device) -> Callable[[], float]:
    gen = torch.Generator().manual_seed(seed)

    def epoch() -> float:
        order = torch.randperm(n, generator=gen).to(device)
        total = 0.0
        for start in range(0, n, batch):
            idx = order[start:start + batch]
            total += step(idx) * len(idx)
        return total / n

    return epoch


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
