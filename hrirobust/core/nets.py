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
