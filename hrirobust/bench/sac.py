"""`hrirobust bench sac`: our SAC against stable-baselines3's SAC on Reacher, same run.

Both train on `hrirobust/Reacher-v0` for the same env steps with the same hyperparameters
(policy-train's SAC preset for Reacher: networks, learning rate, batch, buffer, random steps,
gamma, tau, temperature init and target, target update interval) and are evaluated
deterministically on the same seeded episodes. Every training runs in a fresh child process and
times itself, wall and CPU (all its threads), after imports and setup, as `bench ppo`'s do
(`hrirobust.bench.ppo._run_child`); every side acts and updates on one torch thread (SB3's
fastest here, see `bench ppo`), the physics of our batched Reacher on one thread too. Two
conditions:

* default (`speedup`, `speedup_cpu`, the return check): ours at its preset, 4 envs and 3
  gradient steps every 2 vector steps (0.375 updates per env step), against SB3 as SB3 runs by
  default, one env and one gradient step per env step (2.7x the updates): what a user of either
  gets;
* same_updates (`speedup_same_updates*`): SB3 with our loop's settings exactly (4 envs in a
  `DummyVecEnv`, train_freq 2, gradient_steps 3): the same env steps and the same number of
  gradient updates of the same batch size, the implementations' cost alone.

Gradient updates are reported per side (`*_gradient_steps`). stable-baselines3 is a dev/bench
dependency only: the library never imports it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

NAME = "sac"
DESCRIPTION = "our SAC vs stable-baselines3 SAC on hrirobust/Reacher-v0, equal steps and hyperparameters"
ENV_ID = "hrirobust/Reacher-v0"
CONDITIONS = ("default", "same_updates")


def bench_config(quick: bool):
    """policy-train's SAC preset for Reacher, with fewer steps (and random steps, when quick)."""
    from hrirobust.rl.sac import SACConfig
    from hrirobust.rl.train import ENV_PRESETS

    preset = {**ENV_PRESETS["sac"][ENV_ID], "total_steps": 4_000 if quick else 30_000}
    if quick:
        preset["learning_starts"] = 1_000
    return SACConfig(**{**preset, "checkpoint_every": 0})


class _SB3Policy:
    """An SB3 model acting like `SACPolicy.act` for our rollout code."""

    def __init__(self, model):
        self.model = model

    def act(self, obs, deterministic=True, rng=None):
        return self.model.predict(np.asarray(obs), deterministic=deterministic)[0]


def _train_sb3(cfg, seed: int, same_updates: bool):
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env

    from hrirobust.envs import register_envs

    register_envs()
    n_envs, train_freq, grad = (cfg.num_envs, cfg.train_freq, cfg.gradient_steps) if same_updates else (1, 1, 1)
    venv = sb3_make_vec_env(ENV_ID, n_envs=n_envs, seed=seed)
    model = SAC(
        "MlpPolicy", venv, learning_rate=cfg.lr, buffer_size=cfg.buffer_size, learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma, train_freq=(train_freq, "step"),
        gradient_steps=grad, target_update_interval=cfg.target_update_interval,
        ent_coef=f"auto_{cfg.alpha_init}" if cfg.autotune else cfg.alpha_init,
        target_entropy="auto" if cfg.target_entropy is None else cfg.target_entropy, seed=seed, device="cpu",
        verbose=0, policy_kwargs=dict(net_arch=list(cfg.hidden), activation_fn={
            "relu": torch.nn.ReLU, "tanh": torch.nn.Tanh, "leaky_relu": torch.nn.LeakyReLU}[cfg.activation]),
    )
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=cfg.total_steps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return _SB3Policy(model), wall, cpu, int(model.num_timesteps), int(model._n_updates)


