"""Batched PPO (Schulman et al. 2017; thesis §2, eq. 2.5) for one or several agents.

Each iteration of `train_ppo` collects `n_steps` from a same-step-autoreset vector env
(`hrirobust.rl.collect.Collector`), computes GAE advantages (`compute_gae`), then runs `epochs` passes of
minibatch updates of the clipped objective (`ppo_update`). The minibatch step, `minibatch_step`,
is autograd on public torch APIs; where `hrirobust.rl.ppo_fast.applies` (plain MLP, no auxiliary
loss, no value clipping, a checked torch; or a policy that brings its own closed-form step for its
auxiliary loss, as PALM's does) `ppo_fast` computes the same step in closed form.

Hooks: `reward_fn` (`hrirobust.core.rewards.RewardFn`) replaces the env's reward, on the whole
batch of envs at once; `aux_loss(policy, minibatch) -> scalar tensor` is added to every
minibatch's loss (`hrirobust.rl.bc.bc_aux_loss`, as PALM uses); either may be a dict {agent: fn}.
An env whose spaces are `Dict`s keyed by agent ("robot", "human") trains one policy per agent on
the shared reward (`reward_mode="shared"`) or on `info["agent_rewards"][name]` (`"per_agent"`);
`frozen` agents act but are not updated. docs/rl.md lists the features.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, Literal

import torch
from torch import nn

from hrirobust.core import progress
from hrirobust.core.artifacts import is_artifact
from hrirobust.core.device import torch_threads
from hrirobust.core.errors import UsageError
from hrirobust.core.rewards import RewardFn
from hrirobust.rl import ppo_fast
from hrirobust.rl.checkpoint import load_checkpoint, save_checkpoint
from hrirobust.rl.collect import Collector
from hrirobust.rl.policies import Policy, make_policies
from hrirobust.rl.scripted import is_scripted
from hrirobust.rl.vec import agent_spaces

AuxLoss = Callable[[Policy, dict], torch.Tensor]


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    total_steps: int = 1_000_000
    """Environment steps to train for (summed over envs)."""
    num_envs: int = 16
    """Parallel envs in the vector env."""
    n_steps: int = 64
    """Steps per env per iteration; one iteration's batch is num_envs * n_steps."""
    epochs: int = 10
    """Passes over each batch."""
    minibatch_size: int = 256
    """Transitions per gradient step."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_coef: float = 0.2
    """PPO ratio clip epsilon."""
    clip_vloss: bool = False
    """Clip the value update to clip_coef around the old value."""
    vf_coef: float = 0.5
    """Value loss weight (loss = mean squared error, as in SB3)."""
    ent_coef: float = 0.0
    """Entropy bonus weight."""
    lr: float = 3e-4
    """Adam learning rate (eps 1e-5)."""
    anneal_lr: bool = True
    """Decay the learning rate linearly to 0 over training."""
    max_grad_norm: float = 0.5
    """Clip the global gradient norm of each agent."""
    norm_adv: bool = True
    """Normalise advantages per minibatch."""
    norm_obs: bool = True
    """Normalise observations with running statistics (saved in the policy)."""
    norm_reward: bool = True
    """Scale rewards by the running std of the discounted return."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer sizes of actor and critic."""
    activation: str = "tanh"
    """tanh, relu or leaky_relu."""
    log_std_init: float = 0.0
    """Initial log std of Gaussian actions."""
    max_log_std: float | None = None
    """Ceiling on the trained agents' Gaussian action log std at the end of its schedule (None:
    none). Before every iteration's rollout each log std above the ceiling is set to it; the ceiling
    moves linearly from `max_log_std_start` at the first iteration to this value after a fraction
    `max_log_std_frac` of the iterations, and stays there; the final policies are held to it. Below
    the ceiling the log std is learned as usual. A task whose reward needs motion (the itch's scratch
    rule) can otherwise be solved by the exploration noise alone, leaving a mean action that does
    not move; with the noise capped, the mean must."""
    max_log_std_start: float = 0.0
    """The ceiling at the first iteration (`max_log_std` only); a warm start's log std above it is
    set to it there."""
    max_log_std_frac: float = 1.0
    """Fraction of the iterations over which the ceiling reaches `max_log_std` (`max_log_std` only)."""
    target_kl: float | None = None
    """Stop an iteration's epochs when a minibatch's approximate KL exceeds 1.5 * target_kl."""
    reward_mode: Literal["shared", "per_agent"] = "shared"
    """Two-agent envs: every agent on the env reward, or each on info['agent_rewards'][name]."""
    checkpoint_every: int = 20
    """Write a resumable checkpoint every this many iterations (0: never)."""
    threads: int = 1
    """Torch CPU threads for acting during rollouts (small batches run fastest on one)."""
    update_threads: int | None = None
    """Torch CPU threads for the minibatch updates (None: `threads`). A minibatch of a few hundred
    rows gains from a second core while the env's physics threads are idle."""
    fast_update: bool = True
    """Take the closed-form minibatch step (`hrirobust.rl.ppo_fast`) where it applies; false
    forces the autograd step. Both compute the same update."""

    def __post_init__(self):
        for k in ("total_steps", "num_envs", "n_steps", "epochs", "minibatch_size", "threads"):
            if getattr(self, k) < 1:
                raise UsageError(f"config key '{k}' = {getattr(self, k)} must be at least 1")
        if self.update_threads is not None and self.update_threads < 1:
            raise UsageError(f"config key 'update_threads' = {self.update_threads} must be at least 1")
        if not 0 < self.gamma <= 1 or not 0 <= self.gae_lambda <= 1:
            raise UsageError("config keys 'gamma' must be in (0, 1] and 'gae_lambda' in [0, 1]")
        if self.lr <= 0:
            raise UsageError(f"config key 'lr' = {self.lr} must be positive")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise UsageError(f"config key 'hidden' = {list(self.hidden)}: give one or more layer widths >= 1")
        for k in ("checkpoint_every", "clip_coef", "vf_coef", "ent_coef", "max_grad_norm"):
            if getattr(self, k) < 0:
                raise UsageError(f"config key '{k}' = {getattr(self, k)} must be at least 0")
        if self.max_log_std is not None and not (math.isfinite(self.max_log_std)
                                                 and math.isfinite(self.max_log_std_start)):
            raise UsageError("config keys 'max_log_std' and 'max_log_std_start' must be finite numbers")
        if not 0 < self.max_log_std_frac <= 1:
            raise UsageError(f"config key 'max_log_std_frac' = {self.max_log_std_frac} must be in (0, 1]")

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.n_steps


