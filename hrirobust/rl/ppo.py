"""Batched PPO (Schulman et al. 2017; thesis §2, eq. 2.5) for one or several agents.

One function, `train_ppo`, reads top to bottom: collect `n_steps` from a same-step-autoreset
vector env, compute GAE advantages, then `epochs` passes of minibatch updates of the clipped
objective. Features: observation normalisation (running mean/var, stored in the policy), reward
scaling by the running std of the discounted return, per-minibatch advantage normalisation,
optional value clipping, gradient-norm clipping, linear learning-rate decay, optional KL early
stop, bootstrapping of time-limit truncations, Gaussian (Box) and categorical (Discrete) actions,
and checkpoints that let a killed run resume.

Hooks for later chapters:

* `reward_fn(obs, action, next_obs, features) -> (N,)`: replaces the env's reward, computed on the
  whole batch of envs at once (learned reward models, any callable). A dict {agent: fn} gives
  per-agent functions.
* `aux_loss(policy, minibatch) -> scalar tensor`: added to the PPO loss of every minibatch
  (behaviour cloning towards an expert, `hrirobust.rl.bc.bc_aux_loss`, as PALM uses). A dict
  {agent: fn} gives per-agent losses.
* Several agents: an env whose observation and action spaces are `Dict`s keyed by agent name
  ("robot", "human") trains one policy per agent, each with its own optimiser, on the env's shared
  reward (`reward_mode="shared"`) or on `info["agent_rewards"][name]` (`"per_agent"`).
  `frozen` agents act but are not updated (a fixed human partner).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from hrirobust.core import progress
from hrirobust.core.artifacts import is_artifact, load_artifact, write_artifact
from hrirobust.core.errors import UsageError
from hrirobust.rl.policies import _LOG_2PI, Policy, space_spec
from hrirobust.rl.vec import real_next_obs

RewardFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
AuxLoss = Callable[[Policy, dict], torch.Tensor]
CHECKPOINT_KIND = "ppo-checkpoint"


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
    target_kl: float | None = None
    """Stop an iteration's epochs when the approximate KL exceeds 1.5 * target_kl."""
    reward_mode: Literal["shared", "per_agent"] = "shared"
    """Two-agent envs: every agent on the env reward, or each on info['agent_rewards'][name]."""
    checkpoint_every: int = 20
    """Write a resumable checkpoint every this many iterations (0: never)."""
    threads: int = 1
    """Torch CPU threads for acting during rollouts (small batches run fastest on one)."""
    update_threads: int | None = None
    """Torch CPU threads for the minibatch updates (None: `threads`). A minibatch of a few hundred
    rows gains from a second core while the env's physics threads are idle."""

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


class _ReturnScaler:
    """Divides rewards by the running std of the discounted return (SB3 VecNormalize style)."""

    def __init__(self, n: int, gamma: float):
        self.gamma, self.ret = gamma, np.zeros(n)
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def __call__(self, r: np.ndarray, done: np.ndarray) -> np.ndarray:
        self.ret = self.ret * self.gamma + r
        m, v, n = self.ret.mean(), self.ret.var(), len(r)
        tot = self.count + n
        d = m - self.mean
        self.var = (self.var * self.count + v * n + d * d * self.count * n / tot) / tot
        self.mean += d * n / tot
        self.count = tot
        self.ret[done] = 0.0
        return np.clip(r / math.sqrt(self.var + 1e-8), -10.0, 10.0)

    def state(self) -> dict:
        return {"ret": self.ret.tolist(), "mean": self.mean, "var": self.var, "count": self.count}

    def load(self, s: Mapping) -> None:
        self.ret = np.array(s["ret"], dtype=np.float64)
        self.mean, self.var, self.count = s["mean"], s["var"], s["count"]


