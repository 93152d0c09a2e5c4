"""RIGID (thesis ch. 6): adversarial-but-natural humans and the natural-adversarial frontier.

    measures.py       naturalness measures over per-state key features (LS-GAN / chi^2, logistic
                      / KL, MMD), one `Measure` interface, and their artifact state
    features.py       the key features per env, read from the human's observations
    naturalness.py    the rigid-naturalness verb: train a measure, score held-out episodes
    frontier_math.py  LARGEST-JUMP and Algorithm 5's lambda refinement, Pareto sets, frontier AUC,
                      the normalisation of adversarialness (pure numpy)

Names of these modules are importable from here as well (loaded on first use, so importing the
pure-numpy frontier maths does not load torch).
"""

from __future__ import annotations

import importlib

_MODULES = ("frontier_math", "measures", "features", "naturalness")


def __getattr__(name: str):
    for mod in _MODULES:
        m = importlib.import_module(f"{__name__}.{mod}")
        if name in getattr(m, "__all__", ()):
            return getattr(m, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
