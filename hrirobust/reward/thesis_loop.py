"""The thesis schedule of `reward-fit`: the papers' loop, one Adam step per pair (thesis Alg. 1).

`learn_reward` in trex/model.py of the public code of Tien et al. 2023 and Freedman et al. 2021:
every epoch the training pairs are shuffled and one Adam step is taken per pair. `ThesisLoop`
runs it with a hand-derived forward/backward pass and Adam step in NumPy; `ThesisReference` is
the same loop with autograd and `torch.optim.Adam` (the papers' code path), which it is checked
against step by step. `reward.fit` runs the epochs, validation and early stopping around them.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Protocol

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from hrirobust.reward.bt import bt_loss_per_pair
from hrirobust.reward.model import RewardNet

ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8
LEAKY_SLOPE = 0.01
"""torch.nn.LeakyReLU's default negative slope, as the papers' net (F.leaky_relu)."""


class AdamSettings(Protocol):
    """What the loops read of a fit's config (`reward.fit.FitConfig` has it)."""

    @property
    def lr(self) -> float: ...
    @property
    def weight_decay(self) -> float: ...
    @property
    def seed(self) -> int: ...


class ThesisReference:
    """The papers' learn_reward loop with autograd: per epoch a fresh shuffle of the pairs, then
    per pair zero_grad, two forward passes, cross-entropy over [R_i, R_j], backward and one
    torch.optim.Adam step. Slow (Python and autograd per pair); the NumPy `ThesisLoop` follows it."""

    def __init__(self, net: RewardNet, x: torch.Tensor, mask: torch.Tensor, pairs: np.ndarray,
                 label: np.ndarray, cfg: AdamSettings):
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
                 label: np.ndarray, cfg: AdamSettings):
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
