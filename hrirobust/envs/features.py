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
        view: "full" (every column), "causal" (columns tagged causal, plus indicators), a
            comma-separated string / list of feature names, or "full-without:A,B" /
            "causal-without:A,B": that view less the named features (the thesis' partial
            observability, §3.5: Feeding without its food features).
    """
    if len(names) != len(tags):
        raise ValueError("names and tags differ in length")
    if isinstance(view, str) and "-without:" in view:
        base, _, dropped = view.partition("-without:")
        if base not in VIEWS:
            raise UsageError(f"--features {view}: the view before -without: must be one of {', '.join(VIEWS)}")
        drop = [d.strip() for d in dropped.split(",") if d.strip()]
        cols = feature_columns(names, tags, base)
        if not drop:
            raise UsageError(f"--features {view}: name the features to leave out after -without:")
        feature_columns(names, tags, drop)  # every name must exist (one line naming the bad ones)
        gone = [d for d in drop if names.index(d) not in set(cols.tolist())]
        if gone:
            raise UsageError(f"--features {view}: {', '.join(gone)} is not in the {base} view")
        keep = np.array([c for c in cols if names[c] not in set(drop)])
        if keep.size == 0:
            raise UsageError(f"--features {view}: that leaves no feature")
        return keep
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