@dataclasses.dataclass
class PPOResult:
    policies: dict[str, Policy]
    history: list[dict[str, float]]
    """One row per iteration (train/... keys)."""
    global_step: int
    wall_s: float
    resumed_from: int
    """Iteration the run resumed from (0 for a fresh run)."""


def train_ppo(env, cfg: PPOConfig, seed: int = 0, *, reward_fn: RewardFn | Mapping[str, RewardFn] | None = None,
              aux_loss: AuxLoss | Mapping[str, AuxLoss] | None = None, policies: Mapping[str, Policy] | None = None,
              frozen: tuple[str, ...] = (), checkpoint: str | Path | None = None,
              callback: Callable[[int, dict], None] | None = None,
              log_std_schedule: LogStdSchedule | None = None, checkpoint_config: Any = None) -> PPOResult:
    """Train one policy per agent of `env` with PPO.

    Args:
        env: a same-step-autoreset vector env (`hrirobust.rl.vec.make_vec_env`, or one following
            its contract) with `cfg.num_envs` envs.
        cfg: hyperparameters.
        seed: seeds initialisation, sampling and env resets.
        reward_fn: replaces the env reward (see module docstring).
        aux_loss: added to every minibatch loss (see module docstring).
        policies: start from these (e.g. fine-tuning); default: fresh ones.
        frozen: agents that act but are not trained.
        checkpoint: directory for resumable checkpoints; an existing one written with the same
            config is resumed from.
        callback: called after every iteration with (iteration, stats row); may raise to stop.
        log_std_schedule: sets the trained policies' action log std before every iteration and
            once after the last (see `LogStdSchedule`); `cfg.max_log_std`'s ceiling is applied
            after it.
        checkpoint_config: the config recorded in the checkpoint and compared on resume
            (default `cfg`): a caller's whole config (env, reward, ...) when a checkpoint of
            another of its runs must not be resumed.
    """
    t_start = time.perf_counter()
    if env.num_envs != cfg.num_envs:
        raise ValueError(f"env has {env.num_envs} envs but cfg.num_envs is {cfg.num_envs}")
    names = list(agent_spaces(env))
    pols = dict(policies) if policies is not None else make_policies(env, cfg, seed)
    trained = [n for n in names if n not in frozen]
    scripted = [n for n in trained if is_scripted(pols[n])]
    if scripted:
        raise UsageError(f"{', '.join(scripted)}: a scripted controller has no weights to train; "
                         "start from a trained policy or a fresh one")
    aux = _per_agent(aux_loss, names, "aux_loss")
    fast = {n: ppo_fast.applies(pols[n], cfg, aux[n]) for n in trained}
    opts = {n: make_optimizer(pols[n], cfg) for n in trained}
    collector = Collector(env, {n: pols[n] for n in names}, cfg, _per_agent(reward_fn, names, "reward_fn"),
                          learn_obs_stats=trained, keep_raw_obs=[n for n in names if aux[n] is not None])
    gen = torch.Generator().manual_seed(int(seed))
    n_iter = math.ceil(cfg.total_steps / cfg.batch_size)
    start_it, history = 0, []
    key_cfg = checkpoint_config if checkpoint_config is not None else cfg
    if checkpoint is not None and is_artifact(checkpoint):
        start_it, history = load_checkpoint(checkpoint, key_cfg, pols, opts, collector.scalers, gen)
    schedules = [s for s in (log_std_schedule, ceiling_schedule(cfg)) if s is not None]

    def hold_log_std(it: int) -> None:
        for s in schedules:
            s({n: pols[n] for n in trained}, it, n_iter)

    task = progress.task("ppo", total=cfg.total_steps)
    task.advance(start_it * cfg.batch_size)
    with torch_threads(cfg.threads):
        collector.reset(seed=int(seed) + 100_003 * start_it)
        for it in range(start_it, n_iter):
            t_iter = time.perf_counter()
            lr = cfg.lr * (1.0 - it / n_iter) if cfg.anneal_lr else cfg.lr
            for o in opts.values():
                for g in o.param_groups:
                    g["lr"] = lr
            hold_log_std(it)
            rollout = collector.collect(gen)
            t_rollout = time.perf_counter() - t_iter
            row: dict[str, float] = {"iteration": it + 1, "global_step": (it + 1) * cfg.batch_size, "train/lr": lr}
            if cfg.max_log_std is not None:
                row["train/max_log_std"] = log_std_ceiling(cfg, it, n_iter)
            with torch_threads(cfg.update_threads or cfg.threads):
                for n in trained:
                    p, buf = pols[n], rollout[n]
                    with torch.no_grad():
                        last_value = p.value(p.norm_obs(collector.obs[n]))
                    adv, ret = compute_gae(buf["rewards"], buf["values"], collector.dones, last_value, cfg)
                    batch = {k: v.flatten(0, 1) for k, v in buf.items() if k != "rewards"}
                    batch.update(adv=adv.flatten(), returns=ret.flatten())
                    stats = ppo_update(p, opts[n], batch, cfg, gen, aux[n], fast=fast[n])
                    row.update({(f"train/{n}/" if collector.multi else "train/") + k: v for k, v in stats.items()})
            row.update(collector.episode_stats())
            row["time/iter_s"], row["time/rollout_s"] = time.perf_counter() - t_iter, t_rollout
            history.append(row)
            task.advance(cfg.batch_size, ret=row.get("rollout/ep_return", float("nan")))
            due = checkpoint is not None and cfg.checkpoint_every and (it + 1) % cfg.checkpoint_every == 0
            if due and it + 1 < n_iter:  # after the last iteration the caller writes the result instead
                save_checkpoint(checkpoint, key_cfg, it + 1, history, pols, opts, collector.scalers, gen)
            if callback is not None:
                callback(it + 1, row)
    task.close()
    hold_log_std(n_iter)
    for p in pols.values():
        p.eval()
    return PPOResult(pols, history, n_iter * cfg.batch_size, time.perf_counter() - t_start, start_it)


