"""`policy-train` as a library call: config with per-env presets per algorithm (PPO or SAC),
training, evaluation and the policy artifact. The caller loads a learned reward (`hrirobust.reward.model.load_reward_fn`, a
higher layer) and passes it in; the CLI verb only parses flags, loads inputs and prints.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from hrirobust.core.config import resolve_config
from hrirobust.core.errors import UsageError
from hrirobust.core.locks import writer_lock
from hrirobust.core.rewards import RewardFn
from hrirobust.rl.checkpoint import check_checkpoint_path, remove_checkpoint
from hrirobust.rl.ppo import PPOConfig, train_ppo
from hrirobust.rl.sac import SACConfig, train_sac

ALGOS = ("ppo", "sac")


@dataclasses.dataclass(frozen=True)
class PolicyTrainConfig:
    env: str = "hrirobust/Reacher-v0"
    """Registered env id."""
    algo: str = "ppo"
    """The learner: ppo (the `ppo` section) or sac (the `sac` section; Box actions, one agent)."""
    reward: str = "true"
    """'true' for the env's reward, or the path of a reward artifact (reward-fit)."""
    seed: int = 0
    """Seeds initialisation, sampling and env resets."""
    eval_episodes: int = 100
    """Episodes of the final deterministic evaluation (0: skip)."""
    init: str | None = None
    """Warm start: a policy artifact (policy-train --out) of the same env whose weights and
    observation statistics this run starts from (fine-tuning, curricula, continuing a run past
    its step budget); the optimiser and the learning-rate schedule start afresh."""
    ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
    """PPO's hyperparameters (`--set ppo.lr=...`), from the env's preset (`ENV_PRESETS["ppo"]`)."""
    sac: SACConfig = dataclasses.field(default_factory=SACConfig)
    """SAC's hyperparameters (`--set sac.lr=...`), from the env's preset (`ENV_PRESETS["sac"]`)."""

    def __post_init__(self):
        if self.algo not in ALGOS:
            raise UsageError(f"--algo {self.algo!r}: use one of {', '.join(ALGOS)}")
        if self.eval_episodes < 0:
            raise UsageError(f"config key 'eval_episodes' = {self.eval_episodes} must be at least 0 (0: skip)")


# PPO hyperparameters per env (the `ppo` section's preset); a YAML file, --set and flags override them.
PPO_PRESETS: dict[str, dict[str, Any]] = {
    "hrirobust/Reacher-v0": dict(total_steps=1_000_000, num_envs=64, n_steps=32, epochs=10, minibatch_size=512,
                                 gamma=0.9, gae_lambda=0.95, lr=3e-4, ent_coef=0.0),
    # rl-baselines3-zoo's tuned LunarLander PPO, exactly: constant lr, no observation or reward
    # normalisation (with our lr decay and observation normalisation 1M steps gave 190-235 instead)
    # robot-only assistive tasks with a static person: one 200-step episode per env per batch
    "hrirobust/ItchScratchingStaticHuman-v0": dict(total_steps=3_000_000, num_envs=16, n_steps=200, epochs=10,
                                                   minibatch_size=512),
    "hrirobust/FeedingStaticHuman-v0": dict(total_steps=1_000_000, num_envs=16, n_steps=200, epochs=10,
                                            minibatch_size=512),
    "hrirobust/LunarLander-v0": dict(total_steps=1_000_000, num_envs=16, n_steps=1024, epochs=4, minibatch_size=64,
                                     gamma=0.999, gae_lambda=0.98, lr=3e-4, ent_coef=0.01, anneal_lr=False,
                                     norm_obs=False, norm_reward=False),
}

