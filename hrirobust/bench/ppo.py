"""`hrirobust bench ppo`: our batched PPO against stable-baselines3's PPO on Reacher, same run.

Both train on `hrirobust/Reacher-v0` with the same hyperparameters (`BENCH_CONFIG`: envs, rollout
length, epochs, minibatch, gamma, GAE lambda, clip range, learning rate with linear decay, value
and entropy weights, gradient clipping, network sizes, observation and reward normalisation,
one torch thread for acting) and the same number of env steps. SB3 runs on a `DummyVecEnv` of
the single gymnasium env under `VecNormalize`, with one torch thread (its fastest here: its
default of one per core is slower); ours on the batched `ReacherVecEnv`, whose physics is
MuJoCo's batch API on one C thread per core, and its minibatch updates on one torch thread per
core (`update_threads`), both idle while the other runs. $HRIROBUST_PHYSICS_THREADS and
$HRIROBUST_BENCH_THREADS override the thread counts (1 gives the single-threaded comparison). Each final policy is
evaluated deterministically on the same 100 seeded episodes. Wall and CPU (process) seconds of
each training are reported; `speedup` is the ratio of env steps per wall second. stable-baselines3
is a dev/bench dependency only: the library never imports it.
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

NAME = "ppo"
DESCRIPTION = "our batched PPO vs stable-baselines3 PPO on hrirobust/Reacher-v0, equal steps and hyperparameters"
ENV_ID = "hrirobust/Reacher-v0"


def bench_config(quick: bool):
    """policy-train's Reacher preset, with fewer steps."""
    from hrirobust.rl.ppo import PPOConfig
    from hrirobust.rl.train import ENV_PRESETS

    preset = {**ENV_PRESETS[ENV_ID], "total_steps": 16_384 if quick else 262_144}
    return PPOConfig(**preset, checkpoint_every=0)


class _SB3Policy:
    """Makes an SB3 model + VecNormalize act like `Policy.act` for our rollout code."""

    def __init__(self, model, vecnorm):
        self.model, self.vecnorm = model, vecnorm

    def act(self, obs, deterministic=True, rng=None):
        a, _ = self.model.predict(self.vecnorm.normalize_obs(np.asarray(obs)), deterministic=deterministic)
        return np.clip(a, -1.0, 1.0)


def _train_sb3(cfg, seed: int):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from hrirobust.envs import register_envs

    register_envs()
    venv = VecNormalize(sb3_make_vec_env(ENV_ID, n_envs=cfg.num_envs, seed=seed), gamma=cfg.gamma,
                        norm_obs=cfg.norm_obs, norm_reward=cfg.norm_reward, clip_obs=10.0, clip_reward=10.0)
    model = PPO(
        "MlpPolicy", venv, learning_rate=(lambda f: cfg.lr * f) if cfg.anneal_lr else cfg.lr,
        n_steps=cfg.n_steps, batch_size=cfg.minibatch_size, n_epochs=cfg.epochs, gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_coef, clip_range_vf=cfg.clip_coef if cfg.clip_vloss else None,
        normalize_advantage=cfg.norm_adv, ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef,
        max_grad_norm=cfg.max_grad_norm, target_kl=cfg.target_kl, seed=seed, device="cpu", verbose=0,
        policy_kwargs=dict(net_arch=dict(pi=list(cfg.hidden), vf=list(cfg.hidden)), activation_fn=torch.nn.Tanh,
                           log_std_init=cfg.log_std_init, ortho_init=True),
    )
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=cfg.total_steps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    venv.training = False
    return _SB3Policy(model, venv), wall, cpu, int(model.num_timesteps)


def bench_threads() -> tuple[int, int]:
    """(physics threads, update threads) of our run: the CPU cores this process may use, unless
    $HRIROBUST_PHYSICS_THREADS / $HRIROBUST_BENCH_THREADS say otherwise."""
    from hrirobust.core.errors import UsageError
    from hrirobust.envs.physics import cpu_cores

    cores = cpu_cores()
    out = []
    for var in ("HRIROBUST_PHYSICS_THREADS", "HRIROBUST_BENCH_THREADS"):
        raw = os.environ.get(var) or str(cores)
        if not raw.isdigit() or int(raw) < 1:
            raise UsageError(f"{var}={raw!r}: give a whole number of threads >= 1")
        out.append(int(raw))
    return out[0], out[1]


def _train_ours(cfg, seed: int):
    from hrirobust.rl.ppo import train_ppo
    from hrirobust.rl.vec import make_vec_env

    physics, update = bench_threads()
    cfg = dataclasses.replace(cfg, update_threads=update)
    env = make_vec_env(ENV_ID, cfg.num_envs, physics_threads=physics)
    t0, c0 = time.perf_counter(), time.process_time()
    res = train_ppo(env, cfg, seed)
    env.close()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return res.policies["agent"], wall, cpu, res.global_step


def run(quick: bool = False) -> dict:
    import torch

    from hrirobust.rl import ppo_fast
    from hrirobust.rl.rollout import rollout

    torch.set_num_threads(1)
    cfg = bench_config(quick)
    n_eval = 20 if quick else 100
    out: dict = {"env": ENV_ID, "steps": cfg.total_steps, "num_envs": cfg.num_envs, "n_steps": cfg.n_steps,
                 "epochs": cfg.epochs, "minibatch_size": cfg.minibatch_size, "eval_episodes": n_eval,
                 "ours_physics_threads": bench_threads()[0], "ours_update_threads": bench_threads()[1],
                 "torch_threads": 1}
    results = {}
    for name, trainer in (("sb3", _train_sb3), ("ours", _train_ours)):
        pol, wall, cpu, steps = trainer(cfg, 0)
        trajs = rollout(pol, ENV_ID, n_eval, np.random.default_rng(12345))
        results[name] = (wall, cpu, steps, trajs.returns, trajs.success, pol)
    for name in ("ours", "sb3"):
        wall, cpu, steps, ret, succ, _ = results[name]
        out[f"{name}_wall_s"] = round(wall, 2)
        out[f"{name}_cpu_s"] = round(cpu, 2)
        out[f"{name}_env_steps"] = steps
        out[f"{name}_steps_per_s"] = round(steps / wall, 1)
        out[f"{name}_return"] = round(float(ret.mean()), 3)
        out[f"{name}_return_std"] = round(float(ret.std()), 3)
        out[f"{name}_success"] = round(float(succ.mean()), 3)
    out["ours_fast_update"] = ppo_fast.applies(results["ours"][-1], cfg)  # it took ppo_fast's closed-form step
    out["speedup"] = round(out["ours_steps_per_s"] / out["sb3_steps_per_s"], 2)
    # CPU seconds are less sensitive than wall seconds to other jobs on a shared machine
    out["speedup_cpu"] = round(out["sb3_cpu_s"] / out["ours_cpu_s"], 2)
    out["return_ok"] = bool(out["ours_return"] >= out["sb3_return"] - out["sb3_return_std"])
    out["config"] = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("checkpoint_every",)}
    return out
