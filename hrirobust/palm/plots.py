"""Pictures of a robot's latent space (thesis Figs. 5.6-5.8): 2-D projections of the per-episode
mean encodings, coloured by the human's hidden parameter, out-of-distribution humans marked."""

from __future__ import annotations

from pathlib import Path

import numpy as np

COLOR_KEYS = ("alpha_h", "itch_s", "c_p")


def project_2d(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 2), explained variance ratio (2,)) of the PCA of `z` (n, k); k < 2 is padded."""
    z = np.asarray(z, dtype=np.float64)
    if z.shape[1] < 2:
        z = np.concatenate([z, np.zeros((len(z), 2 - z.shape[1]))], 1)
    c = z - z.mean(0)
    _, s, vt = np.linalg.svd(c, full_matrices=False)
    var = s ** 2 / max((s ** 2).sum(), 1e-12)
    xy, var = c @ vt[:2].T, var[:2]
    if xy.shape[1] < 2:  # fewer points than two: nothing to spread along a second axis
        xy = np.concatenate([xy, np.zeros((len(xy), 2 - xy.shape[1]))], 1)
        var = np.concatenate([var, np.zeros(2 - len(var))])
    return xy, var


def latent_points(rows: list[dict]) -> tuple[np.ndarray, list[dict]]:
    """All episodes' latents of evaluation rows and, per episode, its member's row."""
    zs, who = [], []
    for r in rows:
        for z in r.get("latents", []):
            zs.append(z)
            who.append(r)
    if not zs:
        raise ValueError("the evaluation rows hold no latents")
    return np.asarray(zs), who


def plot_latents(rows: list[dict], out: str | Path, title: str = "") -> Path:
    """Scatter the PCA of the latents of evaluation `rows` (train split: dots, others: crosses),
    coloured by the first hidden parameter of `COLOR_KEYS` the members have; writes a PNG."""
    from hrirobust.core.plots import save_figure, subplots

    z, who = latent_points(rows)
    xy, var = project_2d(z)
    key = next((k for k in COLOR_KEYS if k in who[0]["params"] or k == "c_p"), "c_p")
    color = np.array([w["params"].get(key, w["c_p"]) if key != "c_p" else w["c_p"] for w in who], dtype=float)
    ood = np.array([w["split"] != "train" for w in who])
    fig, ax = subplots(figsize=(5, 4.2))
    sc = ax.scatter(xy[~ood, 0], xy[~ood, 1], c=color[~ood], cmap="viridis", s=14, marker="o",
                    vmin=color.min(), vmax=color.max(), label="train humans")
    if ood.any():
        ax.scatter(xy[ood, 0], xy[ood, 1], c=color[ood], cmap="viridis", s=36, marker="x", vmin=color.min(),
                   vmax=color.max(), label="held-out (OOD) humans")
    fig.colorbar(sc, ax=ax, label=key)
    ax.set_xlabel(f"PC 1 ({100 * var[0]:.0f}%)")
    ax.set_ylabel(f"PC 2 ({100 * var[1]:.0f}%)")
    ax.set_title(title or "latent space")
    ax.legend(loc="best", fontsize=8)
    return save_figure(fig, out, dpi=110)
