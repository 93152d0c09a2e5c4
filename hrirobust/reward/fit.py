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
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Iterator

import numpy as np
import torch
import torch.nn.functional as F
from threadpoolctl import threadpool_limits

from hrirobust.core import progress
from hrirobust.core.device import torch_threads
from hrirobust.core.errors import UsageError
from hrirobust.core.nets import BestState
from hrirobust.core.rng import torch_seed
from hrirobust.prefs.dataset import PairSet, PreferenceDataset
from hrirobust.reward.model import RewardNet, standardiser

SCHEDULES = ("batched", "thesis", "accumulate")
INPUTS = ("auto", "standardised", "raw")
ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8
LEAKY_SLOPE = 0.01
"""torch.nn.LeakyReLU's default negative slope, as the papers' net (F.leaky_relu)."""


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


class ThesisReference:
    """The papers' learn_reward loop with autograd: per epoch a fresh shuffle of the pairs, then
    per pair zero_grad, two forward passes, cross-entropy over [R_i, R_j], backward and one
    torch.optim.Adam step. Slow (Python and autograd per pair); the NumPy `ThesisLoop` follows it."""

    def __init__(self, net: RewardNet, x: torch.Tensor, mask: torch.Tensor, pairs: np.ndarray,
                 label: np.ndarray, cfg: FitConfig):
        self.net, self.x, self.mask = net, x, mask
        self.pairs, self.label = pairs.tolist(), label.tolist()
        self.opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.rng = np.random.default_rng(cfg.seed)

    def epoch(self) -> float:
        total = 0.0
        for k in self.rng.permutation(len(self.pairs)).tolist():
            i, j = self.pairs[k]
            self.opt.zero_grad()
            loss = bt_loss_per_pair(self.net, self.x, self.mask, i, j, self.label[k])
            loss.backward()
            self.opt.step()
            total += float(loss.detach())
        return total / len(self.pairs)