def _train_ours(cfg, seed: int):
    from hrirobust.bench.ppo import _warm_torch
    from hrirobust.rl.sac import train_sac
    from hrirobust.rl.vec import make_vec_env

    _warm_torch()
    env = make_vec_env(ENV_ID, cfg.num_envs, physics_threads=1)
    t0, c0 = time.perf_counter(), time.process_time()
    res = train_sac(env, cfg, seed)
    env.close()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return res.policies["agent"], wall, cpu, res.global_step, res.gradient_steps


def _side(spec: dict) -> dict:
    """One training (in a child process): `spec` = {side, condition, quick, eval_episodes}."""
    import torch

    torch.set_num_threads(1)
    cfg = bench_config(spec["quick"])
    if spec["side"] == "sb3":
        pol, wall, cpu, steps, updates = _train_sb3(cfg, 0, spec["condition"] == "same_updates")
    else:
        pol, wall, cpu, steps, updates = _train_ours(cfg, 0)
    row: dict = {"wall_s": wall, "cpu_s": cpu, "env_steps": steps, "gradient_steps": updates}
    from hrirobust.bench.ppo import with_evaluation

    return with_evaluation(row, pol, ENV_ID, spec["eval_episodes"])


def _child_main() -> None:
    """Entry point of a training's child process: argv = [spec JSON, result path]."""
    spec, out = json.loads(sys.argv[1]), Path(sys.argv[2])
    out.write_text(json.dumps(_side(spec)))


def run(quick: bool = False) -> dict:
    from hrirobust.bench.ppo import CHILD_ENV, _run_child
    from hrirobust.core.device import free_cores, load_average

    cfg = bench_config(quick)
    n_eval = 20 if quick else 100
    load = load_average()
    out: dict = {"env": ENV_ID, "steps": cfg.total_steps, "num_envs": cfg.num_envs, "train_freq": cfg.train_freq,
                 "gradient_steps_per_update": cfg.gradient_steps, "batch_size": cfg.batch_size,
                 "learning_starts": cfg.learning_starts, "eval_episodes": n_eval,
                 "load_at_start": None if load is None else round(load, 2), "free_cores": free_cores(),
                 "torch_threads": 1, "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY") or CHILD_ENV["OMP_WAIT_POLICY"]}
    results: dict[tuple[str, str], dict] = {}
    for i, cond in enumerate(CONDITIONS):
        # ours runs the same loop in both conditions: once, evaluated, in default
        sides = [s for s in (("sb3", "ours") if i % 2 == 0 else ("ours", "sb3")) if s == "sb3" or cond == "default"]
        for side in sides:
            spec = {"side": side, "condition": cond, "quick": quick,
                    "eval_episodes": n_eval if side == "sb3" or cond == "default" else 0}
            results[side, cond] = _run_child(spec, module=__name__)
    results["ours", "same_updates"] = results["ours", "default"]
    for name, cond, key in (("ours", "default", "ours"), ("sb3", "default", "sb3"),
                            ("sb3", "same_updates", "sb3_same_updates")):
        r = results[name, cond]
        ret, succ = np.array(r["returns"]), np.array(r["success"])
        out[f"{key}_wall_s"] = round(r["wall_s"], 2)
        out[f"{key}_cpu_s"] = round(r["cpu_s"], 2)
        out[f"{key}_env_steps"] = r["env_steps"]
        out[f"{key}_gradient_steps"] = r["gradient_steps"]
        out[f"{key}_steps_per_s"] = round(r["env_steps"] / r["wall_s"], 1)
        out[f"{key}_return"] = round(float(ret.mean()), 3)
        out[f"{key}_return_std"] = round(float(ret.std()), 3)
        out[f"{key}_success"] = round(float(succ.mean()), 3)
    from hrirobust.bench.ppo import speedups

    out.update(speedups(results, (("default", "speedup"), ("same_updates", "speedup_same_updates"))))
    out["return_ok"] = bool(out["ours_return"] >= out["sb3_return"] - out["sb3_return_std"])
    out["config"] = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("checkpoint_every",)}
    return out
