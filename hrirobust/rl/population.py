"""Population-batched PPO: K independent trainings in one process, stepped as one.

A population (co-optimised human-robot pairs, one RIGID round's adversaries, the seeds of one
method) is many small PPO runs of one network shape. Run one at a time, each pays Python and
kernel-launch overhead per env step and per minibatch that dwarfs its FLOPs. `train_population`
trains K `Member`s together and each remains its own run: its own env, weights, Adam state,
observation and return statistics, and seeded generator. What is shared is the work of a step:

* acting: per agent, the K members' actor-critics are one stacked MLP
  (`ppo_fast.StackedActorCritic` of K policies: (2K, out, in) weights, member k's actor at 2k and
  critic at 2k + 1), so the K members' actions for a step come from one batched matmul per layer;
  noise is drawn per member from its own generator;
* updating: the K members' minibatches (each shuffled by its own generator) go through one
  closed-form PPO step (`ppo_fast.gaussian_output_grads` over a member axis, the stacked backward),
  gradients clipped per member, one fused Adam kernel over every member's parameters;
* GAE over all members' envs at once.

Each member's env is stepped by itself (its rows are that member's: its hidden parameters, its
reset stream), so a member's run is `train_ppo`'s on its env with its seed: the same random
draws in the same order and, on CPU, the same floating-point results (the stacked matmuls compute
each member's slice as its own call would; `tests/test_rl_population.py` checks K = 1 and K = 3
against separate `train_ppo` runs bit for bit, and the returns).

The batched path needs a stacked closed-form step for the members' (policy type, auxiliary
loss type) (`register_stacked`: here the plain tanh/relu `Policy` without auxiliary loss;
`hrirobust.palm.fast` registers PALM's and the RNN's with `PalmAuxLoss`, so the seeds of one PALM
method train as one), Gaussian actions, no value clipping, a checked torch, no `target_kl` early
stop (members would stop at different minibatches), no learned reward, one policy spec per agent
across members and no checkpoints; `why_not_batched` says what stops it, and `train_population`
then trains the members one after another with `train_ppo` (the per-process path is
`hrirobust.core.executors` fan-out by the callers, kept for Ray). A policy that reads features of
its observation (`Policy.net_input`, PALM's window encoder) acts through its own `net_input`, one
call per member, and the stacked actor-critic on those.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch

from hrirobust.core import progress
from hrirobust.core.device import torch_threads
from hrirobust.rl import ppo_fast
from hrirobust.rl.collect import Collector
from hrirobust.rl.policies import Policy, linears, make_policies
from hrirobust.rl.ppo import (
    LogStdSchedule,
    PPOConfig,
    PPOResult,
    ceiling_schedule,
    compute_gae,
    log_std_ceiling,
    make_optimizer,
    train_ppo,
)
from hrirobust.rl.vec import agent_spaces

_HALF_LOG_2PI = math.log(math.sqrt(2 * math.pi))  # torch.distributions.Normal.log_prob's constant


@dataclasses.dataclass
class Member:
    """One run of a population: what `train_ppo(env, cfg, seed, policies=..., callback=...,
    log_std_schedule=...)` would take for it alone."""

    env: Any
    """A same-step-autoreset vector env of `cfg.num_envs` rows (`hrirobust.rl.vec`), this member's only."""
    seed: int
    """Seeds initialisation, sampling and env resets, as `train_ppo`'s `seed`."""
    policies: Mapping[str, Policy] | None = None
    """Start from these (warm start); default fresh ones from `seed`."""
    callback: Callable[[int, dict], None] | None = None
    """Called after every iteration with (iteration, this member's stats row)."""
    log_std_schedule: LogStdSchedule | None = None
    """As `train_ppo`'s."""
    torch_seed: int | None = None
    """Seed torch's global generator for this member's callbacks, as `with
    core.rng.torch_seed(s): train_ppo(...)` does for a run alone: each member's callbacks draw
    from a stream of their own, kept between iterations (a RIGID discriminator's updates)."""
    aux_loss: Any = None
    """As `train_ppo`'s `aux_loss` (one for every trained agent, or {agent: loss}); batched where a
    stacked step is registered for it (`register_stacked`). Its random draws come from a
    generator of its own (PALM's `PalmAuxLoss.generator`), so that they are this member's."""


