"""The data `reward-eval` reads: trajectories from any of three artifact kinds.

"trajectories" artifacts are used as they are, "preferences" give their training trajectories
(the reward-learning distribution) and "policy" artifacts are rolled out for `episodes`
episodes (e.g. the RL distribution).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from hrirobust.core.artifacts import load_artifact
from hrirobust.core.trajectories import Trajectories


def load_data(path: str | os.PathLike, episodes: int, rng: np.random.Generator,
              what: str = "--trajectories") -> Trajectories:
    """Trajectories from a trajectories, preferences (train split) or policy artifact."""
    art = load_artifact(path, ("trajectories", "preferences", "policy"), what=what)
    if art.kind == "trajectories":
        from hrirobust.core.trajectories import load_trajectories

        return load_trajectories(path, what)
    if art.kind == "preferences":
        from hrirobust.prefs.dataset import load_dataset

        ds = load_dataset(path, what)
        return ds.trajectories.subset(ds.splits["train"].index)
    from hrirobust.rl.policies import load_policy
    from hrirobust.rl.rollout import rollout

    pol = load_policy(path, what=what)
    return rollout(pol, pol.env_id, episodes, rng)


def source_name(path: str | os.PathLike) -> str:
    """The name a data source or reward goes by in metric keys: its folder's name."""
    return Path(path).name or str(path)