class ThesisLoop:
    """The papers' loop (see `ThesisReference`) in NumPy float32: the MLP's forward and backward
    passes for one pair derived by hand, then torch.optim.Adam's update (coupled weight decay,
    bias-corrected moments, eps added to the corrected root) on one flat parameter vector.

    Inputs are pre-scaled once with the net's (fixed) standardiser, which equals scaling inside
    the forward pass. After every epoch the weights are copied back into the torch net, which the
    caller validates and checkpoints.
    """

    def __init__(self, net: RewardNet, x: torch.Tensor, mask: torch.Tensor, pairs: np.ndarray,
                 label: np.ndarray, cfg: FitConfig):
        self.net = net
        self.linears = [m for m in net.mlp if isinstance(m, torch.nn.Linear)]
        mean, std = net.mean.cpu().numpy(), net.std.cpu().numpy()
        self.x = np.ascontiguousarray(((x.cpu().numpy() - mean) / std).astype(np.float32))  # (n, T, F)
        self.mask = np.ascontiguousarray(mask.cpu().numpy().astype(np.float32))  # (n, T)
        self.T = self.x.shape[1]
        self.pairs = np.asarray(pairs, dtype=np.int64)
        self.label = np.asarray(label, dtype=np.float64)
        self.lr, self.wd = float(cfg.lr), float(cfg.weight_decay)
        self.rng = np.random.default_rng(cfg.seed)
        # one flat vector holds every parameter; W[k], b[k] are views into it (and G into grads)
        shapes = []
        for lin in self.linears:
            shapes.append(tuple(lin.weight.shape))
            if lin.bias is not None:
                shapes.append(tuple(lin.bias.shape))
        size = sum(int(np.prod(s)) for s in shapes)
        self.P = np.empty(size, np.float32)
        self.G = np.zeros(size, np.float32)
        self.m = np.zeros(size, np.float32)
        self.v = np.zeros(size, np.float32)
        self.t = 0
        self.W, self.b, self.gW, self.gb = [], [], [], []
        off = 0
        for lin in self.linears:
            for arr, garr, tensor in ((self.W, self.gW, lin.weight), (self.b, self.gb, lin.bias)):
                if tensor is None:
                    arr.append(None)
                    garr.append(None)
                    continue
                n = tensor.numel()
                view = self.P[off:off + n].reshape(tuple(tensor.shape))
                view[...] = tensor.detach().cpu().numpy()
                arr.append(view)
                garr.append(self.G[off:off + n].reshape(tuple(tensor.shape)))
                off += n

    def _step(self, i: int, j: int, y: float) -> float:
        """One pair: loss before the step, then gradients and the Adam update in place."""
        T, W, b = self.T, self.W, self.b
        h = self.x[[i, j]].reshape(2 * T, -1)  # (2T, F): both trajectories in one pass
        acts, hs = [], [h]
        for k in range(len(W) - 1):
            a = h @ W[k].T
            a += b[k]
            acts.append(a)
            h = np.maximum(a, LEAKY_SLOPE * a)
            hs.append(h)
        r = (h @ W[-1].T).reshape(2, T)  # per-step rewards; W[-1] has no bias
        mi, mj = self.mask[i], self.mask[j]
        ret_i, ret_j = float(r[0] @ mi), float(r[1] @ mj)
        d = ret_j - ret_i  # logit of "j preferred"
        p = 1.0 / (1.0 + np.exp(-d)) if d >= 0 else np.exp(d) / (1.0 + np.exp(d))
        loss = y * np.logaddexp(0.0, -d) + (1.0 - y) * np.logaddexp(0.0, d)
        g = p - y  # dL/dR_j = -dL/dR_i
        dr = np.concatenate([-g * mi, g * mj]).astype(np.float32)[:, None]  # (2T, 1)
        np.matmul(dr.T, hs[-1], out=self.gW[-1])
        dh = dr @ W[-1]  # (2T, H_last)
        for k in range(len(W) - 2, -1, -1):
            # LeakyReLU's derivative as torch takes it: 1 where a > 0, else the slope
            da = dh * np.maximum(np.sign(acts[k]), LEAKY_SLOPE)
            np.matmul(da.T, hs[k], out=self.gW[k])
            np.sum(da, axis=0, out=self.gb[k])
            if k:
                dh = da @ W[k]
        self._adam()
        return float(loss)

    def _adam(self) -> None:
        """torch.optim.Adam (single-tensor path): grad += wd * p; m.lerp_(grad, 1 - b1);
        v = b2 v + (1 - b2) grad^2; p -= lr / bc1 * m / (sqrt(v) / sqrt(bc2) + eps)."""
        b1, b2 = ADAM_BETAS
        P, G, m, v = self.P, self.G, self.m, self.v
        self.t += 1
        if self.wd:
            G += self.wd * P
        m += (1.0 - b1) * (G - m)
        v *= b2
        v += (1.0 - b2) * (G * G)
        bc1 = 1.0 - b1 ** self.t
        bc2_sqrt = float(np.sqrt(1.0 - b2 ** self.t))
        denom = np.sqrt(v)
        denom /= bc2_sqrt
        denom += ADAM_EPS
        P -= (self.lr / bc1) * (m / denom)

    def epoch(self) -> float:
        total = 0.0
        pairs, label = self.pairs, self.label
        with blas_threads(1):  # (100 x 128) @ (128 x 64) products: threads only add hand-offs
            for k in self.rng.permutation(len(pairs)).tolist():
                total += self._step(int(pairs[k, 0]), int(pairs[k, 1]), float(label[k]))
        self.sync()
        return total / len(pairs)

    def sync(self) -> None:
        """Copy the NumPy weights into the torch net."""
        with torch.no_grad():
            for lin, w, bias in zip(self.linears, self.W, self.b):
                lin.weight.copy_(torch.from_numpy(w))
                if bias is not None:
                    lin.bias.copy_(torch.from_numpy(bias))


@contextlib.contextmanager
def blas_threads(n: int) -> Iterator[None]:
    """Run the block with NumPy's BLAS on `n` threads, restoring its setting after."""
    with threadpool_limits(limits=n, user_api="blas"):
        yield