_STACKED: dict[tuple[type, type], tuple[Callable[..., bool], Callable[..., Callable[[dict], torch.Tensor]]]] = {}
"""The stacked closed-form steps, keyed by (policy type, auxiliary loss type); see `register_stacked`."""


def register_stacked(policy_type: type, loss_type: type, applies: Callable[..., bool],
                     stepper: Callable[..., Callable[[dict], torch.Tensor]]) -> None:
    """Let members whose policies are exactly `policy_type`, trained with an auxiliary loss of
    exactly `loss_type` (`type(None)`: none), train batched: `applies(policies, cfg, aux_losses)`
    (one per member) says where the step holds, `stepper(policies, opts, cfg, aux_losses, net,
    log_std, g_log_std)` builds it on the run's stacked actor-critic `net`
    (`ppo_fast.StackedActorCritic` of the K policies, which acting reads too) and the (K, act) log
    stds with their gradient; the step takes a minibatch of (K, B, ...) tensors, writes the
    gradients, clips each member's (`per_member_clipper`), steps Adam (`fused_adam`) and returns
    the stats (K, S, B): `ppo_update`'s five, then the auxiliary loss where there is one. A higher
    layer registers its own (`hrirobust.palm.fast`), so this module never imports it."""
    _STACKED[(policy_type, loss_type)] = (applies, stepper)


def _aux_of(m: Member, n: str):
    if isinstance(m.aux_loss, Mapping):
        return m.aux_loss.get(n)
    return m.aux_loss


def why_not_batched_config(cfg: PPOConfig) -> str | None:
    """Why no members can train batched under `cfg` (None: the config allows it)."""
    if not (cfg.fast_update and ppo_fast.available()):
        return "the closed-form step is off (fast_update) or this torch is outside ppo_fast.TORCH_RANGE"
    if cfg.clip_vloss:
        return "clip_vloss"
    if cfg.target_kl is not None:
        return "target_kl (members would stop their epochs at different minibatches)"
    if cfg.activation not in ("tanh", "relu"):
        return f"activation {cfg.activation}"
    return None


def why_not_batched(members: Sequence[Member], cfg: PPOConfig) -> str | None:
    """Why `members` cannot train batched under `cfg` (None: they can)."""
    import gymnasium as gym

    why = why_not_batched_config(cfg)
    if why is not None:
        return why
    names = None
    for m in members:
        if m.env.num_envs != cfg.num_envs:
            return f"an env has {m.env.num_envs} envs but cfg.num_envs is {cfg.num_envs}"
        spaces = agent_spaces(m.env)
        if names is None:
            names = list(spaces)
        elif list(spaces) != names:
            return "members' envs have different agents"
        if not all(isinstance(act, gym.spaces.Box) for _, act in spaces.values()):
            return "discrete actions"
    fresh = None
    for n in names:
        pols = []
        for m in members:
            if m.policies is None:
                fresh = fresh or make_policies(members[0].env, cfg, 0)
                pols.append(fresh[n])
            else:
                pols.append(m.policies[n])
        auxs = [_aux_of(m, n) for m in members]
        if any(p.spec() != pols[0].spec() for p in pols):
            return (f"agent {n}: warm-started and fresh members differ in shape" if fresh is not None
                    else f"agent {n}: members' policies differ in shape")
        kinds = {(type(p), type(a)) for p, a in zip(pols, auxs)}
        if len(kinds) > 1:
            return f"agent {n}: members' policies or auxiliary losses differ in type"
        entry = _STACKED.get(kinds.pop())
        if entry is None:
            return (f"agent {n}: no stacked step for a {type(pols[0]).__name__}"
                    + (f" with a {type(auxs[0]).__name__}" if auxs[0] is not None else ""))
        if not entry[0](pols, cfg, auxs):
            return f"agent {n}: the stacked step of {type(pols[0]).__name__} does not apply (activation, shape or loss)"
    return None