class _ObsNorm:
    """Running observation mean/var in numpy (cheap per step); copied into the policy's buffers."""

    def __init__(self, p: Policy):
        self.mean = p.obs_mean.numpy().copy()
        self.var = p.obs_var.numpy().copy()
        self.count = float(p.obs_count)
        self.clip = p.obs_clip

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64)
        n = x.shape[0]
        mean, var = x.mean(0), x.var(0)
        tot = self.count + n
        d = mean - self.mean
        self.var = (self.var * self.count + var * n + d * d * self.count * n / tot) / tot
        self.mean = self.mean + d * n / tot
        self.count = tot

    def __call__(self, x: np.ndarray) -> torch.Tensor:
        z = np.clip((np.asarray(x, dtype=np.float64) - self.mean) / np.sqrt(self.var + 1e-8), -self.clip, self.clip)
        return torch.from_numpy(z.astype(np.float32))

    def store(self, p: Policy) -> None:
        p.obs_mean.copy_(torch.from_numpy(self.mean))
        p.obs_var.copy_(torch.from_numpy(self.var))
        p.obs_count.fill_(self.count)


def agent_spaces(env) -> dict[str, tuple[Any, Any]]:
    """{agent: (observation space, action space)}; a single-agent env has the one agent "agent"."""
    import gymnasium as gym

    obs_sp, act_sp = env.single_observation_space, env.single_action_space
    if isinstance(obs_sp, gym.spaces.Dict):
        return {k: (obs_sp[k], act_sp[k]) for k in obs_sp.spaces}
    return {"agent": (obs_sp, act_sp)}


def make_policies(env, cfg: PPOConfig, seed: int) -> dict[str, Policy]:
    from hrirobust.core.rng import torch_seed

    out = {}
    for i, (name, (osp, asp)) in enumerate(agent_spaces(env).items()):
        with torch_seed(seed + 7919 * i):
            p = Policy(space_spec(osp), space_spec(asp), cfg.hidden, cfg.activation, cfg.log_std_init)
        p.normalize_obs = cfg.norm_obs
        out[name] = p
    return out


def _per_agent(x, names, what):
    if x is None or not isinstance(x, Mapping):
        return {n: x for n in names}
    unknown = set(x) - set(names)
    if unknown:
        raise ValueError(f"{what} names unknown agents {sorted(unknown)}; agents are {names}")
    return {n: x.get(n) for n in names}


def train_ppo(env, cfg: PPOConfig, seed: int = 0, *, reward_fn: RewardFn | Mapping[str, RewardFn] | None = None,
              aux_loss: AuxLoss | Mapping[str, AuxLoss] | None = None, policies: Mapping[str, Policy] | None = None,
              frozen: tuple[str, ...] = (), checkpoint: str | Path | None = None,
              callback: Callable[[int, dict], None] | None = None) -> PPOResult:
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
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        return _train(env, cfg, seed, reward_fn, aux_loss, policies, frozen, checkpoint, callback)
    finally:
        torch.set_num_threads(threads)  # the thread count is process-wide: put it back


