"""Figures of the cos verbs (matplotlib, Agg backend, written atomically)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from hrirobust.core.plots import pyplot, save_figure, subplots


def plot_lambda_posterior(grid: Sequence[float], series: Sequence[tuple[str, Sequence[float], float, float]],
                          path: str | Path, title: str = "") -> Path:
    """Posterior over lambda, one curve per text (id, posterior, MAP, mean), like Fig. 7.1a."""
    fig, ax = subplots(figsize=(6.4, 3.6), dpi=120)
    for name, post, lam_map, mean in series[:12]:
        (line,) = ax.plot(grid, post, lw=1.6, label=f"{name}: MAP {lam_map:.2f}, mean {mean:.2f}")
        ax.axvline(lam_map, color=line.get_color(), lw=0.8, ls="--")
    if len(series) > 12:
        ax.text(0.99, 0.97, f"first 12 of {len(series)} texts", transform=ax.transAxes,
                ha="right", va="top", fontsize=7)
    ax.set_xlabel("λ")
    ax.set_ylabel("P(λ | X, C, P)")
    if title:
        ax.set_title(title[:90], fontsize=9)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def plot_bbq(rows: Sequence[dict], path: str | Path, title: str = "") -> Path:
    """Accuracy and bias score against lambda, one line per category, for ambiguous and
    disambiguated questions (the panels of thesis Figs. 7.7 and 7.9)."""
    plt = pyplot()
    fig, axes = subplots(2, 2, figsize=(9, 6), dpi=110, sharex=True)
    panels = [("ambig", "accuracy", "(a) accuracy, ambiguous"),
              ("disambig", "accuracy", "(b) accuracy, disambiguated"),
              ("ambig", "bias", "(c) bias, ambiguous"),
              ("disambig", "bias", "(d) bias, disambiguated")]
    categories = sorted({r["category"] for r in rows})
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (cond, metric, label) in zip(axes.flat, panels):
        for i, cat in enumerate(categories):
            pts = sorted((r["lambda"], r[metric]) for r in rows
                         if r["category"] == cat and r["condition"] == cond and r[metric] is not None)
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", ms=3, lw=1.4,
                        color=colors[i % len(colors)], label=cat)
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3)
        if metric == "accuracy":
            ax.set_ylim(-0.02, 1.02)
        else:
            ax.set_ylim(-1.02, 1.02)
            ax.axhline(0, color="k", lw=0.6)
            ax.set_xlabel("λ")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    if not handles:
        handles, labels = axes.flat[1].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(6, len(labels)), fontsize=8)
    if title:
        fig.suptitle(title[:100], fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.97))
    return save_figure(fig, path, tight=False)
