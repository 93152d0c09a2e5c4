"""PALM: latent partner embeddings for assistive robots, its baselines and test-time adaptation
(thesis ch. 5; He et al., "Learning Representations that Enable Generalization in Assistive
Tasks", CoRL 2022).

`load_model(dir)` returns (policy, wrap, meta): a `hrirobust.rl.policies.Policy`-compatible robot
and the function that gives a two-agent env the window of history it reads.

Importing the package registers PALM's closed-form PPO step (`hrirobust.palm.fast`) with the
engine (`hrirobust.rl.ppo_fast.register`); Python imports a package before any of its modules,
so every `PalmPolicy` the engine meets has its step registered.
"""

from __future__ import annotations

from hrirobust.palm import fast as _fast  # noqa: F401  (registers the closed-form step)


def load_model(path, what: str = "--model"):
    """(policy, wrap, meta) of a palm-model artifact; see `hrirobust.palm.artifact.load_model`."""
    from hrirobust.palm.artifact import load_model as _load

    return _load(path, what)