# SAC hyperparameters per env (the `sac` section's preset). Reacher: the thesis (ch. 3) trains it with
# RLlib's SAC and lists only what it changed, a table our copy of the text lost; so RLlib's SAC
# defaults of the time: twin Q, (256, 256) ReLU actor and critics, Adam 3e-4 for actor, critics and
# temperature, initial temperature 1 learned towards entropy -act_dim, tau 5e-3, gamma 0.99, batch
# 256, a 1M buffer, 1500 random steps, 100 steps per iteration. One deviation: 4 envs with 3 updates
# every 2 vector steps, 0.375 updates per env step where RLlib takes 1, as 1M steps at ratio 1 take
# ~3.6 h on this machine's 2 cores; 0.375 was the lowest ratio tried whose 30k-step return stayed
# within SB3's (ratio 1) minus one std (0.25 did not; docs/BENCHMARKS.md `bench sac`).
SAC_PRESETS: dict[str, dict[str, Any]] = {
    "hrirobust/Reacher-v0": dict(total_steps=1_000_000, num_envs=4, train_freq=2, gradient_steps=3, batch_size=256,
                                 buffer_size=1_000_000, learning_starts=1500, gamma=0.99, tau=0.005, lr=3e-4,
                                 alpha_init=1.0, hidden=(256, 256), activation="relu", iteration_steps=100,
                                 checkpoint_every=500),
}

ENV_PRESETS: dict[str, dict[str, dict[str, Any]]] = {"ppo": PPO_PRESETS, "sac": SAC_PRESETS}
"""{algorithm: {env id: that algorithm's section preset}}."""


FLAT_KEYS: dict[str, str] = {f.name: f"ppo.{f.name}" for f in dataclasses.fields(PPOConfig)}
"""PPO keys given at the top level (`--set lr=...`, `lr:` in a file), as policy-train took them
before its `ppo:` section: still read, as deprecated aliases of `ppo.KEY` (one release)."""


def resolve_train_config(config_file=None, sets: Iterable[str] = (), **flags) -> PolicyTrainConfig:
    """defaults < env preset < YAML file < --set < flags (the env and the algorithm may come from
    any layer). Flags may name learner keys flat (`total_steps=`, `num_envs=`, `hidden=`,
    `activation=`): they are the section of the run's algorithm."""
    algo_flag = flags.get("algo")
    first = resolve_config(PolicyTrainConfig, config_file, sets, aliases=FLAT_KEYS,
                           **{k: v for k, v in flags.items() if k not in FLAT_KEYS})
    algo = algo_flag or first.algo
    flags = {(f"{algo}.{k}" if k in FLAT_KEYS else k): v for k, v in flags.items()}
    presets = {a: ENV_PRESETS[a][first.env] for a in ALGOS if first.env in ENV_PRESETS[a]}
    with warnings.catch_warnings():  # said once, by the first pass
        warnings.simplefilter("ignore", FutureWarning)
        return resolve_config(PolicyTrainConfig, config_file, sets, presets=presets or None,
                              aliases=FLAT_KEYS, **flags)


def learner(cfg: PolicyTrainConfig) -> PPOConfig | SACConfig:
    """The section of the run's algorithm."""
    return cfg.sac if cfg.algo == "sac" else cfg.ppo


def load_init(path: str, env_id: str, hidden, activation: str, algo: str = "ppo"):
    """The policies of the warm-start artifact `path`, checked against the env, the algorithm and
    the network config."""
    from hrirobust.rl.policies import load_policies
    from hrirobust.rl.sac_policy import SACPolicy

    if not Path(path).is_dir():
        raise UsageError(f"--init {path}: no such policy artifact; give a policy-train --out directory")
    policies, meta = load_policies(path, what="--init")
    if meta.get("env_id") != env_id:
        raise UsageError(f"--init {path} was trained on {meta.get('env_id')}, not {env_id}; "
                         f"warm-start from a policy of the same env")
    for p in policies.values():
        if isinstance(p, SACPolicy) != (algo == "sac"):
            raise UsageError(f"--init {path} is a {'sac' if isinstance(p, SACPolicy) else 'ppo'} policy; "
                             f"warm-start a {algo} run from a {algo} policy (or set --algo to match)")
        if tuple(p.hidden) != tuple(hidden) or p.activation != activation:
            raise UsageError(f"--init {path} has hidden={list(p.hidden)} activation={p.activation}; "
                             f"set the same hidden/activation for this run")
    return policies


def checkpoint_path(out: Path) -> Path:
    return out.parent / f"{out.name}.ckpt"


