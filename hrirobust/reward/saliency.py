"""Gradient saliency of a learned reward along an episode, and `reward-eval saliency`.

d r_t / d x_t for each feature at each step of an episode, and each feature's spread over it
(std, variance, range), drawn as heatmaps with the features on the y axis (thesis Fig. 3.7).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from hrirobust.core.errors import UsageError
from hrirobust.reward.data import load_data, source_name
from hrirobust.reward.model import LoadedReward

FILES = ("saliency.png", "spread.png", "saliency.npz")
"""What `saliency_of_episode` writes."""


def saliency(net: nn.Module, x: np.ndarray) -> np.ndarray:
    """(T, F) gradient of the per-step reward r_t with respect to the features x_t of step t."""
    xt = torch.as_tensor(np.asarray(x, np.float32)).requires_grad_(True)
    r = net(xt)  # (T,) steps are independent, so d sum / d x_t = d r_t / d x_t
    (grad,) = torch.autograd.grad(r.sum(), xt)
    return grad.numpy()


def spread(x: np.ndarray) -> dict[str, np.ndarray]:
    """(F,) each: std, variance and range of each feature over one trajectory's (T, F) rows."""
    return {"std": x.std(0), "variance": x.var(0), "range": x.max(0) - x.min(0)}


def plot_heatmap(path, values: np.ndarray, row_names: Sequence[str], col_label: str, title: str,
                 col_names: Sequence[str] | None = None, diverging: bool = True, cbar_label: str = "") -> None:
    """A (rows, cols) heatmap with the row (feature) names on the y axis, written to `path`."""
    from hrirobust.core.plots import save_figure, subplots

    rows, cols = values.shape
    fig, ax = subplots(figsize=(min(12, 2 + 0.18 * cols + (1.5 if col_names else 0)), 1 + 0.32 * rows))
    if diverging:
        lim = float(np.abs(values).max()) or 1.0
        im = ax.imshow(values, aspect="auto", cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest")
    else:
        im = ax.imshow(values, aspect="auto", cmap="viridis", interpolation="nearest")
    ax.set_yticks(range(rows))
    ax.set_yticklabels(list(row_names), fontsize=8)
    if col_names is not None:
        ax.set_xticks(range(cols))
        ax.set_xticklabels(list(col_names), fontsize=8)
    ax.set_xlabel(col_label)
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, label=cbar_label)
    save_figure(fig, path, dpi=100)


def plot_spread(path, stats: dict[str, np.ndarray], row_names: Sequence[str], title: str) -> None:
    """One heatmap column per statistic (std, variance, range), each on its own colour scale (a
    variance is the square of a std: one shared scale would flatten the std column)."""
    from hrirobust.core.plots import save_figure, subplots

    rows = len(row_names)
    fig, axes = subplots(1, len(stats), figsize=(3.2 * len(stats) + 1.5, 1 + 0.32 * rows), sharey=True)
    for k, (ax, (name, v)) in enumerate(zip(np.atleast_1d(axes), stats.items())):
        im = ax.imshow(np.asarray(v)[:, None], aspect="auto", cmap="viridis", interpolation="nearest")
        ax.set_xticks([0])
        ax.set_xticklabels([name], fontsize=8)
        if k == 0:
            ax.set_yticks(range(rows))
            ax.set_yticklabels(list(row_names), fontsize=8)
        fig.colorbar(im, ax=ax, label=f"{name} (feature units{'²' if name == 'variance' else ''})")
    fig.suptitle(title, fontsize=10)
    save_figure(fig, path, dpi=100)


def saliency_of_episode(reward: str | os.PathLike, data: str | os.PathLike, out_dir: str | os.PathLike,
                        rng: np.random.Generator, episodes: int = 50, episode: int = 0) -> dict:
    """Write the saliency and spread heatmaps of one episode of `data` and their arrays (`FILES`)
    into `out_dir`; returns the mean saliency and the range of every feature of the view."""
    out_dir = Path(out_dir)
    rew = LoadedReward(reward)
    trajs = load_data(data, episodes, rng)
    rew.check_env(trajs.env_id, "--reward")
    rew.check_features(trajs.feature_names)
    if not 0 <= episode < len(trajs):
        raise UsageError(f"--episode {episode}: the data has {len(trajs)} episodes")
    t = trajs.subset([episode])
    x = t.features[0, : t.lengths[0]][:, rew.columns]  # (T, F_view)
    grad = saliency(rew.net, x)  # (T, F_view)
    sp = spread(x)
    names = rew.view_names
    name = source_name(data)
    moving = sp["range"] > 0  # a feature constant over the episode has no saliency to show
    hidden = int((~moving).sum())
    shown = moving if moving.any() else np.ones_like(moving)
    plot_heatmap(out_dir / "saliency.png", grad.T[shown], [n for n, k in zip(names, shown) if k], "timestep",
                 f"d reward / d feature along episode {episode} of {name}"
                 + (f" ({hidden} constant feature{'s' if hidden > 1 else ''} hidden)" if hidden and moving.any() else ""),
                 cbar_label="d reward / d feature (reward per feature unit)")
    plot_spread(out_dir / "spread.png", sp, names, f"feature spread, episode {episode} of {name}")
    np.savez_compressed(out_dir / "saliency.npz", saliency=grad, std=sp["std"], variance=sp["variance"],
                        range=sp["range"], features=x)
    mean_grad = grad.mean(axis=0)
    return {f"saliency/mean/{n}": float(g) for n, g in zip(names, mean_grad)} | {
        f"spread/range/{n}": float(r) for n, r in zip(names, sp["range"])}
