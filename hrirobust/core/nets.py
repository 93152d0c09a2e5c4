"""The one MLP builder of the toolkit's small torch networks (rewards, discriminators, encoders)."""

from __future__ import annotations

from collections.abc import Callable, Sequence


def mlp(n_in: int, hidden: Sequence[int], n_out: int, act: Callable | None = None, last_act: bool = False,
        out_bias: bool = True):
    """`nn.Sequential(Linear, act, ..., Linear)`: `n_in` -> each of `hidden` -> `n_out`.

    Args:
        n_in: input size.
        hidden: hidden layer sizes (may be empty: one linear layer).
        n_out: output size.
        act: a callable making the activation module (default `nn.Tanh`; e.g.
            `lambda: nn.LeakyReLU(0.2)`).
        last_act: also put the activation after the output layer.
        out_bias: give the output layer a bias.

    The layers are numbered as `nn.Sequential` numbers them (`0.weight`, `2.weight`, ...), so
    state dicts saved from any earlier hand-built copy of this stack load unchanged.
    """
    from torch import nn

    act = act or nn.Tanh
    sizes = [int(n_in), *(int(h) for h in hidden), int(n_out)]
    layers: list = []
    for i in range(len(sizes) - 1):
        last = i == len(sizes) - 2
        layers.append(nn.Linear(sizes[i], sizes[i + 1], bias=out_bias or not last))
        if not last or last_act:
            layers.append(act())
    return nn.Sequential(*layers)


class BestState:
    """Early stopping with best-state keeping for one module's training loop.

    Call `update(val_loss, epoch)` after every epoch: it keeps a copy of the module's state
    whenever the loss is lower than the best so far (or equal, with `ties_improve`, the
    papers' rule), and returns True once `patience` epochs in a row brought no improvement.
    `restore()` loads the best state back. Before any update the best is the initial state.
    """

    def __init__(self, module, patience: int | None, min_delta: float = 0.0, ties_improve: bool = False):
        self.module, self.patience, self.min_delta, self.ties_improve = module, patience, min_delta, ties_improve
        self.loss, self.epoch, self.bad = float("inf"), 0, 0
        self.state = self._copy()

    def _copy(self) -> dict:
        return {k: v.detach().clone() for k, v in self.module.state_dict().items()}

    def update(self, loss: float, epoch: int = 0) -> bool:
        """Record one epoch's validation loss; whether to stop now (never, with patience None)."""
        if loss <= self.loss - self.min_delta if self.ties_improve else loss < self.loss - self.min_delta:
            self.loss, self.epoch, self.bad, self.state = loss, epoch, 0, self._copy()
            return False
        self.bad += 1
        return self.patience is not None and self.bad >= self.patience

    def restore(self) -> None:
        self.module.load_state_dict(self.state)


def train_epoch(order, batch: int, loss_of: Callable, opt) -> float:
    """One epoch of minibatch gradient steps over the examples in `order` (a permutation, or any
    index tensor): for each slice `idx` of `batch` indices, `loss_of(idx)` gives the minibatch
    loss, then zero-grad, backward, step. Returns the size-weighted mean minibatch loss."""
    total, n = 0.0, len(order)
    for start in range(0, n, batch):
        idx = order[start:start + batch]
        loss = loss_of(idx)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        total += float(loss.detach()) * len(idx)
    return total / max(n, 1)
