"""`hrirobust bench palm`: the cost of PALM's encoder, decoder and behaviour cloning over plain PPO,
and the wall time of test-time adaptation.

Both trainings run in this process on the same vector env: the assistive reacher with 12
synthetic members drawn per row and episode (`MixtureVecEnv`), each row's window of history
(`HistoryVecEnv`) and training tail with its expert's action (`PalmTrainVecEnv`); members are
freshly initialised 100 x 100 policies (the speed does not depend on what they learned). PALM
trains `PalmPolicy` with `palm_aux_loss` (L_pred with its GRU encoder and decoder, L_BC); plain PPO
trains a `Policy` of the same actor-critic sizes on the same observation with no auxiliary loss
(the engine's closed-form step where it applies). `cost_ratio_vs_ppo` is PALM's CPU seconds per
env step over plain PPO's (CPU time is less sensitive to other jobs than wall time; the wall
ratio is reported beside it). `adapt_seconds` is the wall time of `palm.evaluate.adapt`: 25
episodes with a new human, then 5 gradient steps on L_pred with held-out selection.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

NAME = "palm"
DESCRIPTION = "PALM training cost per env step vs plain PPO on the same population vector env; palm-adapt wall time"
ENV_ID = "hrirobust/AssistiveReacher-v0"


def _members(n: int, seed: int) -> list[dict]:
    import gymnasium as gym

    from hrirobust.core.rng import torch_seed
    from hrirobust.rl.policies import Policy, space_spec

    box = lambda d, lo=-np.inf, hi=np.inf: space_spec(gym.spaces.Box(lo, hi, (d,)))  # noqa: E731
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        with torch_seed(seed + i):
            human, robot = Policy(box(7), box(2, -1, 1), (100, 100)), Policy(box(11), box(2, -1, 1), (100, 100))
        out.append({"name": f"m{i}", "split": "train", "params": {"alpha_h": float(rng.uniform(-np.pi, np.pi / 2)),
                    "k_h": float(rng.uniform(0.5, 1.5))}, "c_p": 3.0, "human": human, "robot": robot})
    return out


def run(quick: bool = False) -> dict:
    import torch

    from hrirobust.palm.evaluate import AdaptConfig, adapt
    from hrirobust.palm.model import palm_aux_loss
    from hrirobust.palm.train import PalmConfig, _palm_ppo, build_train_env, make_palm_policy
    from hrirobust.rl.policies import make_policies
    from hrirobust.rl.ppo import train_ppo

    torch.set_num_threads(1)
    ppo = dataclasses.replace(_palm_ppo(), total_steps=10_240 if quick else 51_200)
    cfg = PalmConfig(ppo=ppo)
    members = _members(12, 0)
    out: dict = {"env": ENV_ID, "members": len(members), "steps": ppo.total_steps, "num_envs": ppo.num_envs,
                 "n_steps": ppo.n_steps, "epochs": ppo.epochs, "minibatch_size": ppo.minibatch_size,
                 "hidden": list(ppo.hidden), "torch_threads": 1}
    runs = {}
    for name in ("ppo", "palm"):
        env = build_train_env(ENV_ID, {}, members, ppo.num_envs, cfg.window, "palm", 0)
        if name == "palm":
            pols, aux = {"agent": make_palm_policy(cfg, env)}, palm_aux_loss(cfg.weights())
        else:
            pols, aux = make_policies(env, ppo, 0), None
        t0, c0 = time.perf_counter(), time.process_time()
        res = train_ppo(env, ppo, seed=0, aux_loss=aux, policies=pols)
        runs[name] = (time.perf_counter() - t0, time.process_time() - c0, res.global_step, res.policies["agent"])
        env.close()
    for name, (wall, cpu, steps, _) in runs.items():
        out[f"{name}_wall_s"] = round(wall, 2)
        out[f"{name}_cpu_s"] = round(cpu, 2)
        out[f"{name}_steps_per_s"] = round(steps / wall, 1)
    out["cost_ratio_vs_ppo"] = round(runs["palm"][1] / runs["ppo"][1], 3)
    out["cost_ratio_wall"] = round(runs["palm"][0] / runs["ppo"][0], 3)
    policy = runs["palm"][3]
    meta = {"env_id": ENV_ID, "env_kwargs": {}, "window": cfg.window, "c_kl": cfg.c_kl}
    new_human = _members(1, 99)[0]
    t0 = time.perf_counter()
    _, rep = adapt(policy, meta, new_human, AdaptConfig(episodes=25, steps=5))
    out["adapt_seconds"] = round(time.perf_counter() - t0, 3)
    out["adapt_episodes"], out["adapt_steps"] = 25, 5
    return out
