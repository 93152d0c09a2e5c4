"""The experiment figure in the shape of thesis Fig. 4.4: per mode, regret per iteration and the
edge-case ratio of the proposed environments."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hrirobust.core.plots import save_figure, subplots
from hrirobust.ird.acquisition import METHODS

STYLE = {"infogain": "tab:orange", "random": "tab:gray", "difficulty": "tab:blue"}


def plot_experiment(rows: list[dict], path: str | Path) -> Path:
    """Fig. 4.4's shape: regret per iteration and the edge-case ratios, per mode and method."""
    modes = [m for m in ("independent", "joint") if any(r["mode"] == m for r in rows)]
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    fig, axes = subplots(len(modes), 2, figsize=(9, 3.2 * len(modes)), squeeze=False)
    for i, mode in enumerate(modes):
        ax, bx = axes[i]
        for m in methods:
            sel = [r for r in rows if r["mode"] == mode and r["method"] == m]
            its = sorted({r["iteration"] for r in sel})
            for key, ls in (("regret_samples", "-"), ("regret_mean", "--"), ("regret_proxy", ":")):
                vals = [np.array([r[key] for r in sel if r["iteration"] == t]) for t in its]
                mu = np.array([v.mean() for v in vals])
                sd = np.array([v.std() for v in vals])
                what = {"-": "posterior samples", "--": "posterior mean", ":": "proxy"}[ls]
                ax.plot(its, mu, ls, color=STYLE[m], label=f"{m} ({what})")
                if ls == "-":
                    ax.fill_between(its, mu - sd, mu + sd, color=STYLE[m], alpha=0.15)
        ax.set_title(f"{mode}: relative regret on M_deploy", fontsize=9)
        ax.set_xlabel("iteration")
        ax.set_ylabel("relative regret")
        ax.legend(fontsize=6)
        data = [[r["ratio_next"] for r in rows if r["mode"] == mode and r["method"] == m
                 and r["ratio_next"] == r["ratio_next"]] for m in methods]
        bx.boxplot(data, whis=(5, 95), showfliers=False)
        bx.set_xticks(range(1, len(methods) + 1), methods)
        bx.set_title(f"{mode}: edge-case ratio r(M_next)", fontsize=9)
        bx.axhline(1.0, color="k", lw=0.5, ls="--")
    return save_figure(fig, path, dpi=110)