def default_batch_members(n_members: int, cfg: PPOConfig, obs_dim: int = 64) -> int:
    """How many members to train at once by default: all of them, unless their rollout buffers
    and networks (a rough per-member estimate from `cfg`) would take more than half the memory
    available now."""
    per_step = cfg.num_envs * cfg.n_steps * (2 * obs_dim + 16) * 4 * 2  # two agents' buffers, float32
    width = max(cfg.hidden) if cfg.hidden else 64
    nets = 2 * 4 * 4 * width * (width + obs_dim)  # weights, grads, Adam's two moments
    per_member = per_step * 3 + nets + 64 * 2**20  # gathered epochs, env data and slack
    avail = _mem_available()
    if avail is None:
        return n_members
    return max(1, min(n_members, int(avail // 2 // per_member)))


def _mem_available() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def train_population(members: Sequence[Member], cfg: PPOConfig, *, frozen: tuple[str, ...] = (),
                     batch_members: int | None = None, name: str = "ppo-population") -> list[PPOResult]:
    """Train every member with PPO under `cfg`: batched, `batch_members` at a time (default
    `default_batch_members`), where `why_not_batched` is None, else one after another with
    `train_ppo`. Returns one `PPOResult` per member, in order; `wall_s` is the wall time of the
    batch a member trained in. A callback that raises stops its whole batch."""
    members = list(members)
    if not members:
        return []
    if why_not_batched(members, cfg) is not None:
        return [_train_alone(m, cfg, frozen) for m in members]
    k = batch_members or default_batch_members(len(members), cfg)
    out: list[PPOResult] = []
    for i in range(0, len(members), k):
        out += _PopulationRun(members[i:i + k], cfg, frozen, name).train()
    return out


def _train_alone(m: Member, cfg: PPOConfig, frozen: tuple[str, ...]) -> PPOResult:
    from hrirobust.core.rng import torch_seed

    ctx = torch_seed(m.torch_seed) if m.torch_seed is not None else contextlib.nullcontext()
    with ctx:
        return train_ppo(m.env, cfg, m.seed, policies=m.policies, frozen=frozen, callback=m.callback,
                         log_std_schedule=m.log_std_schedule, aux_loss=m.aux_loss)


class _PopulationRun:
    """The K members of one batch, trained together (see the module docstring)."""

    def __init__(self, members: list[Member], cfg: PPOConfig, frozen: tuple[str, ...], name: str):
        self.members, self.cfg, self.name = members, cfg, name
        K = self.K = len(members)
        self.names = list(agent_spaces(members[0].env))
        self.trained = [n for n in self.names if n not in frozen]
        self.pols = [dict(m.policies) if m.policies is not None else make_policies(m.env, cfg, m.seed) for m in members]
        self.opts = [{n: make_optimizer(p[n], cfg) for n in self.trained} for p in self.pols]
        self.aux = {n: [_aux_of(m, n) for m in members] for n in self.names}
        self.cols = [Collector(m.env, {n: p[n] for n in self.names}, cfg, {n: None for n in self.names},
                               learn_obs_stats=self.trained,
                               keep_raw_obs=[n for n in self.names if _aux_of(m, n) is not None])
                     for m, p in zip(members, self.pols)]
        self.gens = [torch.Generator().manual_seed(int(m.seed)) for m in members]
        self.rng_states = [_seeded_state(m.torch_seed) if m.torch_seed is not None else None for m in members]
        self.schedules = [[s for s in (m.log_std_schedule, ceiling_schedule(cfg)) if s is not None] for m in members]
        # per agent: the members' networks stacked, their log stds as rows of one (K, act) tensor
        self.nets, self.log_std, self.g_log_std, self.critic_heads = {}, {}, {}, {}
        # agents whose policies read features of their observation (`net_input`), not the observation
        self.features = {n: type(self.pols[0][n]).net_input is not Policy.net_input for n in self.names}
        with torch.no_grad():
            for n in self.names:
                ps = [p[n] for p in self.pols]
                self.nets[n] = ppo_fast.StackedActorCritic(ps)
                ls, gls = torch.stack([q.log_std.detach() for q in ps]), torch.zeros(K, ps[0].act_dim)
                for k, q in enumerate(ps):
                    q.log_std.data, q.log_std.grad = ls[k], gls[k]
                self.log_std[n], self.g_log_std[n] = ls, gls
                self.critic_heads[n] = [linears(q.critic_net)[-1] for q in ps]
        self.histories: list[list[dict]] = [[] for _ in members]

    # ------------------------------------------------------------------ training loop
    def train(self) -> list[PPOResult]:
        cfg, K = self.cfg, self.K
        t_start = time.perf_counter()
        n_iter = math.ceil(cfg.total_steps / cfg.batch_size)
        task = progress.task(self.name, total=K * cfg.total_steps)
        with torch_threads(cfg.threads):
            for c, m in zip(self.cols, self.members):
                c.reset(seed=int(m.seed))
            for it in range(n_iter):
                t_iter = time.perf_counter()
                lr = cfg.lr * (1.0 - it / n_iter) if cfg.anneal_lr else cfg.lr
                for opts in self.opts:
                    for o in opts.values():
                        for g in o.param_groups:
                            g["lr"] = lr
                self._hold_log_std(it, n_iter)
                self._collect()
                t_rollout = time.perf_counter() - t_iter
                rows = [{"iteration": it + 1, "global_step": (it + 1) * cfg.batch_size, "train/lr": lr}
                        for _ in range(K)]
                if cfg.max_log_std is not None:
                    for r in rows:
                        r["train/max_log_std"] = log_std_ceiling(cfg, it, n_iter)
                with torch_threads(cfg.update_threads or cfg.threads):
                    for n in self.trained:
                        for k, stats in enumerate(self._update(n)):
                            multi = self.cols[k].multi
                            rows[k].update({(f"train/{n}/" if multi else "train/") + s: v for s, v in stats.items()})
                for k, (c, row) in enumerate(zip(self.cols, rows)):
                    row.update(c.episode_stats())
                    row["time/iter_s"], row["time/rollout_s"] = time.perf_counter() - t_iter, t_rollout
                    self.histories[k].append(row)
                rets = [r["rollout/ep_return"] for r in rows if "rollout/ep_return" in r]
                task.advance(K * cfg.batch_size, ret=float(np.mean(rets)) if rets else float("nan"))
                for k, m in enumerate(self.members):
                    if m.callback is not None:
                        with self._member_rng(k):
                            m.callback(it + 1, rows[k])
        task.close()
        self._hold_log_std(n_iter, n_iter)
        wall = time.perf_counter() - t_start
        self._release()
        return [PPOResult(p, h, n_iter * cfg.batch_size, wall, 0) for p, h in zip(self.pols, self.histories)]

    def _hold_log_std(self, it: int, n_iter: int) -> None:
        for p, scheds in zip(self.pols, self.schedules):
            for s in scheds:
                s({n: p[n] for n in self.trained}, it, n_iter)

    @contextlib.contextmanager
    def _member_rng(self, k: int):
        """Torch's global generator on member k's own stream (when it has one) inside the block."""
        if self.rng_states[k] is None:
            yield
            return
        with torch.random.fork_rng(devices=[]):
            torch.random.set_rng_state(self.rng_states[k])
            try:
                yield
            finally:
                self.rng_states[k] = torch.random.get_rng_state()

    # ------------------------------------------------------------------ rollouts
    @torch.no_grad()
    def _collect(self) -> None:
        """One rollout of every member: `Collector.collect`'s steps, the actions of all members
        of an agent sampled in one stacked pass."""
        for t in range(self.cfg.n_steps):
            acts = [{} for _ in self.cols]
            for n in self.names:
                x = torch.stack([c.observe(n, t) for c in self.cols])
                a, logp, v = self._sample(n, x)
                for k, c in enumerate(self.cols):
                    acts[k][n] = c.record(n, t, a[k], logp[k], v[k])
            for c, act in zip(self.cols, acts):
                c.step(t, act)

    def _sample(self, n: str, x: torch.Tensor):
        """`Policy.sample` of every member at once: x (K, N, obs_dim) -> actions (K, N, act),
        log-probabilities (K, N), values (K, N); member k's noise from its own generator."""
        net = self.nets[n]
        if self.features[n]:  # each member's own feature pass (PALM's encoder), then the stacked layers
            x = torch.stack([c.pols[n].net_input(x[k]) for k, c in enumerate(self.cols)])
        K, N = x.shape[0], x.shape[1]
        # the stacked layers with torch's activations, as `Policy.sample`'s `nn.Sequential`s compute
        # them (the update's closed form may use other kernels of the same function)
        act = torch.tanh if net.tanh else torch.relu
        h = x.unsqueeze(1).expand(K, 2, N, x.shape[2]).reshape(2 * K, N, x.shape[2])
        for i in range(len(net.W) - 1):
            h = act(torch.baddbmm(net.b[i], h, net.Wt[i]))
        loc = torch.baddbmm(net.b[-1], h, net.Wt[-1]).view(K, 2, N, -1)[:, 0]
        # the value through each critic's own one-output layer, as `Policy.sample`'s: a batched
        # matmul one column wide rounds differently from it
        v = torch.stack([torch.nn.functional.linear(h[2 * k + 1], c.weight, c.bias).squeeze(-1)
                         for k, c in enumerate(self.critic_heads[n])])
        scale = self.log_std[n].exp().unsqueeze(1).expand_as(loc)
        noise = torch.stack([torch.randn(loc.shape[1:], generator=g) for g in self.gens])
        a = loc + scale * noise
        logp = (-((a - loc) ** 2) / (2 * scale ** 2) - scale.log() - _HALF_LOG_2PI).sum(-1)
        return a, logp, v

    # ------------------------------------------------------------------ updates
    def _update(self, n: str) -> list[dict[str, float]]:
        """`ppo.ppo_update` of agent `n` of every member, as one stacked step per minibatch;
        returns each member's mean stats."""
        cfg, K = self.cfg, self.K
        cols = self.cols
        with torch.no_grad():
            last = torch.cat([c.pols[n].value(c.pols[n].norm_obs(c.obs[n])) for c in cols])
        bufs = [c.bufs[n] for c in cols]
        cat = lambda key: torch.cat([b[key] for b in bufs], 1)  # noqa: E731  (T, K * N)
        adv, ret = compute_gae(cat("rewards"), cat("values"), torch.cat([c.dones for c in cols], 1), last, cfg)
        N = cfg.num_envs
        keys = [key for key in bufs[0] if key != "rewards"]
        batch = {key: torch.stack([b[key].flatten(0, 1) for b in bufs]) for key in keys}
        batch["adv"] = torch.stack([adv[:, k * N:(k + 1) * N].flatten() for k in range(K)])
        batch["returns"] = torch.stack([ret[:, k * N:(k + 1) * N].flatten() for k in range(K)])
        step = self._stepper(n)
        for c in cols:
            c.pols[n].train()
        rows = [step(mb) for mb in self._minibatches(batch)]
        for c in cols:
            c.pols[n].eval()
        S = rows[0].shape[1]
        names = ["pg_loss", "v_loss", "entropy", "approx_kl", "clipfrac", "aux_loss"][:S]
        out = []
        for k in range(K):
            means = torch.stack([r[k] for r in rows]).reshape(len(rows), S, -1).mean((0, 2))
            st = {s: float(v) for s, v in zip(names, means)}
            y, yhat = batch["returns"][k], batch["values"][k]
            st["explained_variance"] = float(1 - (y - yhat).var() / (y.var() + 1e-8))
            out.append(st)
        return out

    def _minibatches(self, batch: dict):
        """`ppo.minibatches` of every member: (K, size, ...) minibatches, member k's rows
        shuffled by its own generator."""
        cfg, K = self.cfg, self.K
        n = batch["adv"].shape[1]
        size = min(cfg.minibatch_size, n)
        n_mb = n // size
        rows = torch.arange(K)[:, None]
        for _epoch in range(cfg.epochs):
            perm = torch.stack([torch.randperm(n, generator=g)[:n_mb * size] for g in self.gens])
            shuffled = {key: v[rows, perm] for key, v in batch.items()}
            if cfg.norm_adv and size > 1:
                a = shuffled["adv"].view(K, n_mb, size)
                shuffled["adv"] = ((a - a.mean(-1, keepdim=True)) / (a.std(-1, keepdim=True) + 1e-8)).view(K, -1)
            for j in range(n_mb):
                yield {key: v[:, j * size:(j + 1) * size] for key, v in shuffled.items()}

    def _stepper(self, n: str):
        """One stacked closed-form minibatch step of agent `n` of all members (`register_stacked`'s
        for their policy and loss types): stats (K, S, B)."""
        pols = [p[n] for p in self.pols]
        make = _STACKED[(type(pols[0]), type(self.aux[n][0]))][1]
        return make(pols, [o[n] for o in self.opts], self.cfg, self.aux[n], self.nets[n], self.log_std[n],
                    self.g_log_std[n])

    def _release(self) -> None:
        """Give every member's parameters storage of their own again (they were views into the
        stacked layers) and drop the gradient views."""
        with torch.no_grad():
            for p in self.pols:
                for pol in p.values():
                    pol.eval()
                    for q in pol.parameters():
                        q.data = q.data.clone()
                        q.grad = None


def _plain_stacked_applies(pols: list[Policy], cfg, aux_losses) -> bool:
    return all(p.activation in ("tanh", "relu") for p in pols)


def _plain_stacked_stepper(pols: list[Policy], opts: list, cfg, aux_losses, net, log_std, g_log_std):
    """`ppo_fast._plain_stepper`'s step of K plain policies, stacked: stats (K, 5, B)."""
    K = len(pols)
    params = [list(q.parameters()) for q in pols]
    clip = per_member_clipper(params, cfg.max_grad_norm)
    adam = fused_adam(opts, params)

    def step(mb: dict) -> torch.Tensor:
        with torch.no_grad():
            hs = net.forward(mb["obs"])
            B = mb["adv"].shape[1]
            d_out, stats, g_ls = ppo_fast.gaussian_output_grads(log_std, hs[-1].view(K, 2, B, -1), mb, cfg)
            g_log_std.copy_(g_ls)
            net.backward(hs, d_out.view(2 * K, B, -1))
            clip()
        adam()
        return stats

    return step


def per_member_clipper(params: list[list[torch.nn.Parameter]], max_norm: float) -> Callable[[], None]:
    """A function that clips each member's gradients (of `params[k]`, which must hold `.grad`s
    when it is built) to global norm `max_norm`, as `ppo_fast.clip_grads_` does for a run alone."""
    grads = [q.grad for ps in params for q in ps]
    bounds = [0]
    for ps in params:
        bounds.append(bounds[-1] + len(ps))

    def clip() -> None:
        norms = torch._foreach_norm(grads)
        for a, b in zip(bounds, bounds[1:]):
            norm = torch.linalg.vector_norm(torch.stack(norms[a:b]))
            torch._foreach_mul_(grads[a:b], torch.clamp(max_norm / (norm + 1e-6), max=1.0))

    return clip


def fused_adam(opts: list[torch.optim.Optimizer], params: list[list[torch.nn.Parameter]]) -> Callable[[], None]:
    """Every member's `opt.step` (`ppo_fast.adam_stepper`) as one fused Adam call over all their
    parameters, once each optimiser's state exists; until then (the first update) each member's
    own `opt.step`, as a run alone takes it."""
    steps = [ppo_fast.adam_stepper(o, ps) for o, ps in zip(opts, params)]
    if any(s == o.step for s, o in zip(steps, opts)):
        def each() -> None:
            for s in steps:
                s()

        return each
    g = opts[0].param_groups[0]
    flat = [q for ps in params for q in ps]
    st = [o.state[q] for o, ps in zip(opts, params) for q in ps]
    exp_avgs, exp_avg_sqs, counts = [x["exp_avg"] for x in st], [x["exp_avg_sq"] for x in st], [x["step"] for x in st]
    beta1, beta2 = g["betas"]

    def step() -> None:
        with torch.no_grad():
            torch._foreach_add_(counts, 1)
            torch._fused_adam_(flat, [q.grad for q in flat], exp_avgs, exp_avg_sqs, [], counts, amsgrad=False,
                               lr=g["lr"], beta1=beta1, beta2=beta2, weight_decay=0.0, eps=g["eps"], maximize=False,
                               grad_scale=None, found_inf=None)

    return step


def _seeded_state(seed: int) -> torch.Tensor:
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return torch.random.get_rng_state()


register_stacked(Policy, type(None), _plain_stacked_applies, _plain_stacked_stepper)