def train_policy(cfg: PolicyTrainConfig, out: Path, fresh: bool = False,
                 reward_fn: RewardFn | None = None) -> dict[str, Any]:
    """Train with PPO or SAC (`cfg.algo`), evaluate, write the policy artifact at `out`; returns the summary.

    Args:
        cfg: the resolved config (`resolve_train_config`).
        out: the policy artifact's directory; `OUT.ckpt` beside it holds the checkpoint.
        fresh: discard an existing checkpoint instead of resuming from it.
        reward_fn: the learned reward `cfg.reward` names, loaded by the caller; None when
            `cfg.reward` is "true" (the env's reward).
    """
    from hrirobust.core.artifacts import is_artifact
    from hrirobust.rl.policies import save_policy
    from hrirobust.rl.rollout import evaluate
    from hrirobust.rl.vec import make_vec_env

    if (cfg.reward != "true") != (reward_fn is not None):
        raise ValueError(f"train_policy: cfg.reward is {cfg.reward!r}; pass reward_fn exactly when it is not 'true'")
    out = Path(out)
    # fail before training, not after it, when the artifact could not be written
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not is_artifact(out))):
        raise UsageError(f"--out {out} exists and is not an artifact directory; choose another path or remove it")
    ckpt = checkpoint_path(out)
    # a user's OUT.ckpt (file or folder) is never resumed from, overwritten or removed
    check_checkpoint_path(ckpt)
    with writer_lock(out), writer_lock(ckpt, "checkpoint"):
        sec = learner(cfg)
        init = load_init(cfg.init, cfg.env, sec.hidden, sec.activation, cfg.algo) if cfg.init else None
        env = make_vec_env(cfg.env, sec.num_envs)
        _check_autoreset(env, cfg.env)
        if fresh:
            remove_checkpoint(ckpt)
        try:
            return _train(cfg, out, ckpt, env, init, reward_fn, save_policy, evaluate)
        finally:
            env.close()


def _check_autoreset(env, env_id: str) -> None:
    """PPO and SAC here bootstrap from `info["final_obs"]` of the step an episode ends on (same-step
    autoreset, `hrirobust.rl.vec`); an env that resets on the next step instead is refused."""
    mode = getattr(env, "metadata", {}).get("autoreset_mode")
    if mode is not None and not str(mode).endswith("SAME_STEP"):
        env.close()
        raise UsageError(f"--env {env_id} is a vector env that resets on the next step ({mode}); policy-train "
                         "needs same-step autoreset: use an hrirobust/ env or a Gymnasium env without its own "
                         "vector implementation")


def _train(cfg, out, ckpt, env, init, reward_fn, save_policy, evaluate) -> dict[str, Any]:
    t0 = time.perf_counter()
    if cfg.algo == "sac":
        res = train_sac(env, cfg.sac, cfg.seed, reward_fn=reward_fn, policy=init["agent"] if init else None,
                        checkpoint=ckpt, checkpoint_config=cfg)
        batch = cfg.sac.batch_steps
    else:
        res = train_ppo(env, cfg.ppo, cfg.seed, reward_fn=reward_fn, policies=init, checkpoint=ckpt,
                        checkpoint_config=cfg)
        batch = cfg.ppo.batch_size
    train_s = time.perf_counter() - t0
    last = res.history[-1] if res.history else {}
    summary: dict[str, Any] = {
        "env": cfg.env, "algo": cfg.algo, "reward": cfg.reward, "env_steps": res.global_step,
        "iterations": len(res.history), "resumed_from_iteration": res.resumed_from, "train_wall_s": round(train_s, 2),
        "steps_per_s": round((res.global_step - res.resumed_from * batch) / max(train_s, 1e-9), 1),
        "train_ep_return": last.get("rollout/ep_return"),
    }
    if cfg.algo == "sac":
        summary["gradient_steps"] = res.gradient_steps
    if cfg.eval_episodes > 0:
        pol = res.policies["agent"] if len(res.policies) == 1 else None
        if pol is not None:
            ev = evaluate(pol, cfg.env, cfg.eval_episodes, np.random.default_rng(cfg.seed + 1), reward_fn=reward_fn)
            summary.update({f"eval_{k}": v for k, v in ev.items()})
    inputs = ([cfg.reward] if cfg.reward != "true" else []) + ([cfg.init] if cfg.init else [])
    save_policy(out, res.policies, cfg.env, config=cfg, metrics=summary, inputs=inputs, history=res.history)
    remove_checkpoint(ckpt)
    return summary