def _train(env, cfg, seed, reward_fn, aux_loss, policies, frozen, checkpoint, callback) -> PPOResult:
    t_start = time.perf_counter()
    n_env, T = env.num_envs, cfg.n_steps
    if n_env != cfg.num_envs:
        raise ValueError(f"env has {n_env} envs but cfg.num_envs is {cfg.num_envs}")
    spaces = agent_spaces(env)
    names = list(spaces)
    multi = names != ["agent"]
    pols = dict(policies) if policies is not None else make_policies(env, cfg, seed)
    trained = [n for n in names if n not in frozen]
    reward_fns = _per_agent(reward_fn, names, "reward_fn")
    aux = _per_agent(aux_loss, names, "aux_loss")
    # fused Adam: one kernel per step for all parameters (the per-tensor ops dominate at MLP sizes)
    opts = {n: torch.optim.Adam(pols[n].parameters(), lr=cfg.lr, eps=1e-5, fused=True) for n in trained}
    scalers = {n: _ReturnScaler(n_env, cfg.gamma) for n in names}
    gen = torch.Generator().manual_seed(int(seed))
    n_iter = math.ceil(cfg.total_steps / cfg.batch_size)
    start_it, history = 0, []
    if checkpoint is not None and is_artifact(checkpoint):
        start_it, history = _load_checkpoint(checkpoint, cfg, pols, opts, scalers, gen)
    global_step = start_it * cfg.batch_size
    norms = {n: _ObsNorm(pols[n]) if pols[n].normalize_obs else
             (lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32)) for n in names}

    recent = {k: deque(maxlen=100) for k in ("return", "learned", "length", "success")}
    ep_ret, ep_learned, ep_len = np.zeros(n_env), np.zeros(n_env), np.zeros(n_env, dtype=np.int64)

    def split(x):
        return {n: x[n] for n in names} if multi else {"agent": x}

    obs_raw, _ = env.reset(seed=int(seed) + 100_003 * start_it)
    obs = split(obs_raw)
    buf = {n: {"obs": torch.zeros((T, n_env, pols[n].obs_dim)),
               "raw": torch.zeros((T, n_env, pols[n].obs_dim)),
               "act": torch.zeros((T, n_env) + (() if pols[n].discrete else (pols[n].act_dim,))),
               "logp": torch.zeros((T, n_env)), "val": torch.zeros((T, n_env)),
               "rew": torch.zeros((T, n_env))} for n in names}
    dones = torch.zeros((T, n_env))
    task = progress.task("ppo", total=cfg.total_steps)
    task.advance(global_step)
    for it in range(start_it, n_iter):
        t_iter = time.perf_counter()
        lr = cfg.lr * (1.0 - it / n_iter) if cfg.anneal_lr else cfg.lr
        for o in opts.values():
            for g in o.param_groups:
                g["lr"] = lr
        # ---- collect n_steps from every env ----
        for t in range(T):
            env_act = {}
            with torch.no_grad():
                for n in names:
                    p = pols[n]
                    if p.normalize_obs and n not in frozen:
                        norms[n].update(obs[n])
                    x = norms[n](obs[n])
                    a, logp, v = p.sample(x, gen)
                    b = buf[n]
                    b["obs"][t], b["act"][t], b["logp"][t], b["val"][t] = x, a, logp, v
                    if aux[n] is not None:
                        b["raw"][t] = torch.as_tensor(obs[n], dtype=torch.float32)
                    env_act[n] = p.to_env(a)
            nxt_raw, rew, term, trunc, info = env.step(env_act if multi else env_act["agent"])
            done = np.logical_or(term, trunc)
            nxt = split(nxt_raw)
            real = split(real_next_obs(nxt_raw, done, info)) if not multi else {
                n: real_next_obs(nxt[n], done, {"final_obs": info["final_obs"][n]}) if done.any() else nxt[n]
                for n in names}
            feats = info.get("features", np.zeros((n_env, 0), np.float32))
            true_rew = np.asarray(rew, dtype=np.float64)
            for n in names:
                if reward_fns[n] is not None:
                    r = np.asarray(reward_fns[n](obs[n], env_act[n], real[n], feats), dtype=np.float64).reshape(-1)
                    if r.shape != (n_env,):
                        raise ValueError(f"reward_fn returned shape {r.shape}, expected ({n_env},)")
                elif cfg.reward_mode == "per_agent" and multi:
                    r = np.asarray(info["agent_rewards"][n], dtype=np.float64)
                else:
                    r = true_rew
                if n == names[0]:
                    ep_learned += r
                if cfg.norm_reward:
                    r = scalers[n](r, done)
                # a time limit is not a terminal state: bootstrap with the value of the final obs
                cut = np.asarray(trunc) & ~np.asarray(term)
                if cut.any():
                    with torch.no_grad():
                        fv = pols[n].value(norms[n](real[n][cut])).numpy()
                    r = r.copy()
                    r[cut] += cfg.gamma * fv
                buf[n]["rew"][t] = torch.as_tensor(r, dtype=torch.float32)
            dones[t] = torch.as_tensor(done, dtype=torch.float32)
            ep_ret += true_rew
            ep_len += 1
            for i in np.flatnonzero(done):
                recent["return"].append(ep_ret[i])
                recent["learned"].append(ep_learned[i])
                recent["length"].append(ep_len[i])
                if "success" in info:
                    recent["success"].append(float(info["success"][i]))
            ep_ret[done], ep_learned[done], ep_len[done] = 0.0, 0.0, 0
            obs = nxt
        global_step += cfg.batch_size
        t_rollout = time.perf_counter() - t_iter
        for n in names:
            if pols[n].normalize_obs and n not in frozen:
                norms[n].store(pols[n])
        row: dict[str, float] = {"iteration": it + 1, "global_step": global_step, "train/lr": lr}
        # ---- GAE and updates, per trained agent ----
        if cfg.update_threads is not None:
            torch.set_num_threads(cfg.update_threads)
        for n in trained:
            p, b = pols[n], buf[n]
            with torch.no_grad():
                last_v = p.value(norms[n](obs[n]))
            adv = torch.zeros((T, n_env))
            gae = torch.zeros(n_env)
            for t in reversed(range(T)):
                nv = last_v if t == T - 1 else b["val"][t + 1]
                nonterm = 1.0 - dones[t]
                delta = b["rew"][t] + cfg.gamma * nv * nonterm - b["val"][t]
                gae = delta + cfg.gamma * cfg.gae_lambda * nonterm * gae
                adv[t] = gae
            ret = adv + b["val"]
            flat = {"obs": b["obs"].reshape(T * n_env, -1),
                    "actions": b["act"].reshape((T * n_env,) + b["act"].shape[2:]),
                    "logp": b["logp"].reshape(-1), "values": b["val"].reshape(-1),
                    "adv": adv.reshape(-1), "returns": ret.reshape(-1)}
            if aux[n] is not None:
                flat["raw_obs"] = b["raw"].reshape(T * n_env, -1)
            stats = _update(p, opts[n], flat, cfg, gen, aux[n])
            prefix = f"train/{n}/" if multi else "train/"
            row.update({prefix + k: v for k, v in stats.items()})
        if cfg.update_threads is not None:
            torch.set_num_threads(cfg.threads)
        if recent["return"]:
            row["rollout/ep_return"] = float(np.mean(recent["return"]))
            row["rollout/ep_length"] = float(np.mean(recent["length"]))
            if any(f is not None for f in reward_fns.values()):
                row["rollout/ep_learned_return"] = float(np.mean(recent["learned"]))
            if recent["success"]:
                row["rollout/success"] = float(np.mean(recent["success"]))
        row["time/iter_s"] = time.perf_counter() - t_iter
        row["time/rollout_s"] = t_rollout
        history.append(row)
        task.advance(cfg.batch_size, ret=row.get("rollout/ep_return", float("nan")))
        if checkpoint is not None and cfg.checkpoint_every and (it + 1) % cfg.checkpoint_every == 0 and it + 1 < n_iter:
            _save_checkpoint(checkpoint, cfg, it + 1, history, pols, opts, scalers, gen)
        if callback is not None:
            callback(it + 1, row)
    task.close()
    for p in pols.values():
        p.eval()
    return PPOResult(pols, history, global_step, time.perf_counter() - t_start, start_it)


