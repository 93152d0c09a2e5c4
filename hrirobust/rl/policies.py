"""MLP actor-critic policies with built-in observation normalisation, saved as artifacts.

A `Policy` holds an actor (Gaussian mean with a state-independent log-std for `Box` actions,
logits for `Discrete` ones) and a critic, two `nn.Sequential`s as in CleanRL's
`ppo_continuous_action.py`, and running observation statistics. `act()` is the numpy entry point
every consumer uses (rollouts, evaluation, preference data generation); `sample()` /
`evaluate()` are the torch entry points PPO uses (`torch.distributions.Normal` / `Categorical`).

Artifact (kind "policy", schema 1): one `policy-<agent>.safetensors` per agent and, in the
manifest's meta, `env_id`, `agents` (name -> spec: observation/action space, hidden sizes,
activation) and, for single-agent artifacts, the same spec at the top level. The safetensors
keys are `weights.<i>` / `biases.<i>` (actor and critic stacked, see `Policy`), `log_std`,
`act_low`, `act_high`, `obs_mean`, `obs_var`, `obs_count`: the layout of every artifact so far,
which `state_dict` writes and `load_state_dict` reads.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical, Normal

from hrirobust.core.artifacts import load_artifact, load_state, write_artifact
from hrirobust.core.errors import UsageError
from hrirobust.core.nets import mlp
from hrirobust.rl.running_stats import ObservationStats
from hrirobust.rl.spaces import ACTIVATIONS, space_spec  # noqa: F401  (space_spec: re-exported, its old home)

KIND = "policy"
SCHEMA = 1
LOG_2PI = math.log(2 * math.pi)


def linears(net: nn.Sequential) -> list[nn.Linear]:
    """The `nn.Linear` layers of `net`, in order."""
    return [m for m in net if isinstance(m, nn.Linear)]


@torch.no_grad()
def _init_actor_critic(actor: nn.Sequential, critic: nn.Sequential) -> None:
    """Orthogonal weights (gain sqrt 2; last layer 0.01 for the actor, 1 for the critic) and zero
    biases, as CleanRL's `layer_init`. Drawn layer by layer, actor then critic, with the critic's
    last row taken from an (act_dim, in) orthogonal matrix: the draws of the stacked layout this
    network had before, so a seed gives the network it gave then."""
    pairs = list(zip(linears(actor), linears(critic)))
    for i, (a, c) in enumerate(pairs):
        last = i == len(pairs) - 1
        nn.init.orthogonal_(a.weight, 0.01 if last else math.sqrt(2))
        w = torch.empty(a.out_features, c.in_features)
        nn.init.orthogonal_(w, 1.0 if last else math.sqrt(2))
        c.weight.copy_(w[:c.out_features])
        a.bias.zero_()
        c.bias.zero_()


class Policy(ObservationStats, nn.Module):
    """Actor-critic MLP for one agent.

    Args:
        obs_space_spec: `space_spec` of the (Box) observation space.
        act_space_spec: `space_spec` of the action space (Box or Discrete).
        hidden: hidden layer sizes, shared by actor and critic (separate weights).
        activation: one of tanh, relu, leaky_relu.
        log_std_init: initial log standard deviation of Gaussian actions.
        obs_clip: normalised observations are clipped to [-obs_clip, obs_clip].

    The actor (`actor_net`: Gaussian mean or logits) and the critic (`critic_net`: value) are two
    `nn.Sequential`s on `net_input(x)` (the normalised observation; a subclass may add features).
    Artifacts store both stacked, as `weights.<i>` (2, in, out) and `biases.<i>` (2, 1, out), actor
    first, the critic's last layer in column 0 of a layer as wide as the actor's (`state_dict`
    writes and `load_state_dict` reads that layout). `hrirobust.rl.ppo_fast` trains the same
    network in that stacked form.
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
        with torch.random.fork_rng(devices=[]):  # nn.Linear's own init draws; those that count come next
            self.actor_net = mlp(self.obs_dim, self.hidden, self.act_dim, ACTIVATIONS[activation])
            self.critic_net = mlp(self.obs_dim, self.hidden, 1, ACTIVATIONS[activation])
        _init_actor_critic(self.actor_net, self.critic_net)
        self._act_fn = {"tanh": torch.tanh, "relu": torch.relu,
                        "leaky_relu": torch.nn.functional.leaky_relu}[activation]
        """The activation as a function, for code that runs several policies as one (`humans.mixture`)."""
        if not self.discrete:
            self.log_std = nn.Parameter(torch.full((self.act_dim,), float(log_std_init)))
            self.register_buffer("act_low", torch.tensor(self.act_spec["low"], dtype=torch.float32))
            self.register_buffer("act_high", torch.tensor(self.act_spec["high"], dtype=torch.float32))
        self.register_buffer("obs_mean", torch.zeros(self.obs_dim, dtype=torch.float64))
        self.register_buffer("obs_var", torch.ones(self.obs_dim, dtype=torch.float64))
        self.register_buffer("obs_count", torch.tensor(1e-4, dtype=torch.float64))
        self.normalize_obs = True
        # the artifacts' layout (class docstring); the underscored registrations exist in every torch
        # this project supports, their public twins only in newer ones
        self._register_state_dict_hook(_to_stacked_layout)
        self._register_load_state_dict_pre_hook(_from_stacked_layout, with_module=True)

    def spec(self) -> dict[str, Any]:
        return {"observation_space": self.obs_spec, "action_space": self.act_spec, "hidden": list(self.hidden),
                "activation": self.activation, "obs_clip": self.obs_clip, "normalize_obs": self.normalize_obs}

    # -- torch entry points (inputs already normalised) --
    def net_input(self, x: torch.Tensor) -> torch.Tensor:
        """What the actor and the critic read of normalised observations `x` (batch, obs_dim)."""
        return x

    def heads(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(actor output (batch, act_dim): mean or logits, value (batch,))."""
        h = self.net_input(x)
        return self.actor_net(h), self.critic_net(h).squeeze(-1)

    def actor(self, x: torch.Tensor) -> torch.Tensor:
        return self.actor_net(self.net_input(x))

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic_net(self.net_input(x)).squeeze(-1)

    def distribution(self, out: torch.Tensor) -> Categorical | Normal:
        """The action distribution of actor outputs `out`; a Normal's log-probabilities and
        entropies are per action dimension (sum them). Without argument validation, which
        costs a tenth of a rollout step here; the parameters are finite by construction."""
        if self.discrete:
            return Categorical(logits=out, validate_args=False)
        return Normal(out, self.log_std.exp().expand_as(out), validate_args=False)

    def sample(self, x: torch.Tensor, generator: torch.Generator | None = None):
        """Sample actions: returns (actions, log_prob, value); continuous actions are unclipped."""
        out, v = self.heads(x)
        dist = self.distribution(out)
        if self.discrete:
            a = torch.multinomial(dist.probs, 1, generator=generator).squeeze(-1)
            return a, dist.log_prob(a), v
        a = dist.loc + dist.scale * torch.randn(out.shape, generator=generator)  # Normal.sample takes no generator
        return a, dist.log_prob(a).sum(-1), v

    def evaluate(self, x: torch.Tensor, actions: torch.Tensor):
        """(log_prob, entropy, value) of `actions` under the current parameters."""
        out, v = self.heads(x)
        dist = self.distribution(out)
        if self.discrete:
            return dist.log_prob(actions.long().reshape(-1)), dist.entropy(), v
        return dist.log_prob(actions).sum(-1), dist.entropy().sum(-1), v

    def mode(self, x: torch.Tensor) -> torch.Tensor:
        out = self.actor(x)
        return out.argmax(-1) if self.discrete else out

    def layers(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """The artifact's stacked layout, as copies: per layer (2, in, out) weights and (2, 1, out)
        biases, actor first (see the class docstring); for code that stacks several policies."""
        pairs = [_stack_pair(a, c) for a, c in zip(linears(self.actor_net), linears(self.critic_net))]
        return [w for w, _ in pairs], [b for _, b in pairs]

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


@torch.no_grad()
def _stack_pair(a: nn.Linear, c: nn.Linear) -> tuple[torch.Tensor, torch.Tensor]:
    """One layer of the stacked layout: (2, in, out) weights and (2, 1, out) biases of actor layer
    `a` and critic layer `c`, the critic's outputs in the first columns (the rest zero)."""
    w = torch.zeros(2, a.in_features, a.out_features)
    b = torch.zeros(2, 1, a.out_features)
    w[0], b[0, 0] = a.weight.t(), a.bias
    w[1, :, :c.out_features], b[1, 0, :c.out_features] = c.weight.t(), c.bias
    return w, b


def _linear_names(net: nn.Sequential) -> list[str]:
    return [name for name, m in net.named_children() if isinstance(m, nn.Linear)]


def _to_stacked_layout(module: Policy, state: dict, prefix: str, local_metadata) -> None:
    """State-dict hook: the actor's and critic's `nn.Linear` parameters as the artifacts' stacked
    `weights.<i>` / `biases.<i>`, in their place (the order of the keys is the one it always was)."""
    pairs = [_stack_pair(a, c) for a, c in zip(linears(module.actor_net), linears(module.critic_net))]
    stacked = {f"{prefix}weights.{i}": w for i, (w, _) in enumerate(pairs)}
    stacked.update({f"{prefix}biases.{i}": b for i, (_, b) in enumerate(pairs)})
    ours = (f"{prefix}actor_net.", f"{prefix}critic_net.")
    items = list(state.items())
    state.clear()
    for k, v in items:
        if not k.startswith(ours):
            state[k] = v
        elif stacked:
            state.update(stacked)
            stacked = {}


def _from_stacked_layout(module: Policy, state: dict, prefix: str, *_) -> None:
    """Load-state-dict pre-hook: the stacked `weights.<i>` / `biases.<i>` of an artifact into the
    actor's and critic's `nn.Linear` parameters. A mis-shaped tensor is left for `load_state_dict`
    to report."""
    names = zip(_linear_names(module.actor_net), _linear_names(module.critic_net), linears(module.critic_net))
    for i, (na, nc, c) in enumerate(names):
        w, b = state.get(f"{prefix}weights.{i}"), state.get(f"{prefix}biases.{i}")
        if w is None or b is None or w.dim() != 3 or b.dim() != 3 or w.shape[0] != 2 or b.shape[:2] != (2, 1):
            continue
        del state[f"{prefix}weights.{i}"], state[f"{prefix}biases.{i}"]
        k = c.out_features
        state[f"{prefix}actor_net.{na}.weight"], state[f"{prefix}actor_net.{na}.bias"] = w[0].t(), b[0, 0]
        state[f"{prefix}critic_net.{nc}.weight"], state[f"{prefix}critic_net.{nc}.bias"] = w[1, :, :k].t(), b[1, 0, :k]


def stacked_names(policy: Policy) -> dict[str, tuple[str, str]]:
    """{`weights.<i>` / `biases.<i>` of the stacked layout: (the actor's parameter, the critic's)}."""
    out = {}
    for i, (na, nc) in enumerate(zip(_linear_names(policy.actor_net), _linear_names(policy.critic_net))):
        out[f"weights.{i}"] = (f"actor_net.{na}.weight", f"critic_net.{nc}.weight")
        out[f"biases.{i}"] = (f"actor_net.{na}.bias", f"critic_net.{nc}.bias")
    return out


def stacked_parameter_names(policy: Policy) -> list[str]:
    """The parameters' names in the order they had while `policy`'s layers were stacked parameters
    (`weights.<i>`, then `biases.<i>`, where the actor's and critic's layers are now): the order
    that indexes the optimiser state of checkpoints written then."""
    names = [n for n, _ in policy.named_parameters()]
    ours = [i for i, n in enumerate(names) if n.startswith(("actor_net.", "critic_net."))]
    stacked = list(stacked_names(policy))
    return names[:ours[0]] + [k for k in stacked if k.startswith("weights.")] + \
        [k for k in stacked if k.startswith("biases.")] + names[ours[-1] + 1:]


def from_stacked_layout(policy: Policy, tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """`tensors` keyed by parameter names, the stacked `weights.<i>` / `biases.<i>` among them,
    with those split into the actor's and the critic's parameters (see `Policy`)."""
    out = dict(tensors)
    _from_stacked_layout(policy, out, "")
    return out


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
    """A policy built from its manifest spec, with `state` (checked to fit, see `load_state`); a spec
    with `algo: "sac"` builds a `hrirobust.rl.sac_policy.SACPolicy`, one with `algo: "scripted"` a
    `hrirobust.rl.scripted.ScriptedPolicy` (no weights: `state` must be empty)."""
    if spec.get("algo", "ppo") == "scripted":
        from hrirobust.rl.scripted import scripted_from_spec

        if state:
            raise UsageError(f"{where}: a scripted policy has no weights, the file holds {len(state)} tensors")
        return scripted_from_spec(spec).eval()
    if spec.get("algo", "ppo") == "sac":
        from hrirobust.rl.sac_policy import SACPolicy

        p = SACPolicy(spec["observation_space"], spec["action_space"], spec["hidden"], spec["activation"],
                      obs_clip=spec.get("obs_clip", 10.0))
    elif spec.get("algo", "ppo") != "ppo":
        raise UsageError(f"policy spec names algo {spec.get('algo')!r}; this hrirobust knows ppo, sac and scripted")
    else:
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
    if isinstance(policies, nn.Module):  # a Policy or a SACPolicy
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
