"""The one matplotlib set-up every figure of the toolkit shares: the headless Agg backend, a
figure from `subplots`, and `save_figure`, which writes it atomically (`core.artifacts.atomic_path`)
and closes it. Verbs draw on the axes they get; nothing here knows what a figure shows.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hrirobust.core.artifacts import atomic_path


def pyplot():
    """`matplotlib.pyplot` on the Agg backend (no display is ever needed; imported on first use,
    since matplotlib costs a second to import)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def subplots(*args: Any, **kwargs: Any):
    """`plt.subplots(...)` on the Agg backend: (figure, axes)."""
    return pyplot().subplots(*args, **kwargs)


def save_figure(fig, path: str | Path, tight: bool = True, **savefig: Any) -> Path:
    """Write `fig` to `path` atomically (the format follows the suffix) and close it.

    Args:
        fig: a matplotlib figure.
        path: the file to write; a killed write never leaves a half picture there.
        tight: apply `fig.tight_layout()` first.
        savefig: passed to `fig.savefig` (e.g. `dpi=110`).
    """
    plt = pyplot()
    try:
        if tight:
            fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, **savefig)
    finally:
        plt.close(fig)
    return Path(path)