def _update(p: Policy, opt, flat: dict, cfg: PPOConfig, gen: torch.Generator, aux: AuxLoss | None) -> dict:
    """`cfg.epochs` passes of clipped-objective minibatch updates over one batch.

    Without an auxiliary loss, value clipping or a leaky activation the gradients are computed in
    closed form (`_manual_grads`: a forward and a backward pass of a few batched matmuls, no
    autograd graph); otherwise by autograd. Both give the same gradients (tests check this).
    """
    manual = aux is None and not cfg.clip_vloss and p.activation in ("tanh", "relu")
    p.train()
    n = flat["adv"].shape[0]
    mb = min(cfg.minibatch_size, n)
    keys = ["pg_loss", "v_loss", "entropy", "approx_kl", "clipfrac"] + (["aux_loss"] if aux is not None else [])
    rows: list[torch.Tensor] = []  # per minibatch: its stats (autograd) or per-sample stats (manual)
    params = list(p.parameters())
    n_mb = (n - mb) // mb + 1
    used = n_mb * mb
    step = _adam_stepper(opt, params)
    for _epoch in range(cfg.epochs):
        perm = torch.randperm(n, generator=gen)[:used]
        shuffled = {k: v[perm] for k, v in flat.items()}  # one gather per epoch; minibatches are views
        adv_all = shuffled["adv"]
        if cfg.norm_adv and mb > 1:  # per-minibatch normalisation, all minibatches of the epoch at once
            a2 = adv_all.view(n_mb, mb)
            adv_all = ((a2 - a2.mean(1, keepdim=True)) / (a2.std(1, keepdim=True) + 1e-8)).view(-1)
        kl_stop = False
        for j in range(n_mb):
            s = j * mb
            batch = {k: v[s:s + mb] for k, v in shuffled.items()}
            adv = adv_all[s:s + mb]
            if manual:
                with torch.no_grad():
                    terms = _manual_grads(p, batch, adv, cfg)
            else:
                terms = _autograd_grads(p, opt, batch, adv, cfg, aux)
            grads = [q.grad for q in params if q.grad is not None]
            norm = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
            torch._foreach_mul_(grads, torch.clamp(cfg.max_grad_norm / (norm + 1e-6), max=1.0))
            step()
            rows.append(terms)
            if cfg.target_kl is not None:
                kl = float(terms[3].mean())  # mean of the per-sample KL terms = the minibatch's approx KL
                if kl > 1.5 * cfg.target_kl:
                    kl_stop = True
                    break
        if kl_stop:
            break
    p.eval()
    # minibatches are equally large, so the mean over per-sample rows = the mean of minibatch means
    means = torch.cat(rows, dim=-1).mean(-1) if manual else torch.stack(rows).mean(0)
    out = {k: float(v) for k, v in zip(keys, means)}
    y, yhat = flat["returns"], flat["values"]
    out["explained_variance"] = float(1 - (y - yhat).var() / (y.var() + 1e-8))
    return out