def make_optimizer(policy: Policy, cfg: PPOConfig) -> torch.optim.Adam:
    """Adam (eps 1e-5), fused where torch has a fused CPU kernel (from torch 2.4): one kernel per
    step for all parameters, where the per-tensor ops would dominate at MLP sizes."""
    try:
        return torch.optim.Adam(policy.parameters(), lr=cfg.lr, eps=1e-5, fused=True)
    except RuntimeError:  # torch < 2.4: fused Adam is CUDA-only
        return torch.optim.Adam(policy.parameters(), lr=cfg.lr, eps=1e-5)


LogStdSchedule = Callable[[Mapping[str, Policy], int, int], None]
"""A log-std schedule: called as `schedule(policies, it, n_iter)` before iteration `it` (0-based)
of `n_iter`, and with `it = n_iter` after the last, it sets the trained policies' action log std
in place (a floor, a ceiling, an annealing). A function of the iteration only, so a resumed run
follows it."""


def ceiling_schedule(cfg: PPOConfig) -> LogStdSchedule | None:
    """The `max_log_std` ceiling of `cfg` as a schedule (None when it has none)."""
    if cfg.max_log_std is None:
        return None
    return lambda policies, it, n_iter: cap_log_std(policies.values(), log_std_ceiling(cfg, it, n_iter))


