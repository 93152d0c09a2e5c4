"""Steps per second of each assistive task, both agents acting, physics sub-steps included.

For each task: the single env through `gymnasium.make` (gymnasium's wrapper stack, one env) and
the batched vector env (`vector_entry_point`, N envs in one process), both with uniformly random
actions for both agents, measured in the same process one after the other. Each env step is 0.1 s
of simulated time (10 MuJoCo steps of 0.01 s for the MuJoCo tasks). The MuJoCo tasks' vector env
is measured twice: physics on one thread, and on one thread per CPU core
(`hrirobust.envs.physics`; `physics_threads` in the JSON).
"""

from __future__ import annotations

import time

import numpy as np

NAME = "envs"
DESCRIPTION = "steps/s of each assistive task, single env vs vectorised (both agents acting)"
TASKS = ("hrirobust/ItchScratching-v0", "hrirobust/Feeding-v0", "hrirobust/AssistiveReacher-v0")


def _single(env_id: str, steps: int, rng: np.random.Generator) -> float:
    from hrirobust.envs import make

    env = make(env_id)
    env.reset(seed=0)
    acts = [{k: rng.uniform(-1, 1, s.shape).astype(np.float32) for k, s in env.action_space.spaces.items()}
            for _ in range(steps)]
    t = time.perf_counter()
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    dt = time.perf_counter() - t
    env.close()
    return steps / dt


def _vector(env_id: str, num_envs: int, steps: int, rng: np.random.Generator, threads: int | None = None) -> float:
    from hrirobust.envs.assistive import make_vec

    env = make_vec(env_id, num_envs, **({} if threads is None else {"physics_threads": threads}))
    env.reset(seed=0)
    acts = [{k: rng.uniform(-1, 1, (num_envs, *s.shape)) for k, s in env.single_action_space.spaces.items()}
            for _ in range(steps)]
    t = time.perf_counter()
    for a in acts:
        env.step(a)
    dt = time.perf_counter() - t
    env.close()
    return num_envs * steps / dt


def run(quick: bool = False) -> dict:
    rng = np.random.default_rng(0)
    num_envs = 8 if quick else 16
    from hrirobust.envs.physics import cpu_cores

    cores = cpu_cores()
    out: dict = {"num_envs": num_envs, "physics_threads": cores}
    for env_id in TASKS:
        name = env_id.split("/")[1].removesuffix("-v0")
        fast = name == "AssistiveReacher"
        n_single = (100 if quick else 400) * (10 if fast else 1)
        n_vec = (20 if quick else 60) * (10 if fast else 1)
        single = _single(env_id, n_single, rng)
        vec = _vector(env_id, num_envs, n_vec, rng, None if fast else 1)
        if not fast:
            threaded = _vector(env_id, num_envs, n_vec, rng, cores)
            out[f"{name}/vector_threaded_steps_per_s"] = round(threaded, 1)
            out[f"{name}/threads_speedup"] = round(threaded / vec, 2)
        out[f"{name}/single_steps_per_s"] = round(single, 1)
        out[f"{name}/vector_steps_per_s"] = round(vec, 1)
        out[f"{name}/vector_speedup"] = round(vec / single, 2)
        out[f"{name}/sim_seconds_per_wall_s"] = round(vec * 0.1, 1)
    return out