def _adam_stepper(opt, params: list) -> Callable[[], None]:
    """`opt.step` for a fused single-group torch Adam, minus its per-call Python bookkeeping
    (grouping tensors by device and dtype, state checks): the same two kernels Adam's fused path
    runs (step count + 1, `torch._fused_adam_`) on the optimiser's own state, so state_dict and
    checkpoints are unchanged. Falls back to `opt.step` until the state exists (first step) or
    when the optimiser is not a plain fused Adam."""
    g = opt.param_groups[0] if len(opt.param_groups) == 1 else None
    fast = (isinstance(opt, torch.optim.Adam) and g is not None and g.get("fused") and not g["amsgrad"]
            and not g["maximize"] and g["weight_decay"] == 0 and hasattr(torch, "_fused_adam_")
            and all(q in opt.state and "exp_avg" in opt.state[q] for q in params))
    if not fast:
        return opt.step
    st = [opt.state[q] for q in params]
    exp_avgs, exp_avg_sqs, steps = [x["exp_avg"] for x in st], [x["exp_avg_sq"] for x in st], [x["step"] for x in st]
    beta1, beta2 = g["betas"]

    def step() -> None:
        grads = [q.grad for q in params]
        with torch.no_grad():
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, lr=g["lr"],
                               beta1=beta1, beta2=beta2, weight_decay=0.0, eps=g["eps"], maximize=False,
                               grad_scale=None, found_inf=None)

    return step


