"""What every policy network shares, below `policies` and `sac_policy`: JSON space specs and the
activations by name."""

from __future__ import annotations

from typing import Any

from torch import nn

from hrirobust.core.errors import UsageError

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "leaky_relu": nn.LeakyReLU}


def space_spec(space) -> dict[str, Any]:
    """A JSON description of a gymnasium `Box` or `Discrete` space."""
    import gymnasium as gym

    if isinstance(space, gym.spaces.Discrete):
        return {"type": "discrete", "n": int(space.n)}
    if isinstance(space, gym.spaces.Box):
        return {"type": "box", "shape": list(space.shape), "low": space.low.tolist(),
                "high": space.high.tolist()}
    raise UsageError(f"space {space} is not supported; policies need Box or Discrete spaces")
