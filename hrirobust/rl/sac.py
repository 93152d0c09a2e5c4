"""Soft actor-critic (Haarnoja et al. 2018, as SB3's `sac/sac.py` and CleanRL's
`sac_continuous_action.py`) on a batch of vector envs; thesis ch. 3 optimises Reacher with it.

`train_sac` steps `cfg.num_envs` envs at once (one batched actor forward per vector step; uniform
random actions for the first `learning_starts` env steps), stores each vector step's transitions in
a `ReplayBuffer`, and every `train_freq` vector steps takes `gradient_steps` updates (`sac_update`)
of a minibatch of `batch_size`: the update-to-data ratio is gradient_steps / (train_freq *
num_envs); SB3's default, one env and one update per step, is 1. An update, in SB3's order:

1. temperature: `log_alpha` descends -log_alpha * (log pi(a|s) + target_entropy) (target entropy
   -act_dim by default), so alpha grows while the policy's entropy is below the target; steps 2
   and 3 use alpha as it was before this step;
2. critics: both Q networks regress on r + gamma * (1 - terminated) * (min of the target critics'
   Q(s', a') - alpha * log pi(a'|s')), a' ~ pi(s') (time-limit truncations bootstrap);
3. actor: descends alpha * log pi(a|s) - min Q(s, a), a reparameterised ~ pi(s), through the
   updated critics (their weights detached: the actor's backward computes no critic gradients);
4. targets: every `target_update_interval` updates, target <- tau * online + (1 - tau) * target.

Iterations of `iteration_steps` env steps (RLlib's `timesteps_per_iteration`) are the unit of the
history rows, checkpoints and `reward-iterate --policy-iterations`. With `checkpoint_every`, the
envs are reset (seeded from the iteration) at the start of every iteration a checkpoint falls on,
whether or not this run writes one, so a run resumed after a kill repeats the uninterrupted run
exactly; the episodes in flight there end as at a time limit.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hrirobust.core import progress
from hrirobust.core.artifacts import is_artifact
from hrirobust.core.device import torch_threads
from hrirobust.core.errors import UsageError
from hrirobust.core.rewards import RewardFn
from hrirobust.rl.replay import ReplayBuffer
from hrirobust.rl.running_stats import EpisodeStats
from hrirobust.rl.sac_policy import SACPolicy, make_sac_policy
from hrirobust.rl.vec import agent_spaces, real_next_obs


@dataclasses.dataclass(frozen=True)
class SACConfig:
    total_steps: int = 1_000_000
    """Environment steps to train for (summed over envs)."""
    num_envs: int = 1
    """Parallel envs in the vector env (SB3's default: 1)."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity in transitions."""
    learning_starts: int = 100
    """Env steps of uniform random actions before the first update (a warm-started policy acts
    itself instead)."""
    batch_size: int = 256
    """Transitions per gradient step."""
    train_freq: int = 1
    """Vector steps between updates."""
    gradient_steps: int = 1
    """Gradient steps per update; the update-to-data ratio is gradient_steps / (train_freq * num_envs)."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak coefficient of the target critics."""
    target_update_interval: int = 1
    """Gradient steps between target updates."""
    lr: float = 3e-4
    """Adam learning rate of the actor, the critics and the temperature."""
    alpha_init: float = 1.0
    """Initial entropy temperature (the fixed one without `autotune`)."""
    autotune: bool = True
    """Learn the temperature towards `target_entropy`."""
    target_entropy: float | None = None
    """Entropy target of the temperature (None: -act_dim)."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of the actor and of each critic."""
    activation: str = "relu"
    """tanh, relu or leaky_relu."""
    norm_obs: bool = False
    """Normalise observations with running statistics (saved in the policy)."""
    iteration_steps: int = 1000
    """Env steps per iteration (rounded up to whole vector steps): one history row each, the unit
    of `checkpoint_every` and of reward-iterate's --policy-iterations."""
    checkpoint_every: int = 50
    """Write a resumable checkpoint every this many iterations (0: never); see the module docstring."""
    threads: int = 1
    """Torch CPU threads (small batches run fastest on one)."""

    def __post_init__(self):
        for k in ("total_steps", "num_envs", "buffer_size", "batch_size", "train_freq", "gradient_steps",
                  "target_update_interval", "iteration_steps", "threads"):
            if getattr(self, k) < 1:
                raise UsageError(f"config key '{k}' = {getattr(self, k)} must be at least 1")
        for k in ("learning_starts", "checkpoint_every"):
            if getattr(self, k) < 0:
                raise UsageError(f"config key '{k}' = {getattr(self, k)} must be at least 0")
        if not 0 < self.gamma <= 1:
            raise UsageError(f"config key 'gamma' = {self.gamma} must be in (0, 1]")
        if not 0 < self.tau <= 1:
            raise UsageError(f"config key 'tau' = {self.tau} must be in (0, 1]")
        if not (self.lr > 0 and self.alpha_init > 0 and math.isfinite(self.alpha_init)):
            raise UsageError("config keys 'lr' and 'alpha_init' must be positive numbers")
        if self.target_entropy is not None and not math.isfinite(self.target_entropy):
            raise UsageError(f"config key 'target_entropy' = {self.target_entropy} must be a finite number")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise UsageError(f"config key 'hidden' = {list(self.hidden)}: give one or more layer widths >= 1")

    @property
    def vec_steps_per_iteration(self) -> int:
        return math.ceil(self.iteration_steps / self.num_envs)

    @property
    def batch_steps(self) -> int:
        """Env steps per iteration, as taken (whole vector steps)."""
        return self.vec_steps_per_iteration * self.num_envs

    @property
    def updates_per_env_step(self) -> float:
        return self.gradient_steps / (self.train_freq * self.num_envs)


@dataclasses.dataclass
class SACResult:
    policies: dict[str, SACPolicy]
    history: list[dict[str, float]]
    """One row per iteration (train/..., rollout/... keys)."""
    global_step: int
    gradient_steps: int
    wall_s: float
    resumed_from: int
    """Iteration the run resumed from (0 for a fresh run)."""


@dataclasses.dataclass
class SACState:
    """Everything an update changes besides the policy: target critics, temperature, optimisers."""

    target: list[torch.Tensor]
    log_alpha: torch.Tensor
    opts: dict[str, torch.optim.Optimizer]
    target_entropy: float
    updates: int = 0

    @classmethod
    def create(cls, pol: SACPolicy, cfg: SACConfig) -> SACState:
        log_alpha = torch.tensor([math.log(cfg.alpha_init)], requires_grad=True)
        opts = {"actor": _adam(pol.actor_net.parameters(), cfg.lr), "critic": _adam(pol.critic_parameters(), cfg.lr),
                "alpha": _adam([log_alpha], cfg.lr)}
        te = float(-pol.act_dim if cfg.target_entropy is None else cfg.target_entropy)
        return cls([p.detach().clone() for p in pol.critic_parameters()], log_alpha, opts, te)


def _adam(params, lr: float) -> torch.optim.Adam:
    """Adam (SB3's defaults), fused where torch has a fused CPU kernel (torch >= 2.4)."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except RuntimeError:
        return torch.optim.Adam(params, lr=lr)


def norm_obs_t(pol: SACPolicy, obs: torch.Tensor) -> torch.Tensor:
    """`pol.norm_obs` for a float32 tensor batch, in torch."""
    if not pol.normalize_obs:
        return obs
    mean, std = pol.obs_mean.float(), (pol.obs_var + 1e-8).sqrt().float()
    return ((obs - mean) / std).clamp(-pol.obs_clip, pol.obs_clip)


def sac_update(pol: SACPolicy, st: SACState, batch: dict[str, torch.Tensor], cfg: SACConfig,
               gen: torch.Generator) -> torch.Tensor:
    """One gradient step on a sampled `batch` (see the module docstring); returns the stats
    (actor_loss, critic_loss, alpha_loss, alpha, entropy, q) as a tensor, not synchronised to
    Python floats."""
    x, xn = norm_obs_t(pol, batch["obs"]), norm_obs_t(pol, batch["next_obs"])
    a_pi, logp_pi = pol.sample(x, gen)
    alpha = st.log_alpha.detach().exp()  # this update's, from before the temperature's step (SB3, CleanRL)
    if cfg.autotune:
        alpha_loss = -(st.log_alpha * (logp_pi.detach() + st.target_entropy)).mean()
        st.opts["alpha"].zero_grad()
        alpha_loss.backward()
        st.opts["alpha"].step()
    else:
        alpha_loss = torch.zeros(())
    with torch.no_grad():
        a_next, logp_next = pol.sample(xn, gen)
        q_next = pol.q_values(xn, a_next, st.target).min(0).values - alpha * logp_next
        y = batch["rewards"] + (1.0 - batch["terminated"]) * cfg.gamma * q_next
    q = pol.q_values(x, batch["actions"])  # (2, batch)
    critic_loss = 0.5 * (q - y).square().mean(1).sum()
    st.opts["critic"].zero_grad()
    critic_loss.backward()
    st.opts["critic"].step()
    q_pi = pol.q_values(x, a_pi, [p.detach() for p in pol.critic_parameters()]).min(0).values
    actor_loss = (alpha * logp_pi - q_pi).mean()
    st.opts["actor"].zero_grad()
    actor_loss.backward()
    st.opts["actor"].step()
    st.updates += 1
    if st.updates % cfg.target_update_interval == 0:
        polyak(st.target, pol.critic_parameters(), cfg.tau)
    return torch.stack([actor_loss.detach(), critic_loss.detach(), alpha_loss.detach(), alpha.squeeze(),
                        -logp_pi.detach().mean(), q.detach().mean()])


STAT_KEYS = ("actor_loss", "critic_loss", "alpha_loss", "alpha", "entropy", "q")


@torch.no_grad()
def polyak(target: list[torch.Tensor], online: list[torch.Tensor], tau: float) -> None:
    """target <- tau * online + (1 - tau) * target, in place, as one foreach op."""
    torch._foreach_lerp_(target, [p.detach() for p in online], tau)


def train_sac(env, cfg: SACConfig, seed: int = 0, *, reward_fn: RewardFn | None = None,
              policy: SACPolicy | None = None, checkpoint: str | Path | None = None,
              callback: Callable[[int, dict], None] | None = None, checkpoint_config: Any = None) -> SACResult:
    """Train a SAC policy on a single-agent, Box-action vector env.

    Args:
        env: a same-step-autoreset vector env (`hrirobust.rl.vec.make_vec_env`, or one following
            its contract) with `cfg.num_envs` envs.
        cfg: hyperparameters.
        seed: seeds initialisation, sampling and env resets.
        reward_fn: replaces the env reward, on the whole batch of envs at once.
        policy: start from this policy (its actor, critics and observation statistics; the target
            critics start as copies of its critics); default: a fresh one.
        checkpoint: directory for resumable checkpoints; an existing one written with the same
            config is resumed from.
        callback: called after every iteration with (iteration, stats row); may raise to stop.
        checkpoint_config: the config recorded in the checkpoint and compared on resume (default `cfg`).
    """
    from hrirobust.rl.checkpoint import load_sac_checkpoint, save_sac_checkpoint

    t_start = time.perf_counter()
    if env.num_envs != cfg.num_envs:
        raise ValueError(f"env has {env.num_envs} envs but cfg.num_envs is {cfg.num_envs}")
    spaces = agent_spaces(env)
    if list(spaces) != ["agent"]:
        raise UsageError(f"SAC trains one agent; this env has agents {', '.join(spaces)}: use --algo ppo")
    osp, asp = spaces["agent"]
    warm = policy is not None
    pol = copy.deepcopy(policy) if warm else make_sac_policy(osp, asp, cfg, seed)
    st = SACState.create(pol, cfg)
    N = cfg.num_envs
    buf = ReplayBuffer(cfg.buffer_size, pol.obs_dim, pol.act_dim)
    stats = EpisodeStats(N)
    gen = torch.Generator().manual_seed(int(seed))
    n_iter = math.ceil(cfg.total_steps / cfg.batch_steps)
    start_it, history = 0, []
    key_cfg = checkpoint_config if checkpoint_config is not None else cfg
    if checkpoint is not None and is_artifact(checkpoint):
        start_it, history = load_sac_checkpoint(checkpoint, key_cfg, pol, st, buf, stats, gen)
    learned = reward_fn is not None
    obs = None
    task = progress.task("sac", total=n_iter * cfg.batch_steps)
    task.advance(start_it * cfg.batch_steps)
    with torch_threads(cfg.threads):
        for it in range(start_it, n_iter):
            t_iter = time.perf_counter()
            if obs is None or (cfg.checkpoint_every and it % cfg.checkpoint_every == 0):
                obs = env.reset(seed=int(seed) + 100_003 * it)[0]
                stats.ret[:], stats.learned[:], stats.length[:] = 0.0, 0.0, 0
            rows = []
            for k in range(cfg.vec_steps_per_iteration):
                step = it * cfg.vec_steps_per_iteration + k  # vector steps before this one
                if pol.normalize_obs:
                    pol.update_obs_stats(obs)
                if step * N < cfg.learning_starts and not warm:
                    a = torch.rand((N, pol.act_dim), generator=gen) * 2.0 - 1.0
                else:
                    with torch.no_grad():
                        a = pol.sample(pol.norm_obs(obs), gen)[0]
                env_a = pol.to_env(a)
                nxt, rew, term, trunc, info = env.step(env_a)
                done = np.logical_or(term, trunc)
                real = real_next_obs(nxt, done, info)
                r = np.asarray(rew, dtype=np.float64)
                if learned:
                    feats = info.get("features", np.zeros((N, 0), np.float32))
                    r_used = np.asarray(reward_fn(obs, env_a, real, feats), dtype=np.float64).reshape(-1)
                    if r_used.shape != (N,):
                        raise ValueError(f"reward_fn returned shape {r_used.shape}, expected ({N},)")
                else:
                    r_used = r
                stats.step(r, r_used, done, info.get("success"))
                buf.add(obs=torch.as_tensor(obs, dtype=torch.float32), actions=a,
                        rewards=torch.as_tensor(r_used, dtype=torch.float32),
                        next_obs=torch.as_tensor(real, dtype=torch.float32),
                        terminated=torch.as_tensor(np.asarray(term), dtype=torch.float32))
                obs = nxt
                if (step + 1) % cfg.train_freq == 0 and (step + 1) * N > cfg.learning_starts:
                    for _ in range(cfg.gradient_steps):
                        rows.append(sac_update(pol, st, buf.sample(cfg.batch_size, gen), cfg, gen))
            row: dict[str, float] = {"iteration": it + 1, "global_step": (it + 1) * cfg.batch_steps,
                                     "train/gradient_steps": st.updates}
            if rows:
                row.update({f"train/{k}": float(v) for k, v in zip(STAT_KEYS, torch.stack(rows).mean(0))})
            row.update(stats.means(learned=learned))
            row["time/iter_s"] = time.perf_counter() - t_iter
            history.append(row)
            task.advance(cfg.batch_steps, ret=row.get("rollout/ep_return", float("nan")))
            due = checkpoint is not None and cfg.checkpoint_every and (it + 1) % cfg.checkpoint_every == 0
            if due and it + 1 < n_iter:  # after the last iteration the caller writes the result instead
                save_sac_checkpoint(checkpoint, key_cfg, it + 1, history, pol, st, buf, stats, gen)
            if callback is not None:
                callback(it + 1, row)
    task.close()
    pol.eval()
    return SACResult({"agent": pol}, history, n_iter * cfg.batch_steps, st.updates,
                     time.perf_counter() - t_start, start_it)