def log_std_ceiling(cfg: PPOConfig, it: int, n_iter: int) -> float:
    """The `max_log_std` ceiling before iteration `it` (0-based) of `n_iter`; `it = n_iter` gives
    the final one. A function of the config and the iteration only, so a resumed run follows it."""
    t = min(1.0, it / max(1e-9, cfg.max_log_std_frac * n_iter))
    return cfg.max_log_std_start + (cfg.max_log_std - cfg.max_log_std_start) * t


def cap_log_std(policies, ceiling: float) -> None:
    """Set every Gaussian action log std above `ceiling` to it, in place (policies without one are
    left alone)."""
    with torch.no_grad():
        for p in policies:
            if isinstance(getattr(p, "log_std", None), torch.Tensor):
                p.log_std.clamp_(max=ceiling)


def _per_agent(x, names, what):
    if x is None or not isinstance(x, Mapping):
        return {n: x for n in names}
    unknown = set(x) - set(names)
    if unknown:
        raise ValueError(f"{what} names unknown agents {sorted(unknown)}; agents are {names}")
    return {n: x.get(n) for n in names}


# ---------------------------------------------------------------- advantages


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_value: torch.Tensor,
                cfg: PPOConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE(lambda) advantages and returns of a (T, N) rollout; `dones[t]` marks episodes that ended
    at step t (the env reset itself, so step t + 1 starts a new episode), `last_value` (N,) is the
    value of the observation after the last step."""
    adv = torch.zeros_like(rewards)
    gae = torch.zeros_like(last_value)
    for t in reversed(range(rewards.shape[0])):
        next_value = last_value if t == rewards.shape[0] - 1 else values[t + 1]
        nonterminal = 1.0 - dones[t]
        delta = rewards[t] + cfg.gamma * next_value * nonterminal - values[t]
        gae = delta + cfg.gamma * cfg.gae_lambda * nonterminal * gae
        adv[t] = gae
    return adv, adv + values


# ---------------------------------------------------------------- update


def ppo_update(policy: Policy, opt: torch.optim.Optimizer, batch: dict, cfg: PPOConfig, gen: torch.Generator,
               aux_loss: AuxLoss | None = None, fast: bool = False) -> dict[str, float]:
    """`cfg.epochs` passes of clipped-objective minibatch updates over one flat batch (keys obs,
    actions, logp, values, adv, returns[, raw_obs]); returns the mean stats. `fast` takes
    `ppo_fast`'s closed-form step (of L_PPO + `aux_loss`), for a policy where `ppo_fast.applies`."""
    step = (ppo_fast.minibatch_stepper(policy, opt, cfg, aux_loss) if fast
            else functools.partial(minibatch_step, policy, opt, cfg=cfg, aux_loss=aux_loss))
    rows = []
    policy.train()
    for mb in minibatches(batch, cfg, gen):
        rows.append(step(mb))
        if cfg.target_kl is not None and float(rows[-1][3].mean()) > 1.5 * cfg.target_kl:
            break  # SB3's early stop: the policy has moved too far from the one that collected the batch
    policy.eval()
    # rows are minibatch means (k,) or, from the fast step, per-sample values (k, size); minibatches
    # are equally large, so both average to the batch means
    means = torch.stack(rows).reshape(len(rows), rows[0].shape[0], -1).mean((0, 2))
    keys = ["pg_loss", "v_loss", "entropy", "approx_kl", "clipfrac"] + (["aux_loss"] if aux_loss is not None else [])
    out = {k: float(v) for k, v in zip(keys, means)}
    y, yhat = batch["returns"], batch["values"]
    out["explained_variance"] = float(1 - (y - yhat).var() / (y.var() + 1e-8))
    return out