def _autograd_grads(p: Policy, opt, batch: dict, adv: torch.Tensor, cfg: PPOConfig, aux) -> torch.Tensor:
    """Loss of one minibatch, backpropagated by autograd into the parameters' .grad; returns the
    stats (pg_loss, v_loss, entropy, approx_kl, clipfrac[, aux_loss])."""
    logp, ent, v = p.evaluate(batch["obs"], batch["actions"])
    log_ratio = logp - batch["logp"]
    ratio = log_ratio.exp()
    pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()
    if cfg.clip_vloss:
        v_clip = batch["values"] + (v - batch["values"]).clamp(-cfg.clip_coef, cfg.clip_coef)
        v_loss = torch.max((v - batch["returns"]).square(), (v_clip - batch["returns"]).square()).mean()
    else:
        v_loss = (v - batch["returns"]).square().mean()
    ent_mean = ent.mean()
    loss = pg_loss + cfg.vf_coef * v_loss - cfg.ent_coef * ent_mean
    terms = [pg_loss, v_loss, ent_mean]
    if aux is not None:
        a_loss = aux(p, batch)
        loss = loss + a_loss
    opt.zero_grad(set_to_none=True)
    loss.backward()
    with torch.no_grad():
        terms += [((ratio - 1) - log_ratio).mean(), ((ratio - 1).abs() > cfg.clip_coef).float().mean()]
        if aux is not None:
            terms.append(a_loss)
        return torch.stack([t.detach() for t in terms])


def _manual_grads(p: Policy, batch: dict, adv: torch.Tensor, cfg: PPOConfig) -> torch.Tensor:
    """The gradient of the PPO loss (clipped surrogate + vf_coef * MSE - ent_coef * entropy) of one
    minibatch in closed form, written into the parameters' .grad; returns the same stats as
    `_autograd_grads`. Forward: the stacked actor/critic MLP (`Policy.heads`), keeping activations;
    backward: two batched matmuls per layer."""
    x = batch["obs"]
    B = x.shape[0]
    W, b = p.layers()
    L = len(W)
    tanh = p.activation == "tanh"
    hs = [x.unsqueeze(0).expand(2, *x.shape)]
    for i in range(L):
        z = torch.baddbmm(b[i], hs[-1], W[i])
        hs.append((torch.tanh(z) if tanh else torch.relu(z)) if i < L - 1 else z)
    out, v = hs[-1][0], hs[-1][1, :, 0]
    acts = batch["actions"]
    if p.discrete:
        logp_all = torch.log_softmax(out, -1)
        probs = logp_all.exp()
        idx = acts.long().reshape(-1, 1)
        logp = logp_all.gather(-1, idx).squeeze(-1)
        ent = -(probs * logp_all).sum(-1)
    else:
        inv_std = torch.exp(-p.log_std)
        zq = (acts - out) * inv_std
        logp = (-0.5 * zq.square() - p.log_std - 0.5 * _LOG_2PI).sum(-1)
        ent = (0.5 + 0.5 * _LOG_2PI + p.log_std).sum().expand(B)
    log_ratio = logp - batch["logp"]
    ratio = log_ratio.exp()
    lo, hi = 1 - cfg.clip_coef, 1 + cfg.clip_coef
    surr1, surr2 = -adv * ratio, -adv * ratio.clamp(lo, hi)
    err = v - batch["returns"]
    # d loss / d logp: the unclipped branch's gradient, except where the clipped branch is larger
    # (then the ratio lies outside [lo, hi] and the clamp has zero gradient)
    g_logp = torch.where(surr2 > surr1, 0.0, -adv) * ratio / B
    d_out = torch.zeros_like(hs[-1])
    if p.discrete:
        # d logp / d logits = onehot - p; d H / d logits = -p (log p + H)
        g = -g_logp[:, None] * probs
        g.scatter_add_(1, idx, g_logp[:, None])
        g += (cfg.ent_coef / B) * probs * (logp_all + ent[:, None])
        d_out[0] = g
    else:
        d_out[0] = g_logp[:, None] * zq * inv_std  # d logp / d mean = z / std
        # d logp / d log_std = z^2 - 1; the entropy's is 1
        p.log_std.grad = (g_logp[:, None] * (zq.square() - 1)).sum(0) - cfg.ent_coef
    d_out[1, :, 0] = (2 * cfg.vf_coef / B) * err
    d = d_out
    for i in reversed(range(L)):
        W[i].grad = torch.bmm(hs[i].transpose(1, 2), d)
        b[i].grad = d.sum(1, keepdim=True)
        if i > 0:
            da = torch.bmm(d, W[i].transpose(1, 2))
            # fused activation backward: da * (1 - h^2) for tanh, da * (h > 0) for relu
            d = torch.ops.aten.tanh_backward(da, hs[i]) if tanh else torch.ops.aten.threshold_backward(da, hs[i], 0.0)
    # per-sample stats (pg_loss, v_loss, entropy, approx_kl, clipfrac), averaged by `_update`
    return torch.stack([torch.maximum(surr1, surr2), err.square(), ent, (ratio - 1) - log_ratio,
                        ((ratio - 1).abs() > cfg.clip_coef).float()])


