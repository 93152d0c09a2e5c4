"""Environments: gymnasium envs registered as `hrirobust/NAME-vN`, with named feature vectors.

Each env module (or subpackage) in this package that defines `REGISTRATIONS`, a list of
keyword dicts for `gymnasium.register` (id, entry_point, max_episode_steps, kwargs...), is
discovered by `register_envs()`, so adding an env touches no other file.
"""

from __future__ import annotations

import importlib
import pkgutil

_done = False


def register_envs() -> list[str]:
    """Register every hrirobust env with gymnasium (idempotent); returns their ids."""
    global _done
    import gymnasium as gym

    ids: list[str] = []
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith("_") or info.name == "features":
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        for reg in getattr(mod, "REGISTRATIONS", []):
            ids.append(reg["id"])
            if not _done and reg["id"] not in gym.registry:
                gym.register(**reg)
    _done = True
    return sorted(ids)


def make(env_id: str, **kwargs):
    """`gymnasium.make` for any env, with hrirobust's registered and a clear error otherwise."""
    import gymnasium as gym

    from hrirobust.core.errors import UsageError

    ids = register_envs()
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.Error as e:
        raise UsageError(f"--env {env_id!r}: {e}; hrirobust envs: {', '.join(ids)}") from e
