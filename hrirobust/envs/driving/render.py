"""Top-down pictures of a driving environment with planned trajectories (PNG, matplotlib)."""

from __future__ import annotations

from pathlib import Path

import torch

from hrirobust.envs.driving import core

COLOURS = ("tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive")


def draw(ax, env: torch.Tensor, trajectories: list[torch.Tensor] | None = None,
         labels: list[str] | None = None, title: str | None = None) -> None:
    """Draw environment (8,) and ego trajectories (each (T+1, 12) states) on a matplotlib axis."""
    from matplotlib.patches import Polygon, Rectangle

    trajectories = trajectories or []
    steps = max((t.shape[0] for t in trajectories), default=11)
    y_lo, y_hi = -0.6, max(1.8, float(env[1::2].max()) + 0.4)
    ax.add_patch(Rectangle((core.FENCES[0], y_lo), core.FENCES[1] - core.FENCES[0], y_hi - y_lo,
                           color="0.85", zorder=0))
    for xf in core.FENCES:
        ax.plot([xf, xf], [y_lo, y_hi], color="k", lw=2)
    for xl in (-0.5 * core.LANE_WIDTH, 0.5 * core.LANE_WIDTH):
        ax.plot([xl, xl], [y_lo, y_hi], color="w", lw=1.5, ls=(0, (6, 6)))
    ax.axvspan(core.GOAL_LANE - core.LANE_WIDTH / 2, core.GOAL_LANE + core.LANE_WIDTH / 2,
               color="tab:green", alpha=0.08, zorder=0)

    def car(x, y, colour, alpha=1.0):
        ax.add_patch(Rectangle((x - 0.03, y - 0.055), 0.06, 0.11, color=colour, alpha=alpha, zorder=3))

    e = env.tolist()
    dy = core.DT * core.CAR_SPEED
    for i in (0, 2):
        for t in range(steps):  # ghosts of the human car over the trajectory
            car(e[i], e[i + 1] + t * dy, "tab:red", alpha=0.08)
        car(e[i], e[i + 1], "tab:red")
    for i in (4, 6):
        ax.add_patch(Polygon([[e[i] - 0.025, e[i + 1] - 0.025], [e[i] + 0.025, e[i + 1] - 0.025],
                              [e[i], e[i + 1] + 0.03]], color="tab:orange", zorder=3))
    car(0.0, 0.0, "gold")
    for k, tr in enumerate(trajectories):
        label = labels[k] if labels and k < len(labels) else None
        ax.plot(tr[:, 0], tr[:, 1], "-o", ms=2.5, color=COLOURS[k % len(COLOURS)], label=label, zorder=4)
    if labels:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, 0.0), fontsize=6, frameon=False)
    ax.set_xlim(core.FENCES[0] - 0.12, core.FENCES[1] + 0.12)
    ax.set_ylim(y_lo, y_hi)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=8)


def render_png(path: str | Path, env: torch.Tensor, trajectories: list[torch.Tensor] | None = None,
               labels: list[str] | None = None, title: str | None = None) -> Path:
    """Write a top-down PNG of `env` with the given trajectories (atomically)."""
    from hrirobust.core.plots import save_figure, subplots

    fig, ax = subplots(figsize=(2.6, 5.2), dpi=110)
    draw(ax, env, trajectories, labels, title)
    return save_figure(fig, path)