# ---------------------------------------------------------------- checkpoints (no pickle)

_NOT_IN_KEY = ("checkpoint_every", "update_threads")
"""Config keys a resumed run may change: how often it saves, how many threads it updates on."""


def _config_key(cfg: PPOConfig) -> dict:
    d = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in _NOT_IN_KEY}
    return json.loads(json.dumps(d))


def _save_checkpoint(path, cfg, iteration, history, pols, opts, scalers, gen) -> None:
    with write_artifact(path, CHECKPOINT_KIND, 1, config=cfg) as w:
        for n, p in pols.items():
            w.save_tensors(p.state_dict(), f"policy-{n}.safetensors")
        for n, o in opts.items():
            tensors, steps = {}, {}
            for i, st in o.state_dict()["state"].items():
                tensors[f"{i}.exp_avg"] = st["exp_avg"]
                tensors[f"{i}.exp_avg_sq"] = st["exp_avg_sq"]
                steps[str(i)] = float(st["step"])
            if tensors:
                w.save_tensors(tensors, f"optim-{n}.safetensors")
            w.save_json(steps, f"optim-{n}-steps.json")
        w.save_tensors({"torch_rng": gen.get_state()}, "rng.safetensors")
        w.save_json({"iteration": iteration, "scalers": {n: s.state() for n, s in scalers.items()},
                     "history": history}, "state.json")
        w.meta["iteration"] = iteration


def _load_checkpoint(path, cfg, pols, opts, scalers, gen) -> tuple[int, list]:
    art = load_artifact(path, CHECKPOINT_KIND, 1, what="checkpoint")
    saved, now = {k: v for k, v in art.config.items() if k not in _NOT_IN_KEY}, _config_key(cfg)
    if saved != now:
        diff = sorted(k for k in set(saved) | set(now) if saved.get(k) != now.get(k))
        raise UsageError(f"checkpoint {path} was written with a different config ({', '.join(diff)} differ); "
                         "remove it to start afresh or rerun with the same config")
    for n, p in pols.items():
        p.load_state_dict(art.load_tensors(f"policy-{n}.safetensors"))
    for n, o in opts.items():
        steps = art.load_json(f"optim-{n}-steps.json")
        if steps:
            t = art.load_tensors(f"optim-{n}.safetensors")
            sd = o.state_dict()
            sd["state"] = {int(i): {"step": torch.tensor(s), "exp_avg": t[f"{i}.exp_avg"],
                                    "exp_avg_sq": t[f"{i}.exp_avg_sq"]} for i, s in steps.items()}
            o.load_state_dict(sd)
    gen.set_state(art.load_tensors("rng.safetensors")["torch_rng"])
    state = art.load_json("state.json")
    for n, s in scalers.items():
        s.load(state["scalers"][n])
    return int(state["iteration"]), list(state["history"])
