"""SAC's networks: a tanh-squashed Gaussian actor and twin Q critics, saved as "policy" artifacts.

`SACPolicy` holds the actor (an MLP whose last layer gives the Gaussian's mean and log std, the
log std clamped to [-20, 2] as SB3's), the twin critics as stacked tensors (`q_w.<i>` (2, in, out),
`q_b.<i>` (2, 1, out): both Q networks in one `torch.baddbmm` per layer), and running
observation statistics. `act()` is the numpy entry point every consumer uses, as `Policy.act`:
deterministic actions are tanh(mean), scaled to the action bounds, so `policy-eval`,
`policy-rollout` and `prefs-generate` take a SAC policy as they take a PPO one.

The artifact is the "policy" kind of `hrirobust.rl.policies` (which this module does not import:
that one builds this class) with `algo: "sac"` in the spec;
`policies.policy_from_spec` builds this class from it. The critics travel in the artifact, so a
warm start (`--init`) continues them; the target critics and the temperature live in the
checkpoint only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from hrirobust.core.errors import UsageError
from hrirobust.core.nets import mlp
from hrirobust.rl.running_stats import ObservationStats
from hrirobust.rl.spaces import ACTIVATIONS, space_spec

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
"""SB3's clamp of the actor's log std."""
LOG_2PI = math.log(2 * math.pi)


class SACPolicy(ObservationStats, nn.Module):
    """Squashed Gaussian actor and twin Q critics for one agent with a Box action space.

    Args:
        obs_space_spec: `policies.space_spec` of the (Box) observation space.
        act_space_spec: `policies.space_spec` of the Box action space.
        hidden: hidden layer sizes of the actor and of each critic.
        activation: one of tanh, relu, leaky_relu.
        obs_clip: normalised observations are clipped to [-obs_clip, obs_clip].

    Layers are initialised as `nn.Linear`'s default (uniform in +-1/sqrt(fan_in)), as SB3's SAC.
    """

    def __init__(self, obs_space_spec: Mapping, act_space_spec: Mapping, hidden: Sequence[int] = (256, 256),
                 activation: str = "relu", obs_clip: float = 10.0):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise UsageError(f"activation {activation!r} is not one of {', '.join(ACTIVATIONS)}")
        if act_space_spec.get("type") != "box":
            raise UsageError("SAC needs a continuous (Box) action space; use --algo ppo for discrete actions")
        self.obs_spec, self.act_spec = dict(obs_space_spec), dict(act_space_spec)
        self.hidden = tuple(int(h) for h in hidden)
        self.activation = activation
        self.obs_clip = float(obs_clip)
        self.obs_dim = int(np.prod(self.obs_spec["shape"]))
        self.act_dim = int(np.prod(self.act_spec["shape"]))
        self.discrete = False
        self._act_fn = {"tanh": torch.tanh, "relu": torch.relu,
                        "leaky_relu": torch.nn.functional.leaky_relu}[activation]
        self.actor_net = mlp(self.obs_dim, self.hidden, 2 * self.act_dim, ACTIVATIONS[activation])
        sizes = [self.obs_dim + self.act_dim, *self.hidden, 1]
        self.q_w = nn.ParameterList()
        self.q_b = nn.ParameterList()
        for n_in, n_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(n_in)
            self.q_w.append(nn.Parameter(torch.empty(2, n_in, n_out).uniform_(-bound, bound)))
            self.q_b.append(nn.Parameter(torch.empty(2, 1, n_out).uniform_(-bound, bound)))
        low = torch.tensor(self.act_spec["low"], dtype=torch.float32).reshape(-1)
        high = torch.tensor(self.act_spec["high"], dtype=torch.float32).reshape(-1)
        if not (torch.isfinite(low).all() and torch.isfinite(high).all()):
            raise UsageError("SAC squashes actions into the action space's bounds; this env's are not finite")
        self.register_buffer("act_low", low)
        self.register_buffer("act_high", high)
        self.register_buffer("obs_mean", torch.zeros(self.obs_dim, dtype=torch.float64))
        self.register_buffer("obs_var", torch.ones(self.obs_dim, dtype=torch.float64))
        self.register_buffer("obs_count", torch.tensor(1e-4, dtype=torch.float64))
        self.normalize_obs = False

    def spec(self) -> dict[str, Any]:
        return {"algo": "sac", "observation_space": self.obs_spec, "action_space": self.act_spec,
                "hidden": list(self.hidden), "activation": self.activation, "obs_clip": self.obs_clip,
                "normalize_obs": self.normalize_obs}

    # -- torch entry points (inputs already normalised; actions in [-1, 1]) --
    def actor_out(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, clamped log std), each (batch, act_dim), of the pre-tanh Gaussian."""
        mu, log_std = self.actor_net(x).chunk(2, -1)
        return mu, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, x: torch.Tensor, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised squashed actions (batch, act_dim) in [-1, 1] and their log-probabilities
        (batch,), with the tanh change of variables: log N(u) - sum log(1 - tanh(u)^2 + 1e-6)."""
        mu, log_std = self.actor_out(x)
        eps = torch.randn(mu.shape, generator=generator)
        a = torch.tanh(mu + log_std.exp() * eps)
        logp = (-0.5 * eps.square() - log_std - 0.5 * LOG_2PI).sum(-1) - torch.log(1.0 - a.square() + 1e-6).sum(-1)
        return a, logp

    def mode(self, x: torch.Tensor) -> torch.Tensor:
        """The deterministic action tanh(mean), in [-1, 1]."""
        return torch.tanh(self.actor_out(x)[0])

    def q_values(self, x: torch.Tensor, a: torch.Tensor, params: Sequence[torch.Tensor] | None = None) -> torch.Tensor:
        """Both critics' Q(x, a): (2, batch). `params` (w0, b0, w1, b1, ...) replaces the critics'
        own (the target critics, or detached weights for the actor's loss)."""
        ws = params[0::2] if params is not None else list(self.q_w)
        bs = params[1::2] if params is not None else list(self.q_b)
        h = torch.cat([x, a], -1).unsqueeze(0).expand(2, -1, -1)
        for i, (w, b) in enumerate(zip(ws, bs)):
            h = torch.baddbmm(b, h, w)
            if i < len(ws) - 1:
                h = self._act_fn(h)
        return h.squeeze(-1)

    def critic_parameters(self) -> list[torch.Tensor]:
        """w0, b0, w1, b1, ... of the twin critics (the order `q_values(params=)` takes)."""
        return [t for pair in zip(self.q_w, self.q_b) for t in pair]

    def to_env(self, actions: torch.Tensor) -> np.ndarray:
        """Squashed actions in [-1, 1] -> numpy actions in the env's bounds."""
        return (self.act_low + (actions + 1.0) * 0.5 * (self.act_high - self.act_low)).numpy()

    # -- numpy entry point --
    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions (batch, act_dim) for raw observations (batch, obs_dim); stochastic actions draw
        their noise from `rng` (required unless deterministic)."""
        x = self.norm_obs(obs)
        if deterministic:
            return self.to_env(self.mode(x))
        if rng is None:
            raise ValueError("SACPolicy.act(deterministic=False) needs an rng")
        mu, log_std = self.actor_out(x)
        eps = torch.from_numpy(rng.standard_normal(mu.shape).astype(np.float32))
        return self.to_env(torch.tanh(mu + log_std.exp() * eps))


def make_sac_policy(obs_space, act_space, cfg, seed: int) -> SACPolicy:
    """A fresh `SACPolicy` for single-env spaces with the network of `cfg` (a `SACConfig`),
    its initialisation seeded by `seed`."""
    from hrirobust.core.rng import torch_seed

    with torch_seed(seed):
        p = SACPolicy(space_spec(obs_space), space_spec(act_space), cfg.hidden, cfg.activation)
    p.normalize_obs = cfg.norm_obs
    return p