def minibatches(batch: dict, cfg: PPOConfig, gen: torch.Generator) -> Iterator[dict]:
    """`cfg.epochs` shuffled passes of equal minibatches (a remainder is left out), advantages
    normalised per minibatch when `cfg.norm_adv`."""
    n = batch["adv"].shape[0]
    size = min(cfg.minibatch_size, n)
    n_mb = n // size
    for _epoch in range(cfg.epochs):
        perm = torch.randperm(n, generator=gen)[:n_mb * size]
        shuffled = {k: v[perm] for k, v in batch.items()}  # one gather per epoch; the minibatches are views
        if cfg.norm_adv and size > 1:  # every minibatch of the epoch at once
            a = shuffled["adv"].view(n_mb, size)
            shuffled["adv"] = ((a - a.mean(1, keepdim=True)) / (a.std(1, keepdim=True) + 1e-8)).view(-1)
        for j in range(n_mb):
            yield {k: v[j * size:(j + 1) * size] for k, v in shuffled.items()}


def ppo_loss(policy: Policy, mb: dict, cfg: PPOConfig, aux_loss: AuxLoss | None = None):
    """(loss, stats) of one minibatch: stats (pg_loss, v_loss, entropy, approx_kl, clipfrac[, aux_loss])."""
    newlogp, entropy, newvalue = policy.evaluate(mb["obs"], mb["actions"])
    logratio = newlogp - mb["logp"]
    ratio = logratio.exp()
    with torch.no_grad():
        approx_kl = ((ratio - 1) - logratio).mean()  # the low-variance estimator of KL(old || new)
        clipfrac = ((ratio - 1.0).abs() > cfg.clip_coef).float().mean()
    adv = mb["adv"]
    pg_loss = torch.max(-adv * ratio, -adv * torch.clamp(ratio, 1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()
    if cfg.clip_vloss:
        v_clipped = mb["values"] + torch.clamp(newvalue - mb["values"], -cfg.clip_coef, cfg.clip_coef)
        v_loss = torch.max((newvalue - mb["returns"]) ** 2, (v_clipped - mb["returns"]) ** 2).mean()
    else:
        v_loss = ((newvalue - mb["returns"]) ** 2).mean()
    entropy_loss = entropy.mean()
    loss = pg_loss - cfg.ent_coef * entropy_loss + cfg.vf_coef * v_loss
    stats = [pg_loss, v_loss, entropy_loss, approx_kl, clipfrac]
    if aux_loss is not None:
        a_loss = aux_loss(policy, mb)
        loss = loss + a_loss
        stats.append(a_loss)
    return loss, torch.stack([s.detach() for s in stats])


def minibatch_step(policy: Policy, opt: torch.optim.Optimizer, mb: dict, cfg: PPOConfig,
                   aux_loss: AuxLoss | None = None) -> torch.Tensor:
    """One gradient step on one minibatch; returns its stats (see `ppo_loss`)."""
    loss, stats = ppo_loss(policy, mb, cfg, aux_loss)
    opt.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(policy.parameters(), cfg.max_grad_norm)
    opt.step()
    return stats
