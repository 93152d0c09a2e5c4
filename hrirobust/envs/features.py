"""Named, tagged per-step feature vectors, and views that select columns for reward learning.

An env with features exposes on its unwrapped instance::

    feature_names: tuple[str, ...]   # ordered, e.g. ("fingertip_target_x", ..., "action_0")
    feature_tags:  tuple[str, ...]   # one per name: "causal", "distractor" or "indicator"

and puts the step's feature vector (float32, shape (n_features,)) in `info["features"]`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hrirobust.core.errors import UsageError

TAGS = ("causal", "distractor", "indicator")
VIEWS = ("full", "causal")


def feature_columns(names: Sequence[str], tags: Sequence[str], view: str | Sequence[str]) -> np.ndarray:
    """Column indices of a feature view.

    Args:
        names: the env's ordered feature names.
        tags: one tag per name.
        view: "full" (every column), "causal" (columns tagged causal, plus indicators), or a
            comma-separated string / list of feature names.
    """
    if len(names) != len(tags):
        raise ValueError("names and tags differ in length")
    if isinstance(view, str) and view in VIEWS:
        if view == "full":
            return np.arange(len(names))
        return np.array([i for i, t in enumerate(tags) if t in ("causal", "indicator")])
    wanted = [v.strip() for v in view.split(",")] if isinstance(view, str) else list(view)
    index = {n: i for i, n in enumerate(names)}
    missing = [w for w in wanted if w not in index]
    if missing:
        raise UsageError(
            f"--features: no feature named {', '.join(repr(m) for m in missing)}; "
            f"use full, causal, or names from: {', '.join(names)}"
        )
    return np.array([index[w] for w in wanted])
