"""MLP actor-critic policies with built-in observation normalisation, saved as artifacts.

A `Policy` holds an actor (Gaussian mean with a state-independent log-std for `Box` actions,
logits for `Discrete` ones), a critic, and running observation statistics. `act()` is the
numpy entry point every consumer uses (rollouts, evaluation, preference data generation);
`sample()` / `evaluate()` are the torch entry points PPO uses.

Artifact (kind "policy", schema 1): one `policy-<agent>.safetensors` per agent and, in the
manifest's meta, `env_id`, `agents` (name -> spec: observation/action space, hidden sizes,
activation) and, for single-agent artifacts, the same spec at the top level.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from hrirobust.core.artifacts import load_artifact, load_state, write_artifact
from hrirobust.core.errors import UsageError
from hrirobust.rl.running_stats import RunningMeanStd

KIND = "policy"
SCHEMA = 1
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "leaky_relu": nn.LeakyReLU}
LOG_2PI = math.log(2 * math.pi)


def space_spec(space) -> dict[str, Any]:
    """A JSON description of a gymnasium `Box` or `Discrete` space."""
    import gymnasium as gym

    if isinstance(space, gym.spaces.Discrete):
        return {"type": "discrete", "n": int(space.n)}
    if isinstance(space, gym.spaces.Box):
        return {"type": "box", "shape": list(space.shape), "low": space.low.tolist(),
                "high": space.high.tolist()}
    raise UsageError(f"space {space} is not supported; policies need Box or Discrete spaces")


def _init_pair(fan_in: int, fan_out: int, gains: tuple[float, float]) -> torch.Tensor:
    """(2, fan_in, fan_out) weights, orthogonal init per member (actor, critic)."""
    w = torch.empty(2, fan_out, fan_in)
    for k in range(2):
        nn.init.orthogonal_(w[k], gains[k])
    return w.transpose(1, 2).contiguous()


class Policy(nn.Module):
    """Actor-critic MLP for one agent.

    Args:
        obs_space_spec: `space_spec` of the (Box) observation space.
        act_space_spec: `space_spec` of the action space (Box or Discrete).
        hidden: hidden layer sizes, shared by actor and critic (separate weights).
        activation: one of tanh, relu, leaky_relu.
        log_std_init: initial log standard deviation of Gaussian actions.
        obs_clip: normalised observations are clipped to [-obs_clip, obs_clip].
    """

    def __init__(self, obs_space_spec: Mapping, act_space_spec: Mapping, hidden: Sequence[int] = (64, 64),
                 activation: str = "tanh", log_std_init: float = 0.0, obs_clip: float = 10.0):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise UsageError(f"activation {activation!r} is not one of {', '.join(ACTIVATIONS)}")
        self.obs_spec = dict(obs_space_spec)
        self.act_spec = dict(act_space_spec)
        self.hidden = tuple(int(h) for h in hidden)
        self.activation = activation
        self.obs_clip = float(obs_clip)
        self.obs_dim = int(np.prod(self.obs_spec["shape"]))
        self.discrete = self.act_spec["type"] == "discrete"
        self.act_dim = int(self.act_spec["n"]) if self.discrete else int(np.prod(self.act_spec["shape"]))
        # Actor and critic are two MLPs of the same shape stacked along a leading dim of 2, so one
        # batched matmul per layer runs both (half the ops and autograd nodes of two nn.Sequentials).
        sizes = [self.obs_dim, *self.hidden, self.act_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for i in range(len(sizes) - 1):
            last = i == len(sizes) - 2
            gains = (0.01, 1.0) if last else (math.sqrt(2), math.sqrt(2))
            self.weights.append(nn.Parameter(_init_pair(sizes[i], sizes[i + 1], gains)))
            self.biases.append(nn.Parameter(torch.zeros(2, 1, sizes[i + 1])))
        self._act_fn = {"tanh": torch.tanh, "relu": torch.relu,
                        "leaky_relu": torch.nn.functional.leaky_relu}[activation]
        if not self.discrete:
            self.log_std = nn.Parameter(torch.full((self.act_dim,), float(log_std_init)))
            self.register_buffer("act_low", torch.tensor(self.act_spec["low"], dtype=torch.float32))
            self.register_buffer("act_high", torch.tensor(self.act_spec["high"], dtype=torch.float32))
        self.register_buffer("obs_mean", torch.zeros(self.obs_dim, dtype=torch.float64))
        self.register_buffer("obs_var", torch.ones(self.obs_dim, dtype=torch.float64))
        self.register_buffer("obs_count", torch.tensor(1e-4, dtype=torch.float64))
        self.normalize_obs = True

    def spec(self) -> dict[str, Any]:
        return {"observation_space": self.obs_spec, "action_space": self.act_spec, "hidden": list(self.hidden),
                "activation": self.activation, "obs_clip": self.obs_clip, "normalize_obs": self.normalize_obs}

    # -- observation statistics --
    @property
    def obs_rms(self) -> RunningMeanStd:
        """The running observation statistics, on this policy's float64 buffers (updates write through)."""
        return RunningMeanStd(mean=self.obs_mean.numpy(), var=self.obs_var.numpy(), count=self.obs_count.numpy())

    def update_obs_stats(self, obs: np.ndarray) -> None:
        """Merge a batch of raw observations (batch, obs_dim) into the running statistics."""
        self.obs_rms.update(obs)

    def norm_obs(self, obs: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Raw observations (batch, obs_dim) -> normalised float32 tensor."""
        x = (obs.detach().cpu().numpy() if torch.is_tensor(obs) else np.asarray(obs)).reshape(-1, self.obs_dim)
        if self.normalize_obs:
            x = self.obs_rms.normalize(x, self.obs_clip)
        return torch.from_numpy(x.astype(np.float32, copy=False))

    # -- torch entry points (inputs already normalised) --
    def heads(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(actor output (batch, act_dim): mean or logits, value (batch,))."""
        h = x.unsqueeze(0).expand(2, *x.shape)
        ws, bs = self.layers()
        n = len(ws)
        for i in range(n):
            h = torch.baddbmm(bs[i], h, ws[i])
            if i < n - 1:
                h = self._act_fn(h)
        return h[0], h[1, :, 0]

    def layers(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """(weights, biases) as plain lists; indexing a ParameterList is slow (string keys)."""
        return list(self.weights._parameters.values()), list(self.biases._parameters.values())

    def actor(self, x: torch.Tensor) -> torch.Tensor:
        return self.heads(x)[0]

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.heads(x)[1]

    def sample(self, x: torch.Tensor, generator: torch.Generator | None = None):
        """Sample actions: returns (actions, log_prob, value); continuous actions are unclipped."""
        out, v = self.heads(x)
        if self.discrete:
            logp_all = torch.log_softmax(out, -1)
            a = torch.multinomial(logp_all.exp(), 1, generator=generator).squeeze(-1)
            return a, logp_all.gather(-1, a[:, None]).squeeze(-1), v
        std = self.log_std.exp()
        eps = torch.randn(out.shape, generator=generator)
        a = out + std * eps
        logp = (-0.5 * eps.square() - self.log_std - 0.5 * LOG_2PI).sum(-1)
        return a, logp, v

    def evaluate(self, x: torch.Tensor, actions: torch.Tensor):
        """(log_prob, entropy, value) of `actions` under the current parameters."""
        out, v = self.heads(x)
        if self.discrete:
            logp_all = torch.log_softmax(out, -1)
            logp = logp_all.gather(-1, actions.long().reshape(-1, 1)).squeeze(-1)
            ent = -(logp_all.exp() * logp_all).sum(-1)
            return logp, ent, v
        z = (actions - out) / self.log_std.exp()
        logp = (-0.5 * z.square() - self.log_std - 0.5 * LOG_2PI).sum(-1)
        ent = (0.5 + 0.5 * LOG_2PI + self.log_std).sum().expand(out.shape[0])
        return logp, ent, v

    def mode(self, x: torch.Tensor) -> torch.Tensor:
        out = self.actor(x)
        return out.argmax(-1) if self.discrete else out

    def to_env(self, actions: torch.Tensor) -> np.ndarray:
        """Torch actions -> numpy actions the env accepts (Box actions clipped to bounds)."""
        if self.discrete:
            return actions.numpy().astype(np.int64)
        return torch.maximum(torch.minimum(actions, self.act_high), self.act_low).numpy()

    # -- numpy entry point --
    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions for raw observations (batch, obs_dim): (batch, act_dim) floats or (batch,) ints.

        Stochastic actions draw their noise from `rng` (required unless deterministic).
        """
        x = self.norm_obs(obs)
        if deterministic:
            return self.to_env(self.mode(x))
        if rng is None:
            raise ValueError("Policy.act(deterministic=False) needs an rng")
        out = self.actor(x)
        if self.discrete:
            p = torch.softmax(out.double(), -1).numpy()
            u = rng.random((p.shape[0], 1))
            return np.minimum((p.cumsum(-1) < u).sum(-1), self.act_dim - 1).astype(np.int64)
        a = out + self.log_std.exp() * torch.from_numpy(rng.standard_normal(out.shape).astype(np.float32))
        return self.to_env(a)


def make_policies(env, cfg, seed: int) -> dict[str, Policy]:
    """A fresh policy per agent of vector env `env` (`hrirobust.rl.vec.agent_spaces`), with the
    network of `cfg` (a `PPOConfig`: hidden, activation, log_std_init, norm_obs), seeded by `seed`."""
    from hrirobust.core.rng import torch_seed
    from hrirobust.rl.vec import agent_spaces

    out = {}
    for i, (name, (osp, asp)) in enumerate(agent_spaces(env).items()):
        with torch_seed(seed + 7919 * i):
            out[name] = Policy(space_spec(osp), space_spec(asp), cfg.hidden, cfg.activation, cfg.log_std_init)
        out[name].normalize_obs = cfg.norm_obs
    return out


def policy_from_spec(spec: Mapping[str, Any], state: Mapping[str, torch.Tensor] | None = None,
                     where: str | os.PathLike = "policy weights") -> Policy:
    """A policy built from its manifest spec, with `state` (checked to fit, see `load_state`)."""
    p = Policy(spec["observation_space"], spec["action_space"], spec["hidden"], spec["activation"],
               obs_clip=spec.get("obs_clip", 10.0))
    p.normalize_obs = bool(spec.get("normalize_obs", True))
    if state is not None:
        load_state(p, state, where)
    p.eval()
    return p


def save_policy(out: str | os.PathLike, policies: Mapping[str, Policy] | Policy, env_id: str,
                config: Any = None, metrics: Mapping[str, Any] | None = None, inputs=(),
                meta: Mapping[str, Any] | None = None, history: list[Mapping] | None = None) -> None:
    """Write a "policy" artifact (one or several agents) at `out`; `history` goes to train.csv."""
    if isinstance(policies, Policy):
        policies = {"agent": policies}
    with write_artifact(out, KIND, SCHEMA, config=config, inputs=inputs) as w:
        specs = {}
        for name, p in policies.items():
            w.save_tensors(p.state_dict(), f"policy-{name}.safetensors")
            specs[name] = p.spec()
        w.meta["env_id"] = env_id
        w.meta["agents"] = specs
        if len(specs) == 1:
            w.meta.update(next(iter(specs.values())))
        w.meta.update(meta or {})
        w.metrics.update(metrics or {})
        if history:
            w.save_csv(list(history), "train.csv")


def load_policies(path: str | os.PathLike, what: str = "--policy") -> tuple[dict[str, Policy], dict]:
    """All agents' policies of a "policy" artifact, and its meta."""
    art = load_artifact(path, KIND, SCHEMA, what=what)
    art.need("meta.env_id", str)
    out = {}
    for name, spec in art.need("meta.agents", dict).items():
        state = art.load_tensors(f"policy-{name}.safetensors")
        with art.reading(f"meta.agents.{name}"):
            out[name] = policy_from_spec(spec, state, art.path / f"policy-{name}.safetensors")
    return out, art.meta


def load_policy(path: str | os.PathLike, agent: str | None = None, what: str = "--policy") -> Policy:
    """One policy of a "policy" artifact; `agent` picks one of a multi-agent artifact.

    The returned policy carries `env_id` and `agent` attributes from the manifest.
    """
    policies, meta = load_policies(path, what)
    if agent is None:
        if len(policies) != 1:
            raise UsageError(f"{what} {path} holds agents {', '.join(policies)}; choose one with --agent")
        agent = next(iter(policies))
    if agent not in policies:
        raise UsageError(f"{what} {path} has no agent {agent!r}; it has {', '.join(policies)}")
    p = policies[agent]
    p.env_id = meta["env_id"]
    p.agent = agent
    return p
