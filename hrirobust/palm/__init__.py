"""PALM: latent partner embeddings for assistive robots, its baselines and test-time adaptation
(thesis ch. 5; He et al., "Learning Representations that Enable Generalization in Assistive
Tasks", CoRL 2022).

`load_model(dir)` returns (policy, wrap, meta): a `hrirobust.rl.policies.Policy`-compatible robot
and the function that gives a two-agent env the window of history it reads.

Importing the package registers PALM's closed-form PPO step (`hrirobust.palm.fast`) with the
engine (`hrirobust.rl.ppo_fast.register`); Python imports a package before any of its modules,
so every `PalmPolicy` the engine meets has its step registered.

It also registers the "palm-model" partner loader (`hrirobust.palm.partner.load_palm_partner`)
with `hrirobust.humans.partners`, so `load_partner(PALM_ARTIFACT, "robot")` gives a stateful robot
that rebuilds its window from the episode (RIGID's frontier of a PALM robot; RIGID does not import
PALM).
"""

from __future__ import annotations

from hrirobust.humans.partners import register_partner_loader as _register
from hrirobust.palm import fast as _fast  # noqa: F401  (registers the closed-form step)
from hrirobust.palm.artifact import KIND as _KIND
from hrirobust.palm.partner import load_palm_partner as _load_palm_partner

_register(_KIND, _load_palm_partner)


def load_model(path, what: str = "--model"):
    """(policy, wrap, meta) of a palm-model artifact; see `hrirobust.palm.artifact.load_model`."""
    from hrirobust.palm.artifact import load_model as _load

    return _load(path, what)
