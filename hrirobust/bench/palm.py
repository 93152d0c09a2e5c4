"""`hrirobust bench palm`: the cost of PALM's encoder, decoder and behaviour cloning over plain PPO,
and the wall time of test-time adaptation.

Both trainings run in this process on the same vector env: the assistive reacher with 12
synthetic members drawn per row and episode (`MixtureVecEnv`), each row's window of history
(`HistoryVecEnv`) and training tail with its expert's action (`PalmTrainVecEnv`); members are
freshly initialised 100 x 100 policies (the speed does not depend on what they learned). PALM
trains `PalmPolicy` with `palm_aux_loss` (L_pred with its GRU encoder and decoder, L_BC); plain PPO
trains a `Policy` of the same actor-critic sizes on the same observation with no auxiliary loss
(the engine's closed-form step where it applies; PALM's is `hrirobust.palm.fast`). Both first
train one untimed iteration, so that one-off costs (torch imports its compiler stack on the first
optimiser it makes, about 1.5 CPU-s here) land on neither; then each trains its steps in `ROUNDS`
parts, alternating with the other (ppo, palm, ppo, palm), so that a change of load on a shared
machine weighs on both. `cost_ratio_vs_ppo` is PALM's CPU seconds per env step over plain PPO's
(CPU time is less sensitive to other jobs than wall time; the wall ratio is reported beside it).
`adapt_seconds` is the wall time of `palm.evaluate.adapt`: 25 episodes with a new human, then 5
gradient steps on L_pred with held-out selection.

The seeds of one method (`palm-train --seeds`): `SEEDS` PALM robots of seeds 0, 1, 2 trained one
after another (`train_ppo`, what `palm-train --seed` does in each of its processes) against the
same three in one population-batched run (`rl.population.train_population`, the stacked step of
`palm.fast`), both in this process on one thread, the same steps each; the final parameters are
checked equal (`seeds_batched_identical`); `seeds_batched_cpu_speedup` is the separate runs' CPU
seconds over the batched run's.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

NAME = "palm"
DESCRIPTION = "PALM training cost per env step vs plain PPO on the same population vector env; palm-adapt wall time"
ENV_ID = "hrirobust/AssistiveReacher-v0"
ROUNDS = 2
"""Each training runs its steps in this many parts, alternating with the other's."""
SEEDS = 3
"""Robots in the seeds comparison."""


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

    from hrirobust.palm.envs import build_train_env
    from hrirobust.palm.evaluate import AdaptConfig, adapt
    from hrirobust.palm.model import palm_aux_loss
    from hrirobust.palm.train import PalmConfig, _palm_ppo, make_palm_policy
    from hrirobust.rl import ppo_fast
    from hrirobust.rl.policies import make_policies
    from hrirobust.rl.ppo import PPOConfig, train_ppo

    torch.set_num_threads(1)
    ppo = dataclasses.replace(_palm_ppo(), total_steps=10_240 if quick else 51_200)
    cfg = PalmConfig(ppo=ppo)
    members = _members(12, 0)
    out: dict = {"env": ENV_ID, "members": len(members), "steps": ppo.total_steps, "rounds": ROUNDS,
                 "num_envs": ppo.num_envs, "n_steps": ppo.n_steps, "epochs": ppo.epochs,
                 "minibatch_size": ppo.minibatch_size, "hidden": list(ppo.hidden), "torch_threads": 1}

    def train(name: str, p: PPOConfig):
        env = build_train_env(ENV_ID, {}, members, p.num_envs, cfg.window, "palm", 0)
        if name == "palm":
            pols, aux = {"agent": make_palm_policy(cfg, env)}, palm_aux_loss(cfg.weights())
        else:
            pols, aux = make_policies(env, p, 0), None
        t0, c0 = time.perf_counter(), time.process_time()
        res = train_ppo(env, p, seed=0, aux_loss=aux, policies=pols)
        env.close()
        return time.perf_counter() - t0, time.process_time() - c0, res.global_step, res.policies["agent"]

    # one untimed iteration of each first: one-off costs (imports torch makes on its first optimiser,
    # first calls) would otherwise land on whichever training runs first; then each trains its
    # steps in ROUNDS alternating parts (ppo, palm, ppo, palm), so that a change of the machine's
    # load during the bench weighs on both
    for name in ("ppo", "palm"):
        train(name, dataclasses.replace(ppo, total_steps=ppo.batch_size))
    part = dataclasses.replace(ppo, total_steps=ppo.total_steps // ROUNDS)
    runs = {"ppo": [0.0, 0.0, 0, None], "palm": [0.0, 0.0, 0, None]}
    for _ in range(ROUNDS):
        for name in ("ppo", "palm"):
            wall, cpu, steps, policy = train(name, part)
            r = runs[name]
            r[0], r[1], r[2], r[3] = r[0] + wall, r[1] + cpu, r[2] + steps, policy
    for name, (wall, cpu, steps, _) in runs.items():
        out[f"{name}_wall_s"] = round(wall, 2)
        out[f"{name}_cpu_s"] = round(cpu, 2)
        out[f"{name}_steps_per_s"] = round(steps / wall, 1)
    out["cost_ratio_vs_ppo"] = round(runs["palm"][1] / runs["ppo"][1], 3)
    out["cost_ratio_wall"] = round(runs["palm"][0] / runs["ppo"][0], 3)
    policy = runs["palm"][3]
    out["palm_fast_update"] = ppo_fast.applies(policy, ppo, palm_aux_loss(cfg.weights()))
    out["ppo_fast_update"] = ppo_fast.applies(runs["ppo"][3], ppo)
    meta = {"env_id": ENV_ID, "env_kwargs": {}, "window": cfg.window, "c_kl": cfg.c_kl}
    new_human = _members(1, 99)[0]
    t0 = time.perf_counter()
    _, rep = adapt(policy, meta, new_human, AdaptConfig(episodes=25, steps=5))
    out["adapt_seconds"] = round(time.perf_counter() - t0, 3)
    out["adapt_episodes"], out["adapt_steps"] = 25, 5
    out.update(_seeds(cfg, members))
    return out


def _seeds(cfg, members: list[dict]) -> dict:
    """The `SEEDS` comparison of the module docstring."""
    import torch

    from hrirobust.palm.envs import build_train_env
    from hrirobust.palm.model import palm_aux_loss
    from hrirobust.palm.train import make_palm_policy
    from hrirobust.rl.population import Member, train_population
    from hrirobust.rl.ppo import train_ppo

    ppo = cfg.ppo

    def robot(seed: int):
        c = dataclasses.replace(cfg, seed=seed)
        env = build_train_env(ENV_ID, {}, members, ppo.num_envs, c.window, "palm", seed)
        return env, make_palm_policy(c, env), palm_aux_loss(c.weights(), seed=seed)

    c0, t0 = time.process_time(), time.perf_counter()
    alone = []
    for s in range(SEEDS):
        env, p, aux = robot(s)
        alone.append(train_ppo(env, ppo, seed=s, aux_loss=aux, policies={"agent": p}).policies["agent"])
        env.close()
    sep = (time.process_time() - c0, time.perf_counter() - t0)
    c0, t0 = time.process_time(), time.perf_counter()
    robots = [robot(s) for s in range(SEEDS)]
    res = train_population([Member(env, s, policies={"agent": p}, aux_loss=aux)
                            for s, (env, p, aux) in enumerate(robots)], ppo)
    bat = (time.process_time() - c0, time.perf_counter() - t0)
    for env, _, _ in robots:
        env.close()
    same = all(torch.equal(a, b) for r, p in zip(res, alone)
               for a, b in zip(r.policies["agent"].parameters(), p.parameters()))
    return {"seeds": SEEDS, "seeds_separate_cpu_s": round(sep[0], 2), "seeds_separate_wall_s": round(sep[1], 2),
            "seeds_batched_cpu_s": round(bat[0], 2), "seeds_batched_wall_s": round(bat[1], 2),
            "seeds_batched_cpu_speedup": round(sep[0] / bat[0], 3), "seeds_batched_identical": bool(same)}
