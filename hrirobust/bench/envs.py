"""Steps per second of each assistive task, both agents acting, physics sub-steps included.

For each task: the single env through `gymnasium.make` (gymnasium's wrapper stack, one env) and
the batched vector env (`vector_entry_point`, N envs in one process), both with uniformly random
actions for both agents, measured in the same process one after the other. Each env step is 0.1 s
of simulated time (10 MuJoCo steps of 0.01 s for the MuJoCo tasks).

For the MuJoCo tasks the vector env is set beside raw MuJoCo doing the same physics: the scene's
XML model as authored (without the env's contact sensors), and for each of the vector env's steps
the N states its batch stepped from (its own writes, such as parked food, included) and the
controls it applied, stepped with nothing else: `substeps` MuJoCo steps per env step, by
`mujoco.batch.Batch.step` on the same thread count ("raw", one C call per step), and by a Python
loop of `mj_setState` + `mj_step` over N `MjData` ("raw_loop", one thread). Each is timed three
times, alternating, and the best of each is kept. Vector env and raw run on one thread, then on one
thread per free CPU core (`physics_threads`: `hrirobust.core.device.free_cores()` at the start, the
usable cores less those other processes keep busy).
"""

from __future__ import annotations

import time

import numpy as np

NAME = "envs"
DESCRIPTION = "steps/s of each assistive task, single env vs vectorised vs raw MuJoCo (both agents acting)"
TASKS = ("hrirobust/ItchScratching-v0", "hrirobust/Feeding-v0", "hrirobust/AssistiveReacher-v0")
SHORT = {"ItchScratching": "itch", "Feeding": "feeding"}
REPEATS = 3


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


def _vector_and_raw(env_id: str, num_envs: int, steps: int, rng: np.random.Generator, threads: int,
                    loop: bool) -> dict[str, float]:
    """Best steps/s of the vector env and of raw MuJoCo doing its physics (module docstring)."""
    import mujoco  # here, not at module level: `hrirobust --help` lists benches without MuJoCo
    from mujoco.batch import Batch

    from hrirobust.envs.assistive import make_vec
    from hrirobust.envs.assistive.core import ASSETS

    env = make_vec(env_id, num_envs, physics_threads=threads)
    env.reset(seed=0)
    physics = env._stepper  # the batch the vector env steps
    states: list[np.ndarray] = []
    step = physics.step

    def recording_step(ctrl, nstep):  # what the batch steps from: the env's state, food parked and all
        physics.flush()
        states.append(physics.batch.state.copy())
        step(ctrl, nstep)

    physics.step = recording_step
    model = mujoco.MjModel.from_xml_path(str(ASSETS / env.scene))
    assert mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION) == physics.batch.nstate
    raw = Batch(model, num_envs, nthread=threads)
    raw_ctrl = raw.bind("ctrl")
    datas = [mujoco.MjData(model) for _ in range(num_envs)]
    n = num_envs * steps
    best = {"vector": 0.0, "raw": 0.0, **({"raw_loop": 0.0} if loop else {})}
    for _ in range(REPEATS):
        acts = [{k: rng.uniform(-1, 1, (num_envs, *s.shape)) for k, s in env.single_action_space.spaces.items()}
                for _ in range(steps)]
        states.clear()
        ctrls = np.zeros((steps, num_envs, model.nu))
        t = time.perf_counter()
        for k, a in enumerate(acts):
            env.step(a)
            ctrls[k] = physics.view("ctrl")
        best["vector"] = max(best["vector"], n / (time.perf_counter() - t))

        t = time.perf_counter()
        for s, c in zip(states, ctrls):
            raw.state[:] = s
            raw_ctrl[:] = c
            raw.step(nstep=env.substeps)
        best["raw"] = max(best["raw"], n / (time.perf_counter() - t))

        if loop:
            mj_step, set_state = mujoco.mj_step, mujoco.mj_setState
            t = time.perf_counter()
            for s, c in zip(states, ctrls):
                for d, si, ci in zip(datas, s, c):
                    set_state(model, d, si, mujoco.mjtState.mjSTATE_INTEGRATION)
                    d.ctrl[:] = ci
                    mj_step(model, d, nstep=env.substeps)
            best["raw_loop"] = max(best["raw_loop"], n / (time.perf_counter() - t))
    env.close()
    return best


def run(quick: bool = False) -> dict:
    rng = np.random.default_rng(0)
    num_envs = 8 if quick else 16
    from hrirobust.core.device import free_cores

    cores = free_cores()
    out: dict = {"num_envs": num_envs, "physics_threads": cores}
    summary: dict = {}
    for env_id in TASKS:
        name = env_id.split("/")[1].removesuffix("-v0")
        fast = name == "AssistiveReacher"
        n_single = (100 if quick else 400) * (10 if fast else 1)
        n_vec = (20 if quick else 60) * (10 if fast else 1)
        single = _single(env_id, n_single, rng)
        if fast:
            vec = _vector(env_id, num_envs, n_vec, rng)
        else:
            per = 10 if quick else 40  # steps per timing; 3 x 40 stays within one 200-step episode
            one = _vector_and_raw(env_id, num_envs, per, rng, 1, loop=True)
            many = _vector_and_raw(env_id, num_envs, per, rng, cores, loop=False)
            vec, short = one["vector"], SHORT[name]
            out[f"{name}/vector_threaded_steps_per_s"] = round(many["vector"], 1)
            out[f"{name}/threads_speedup"] = round(many["vector"] / vec, 2)
            summary[f"{short}_vector_steps_per_s"] = round(vec, 1)
            summary[f"{short}_raw_steps_per_s"] = round(one["raw"], 1)
            summary[f"{short}_raw_loop_steps_per_s"] = round(one["raw_loop"], 1)
            summary[f"{short}_vector_over_raw"] = round(vec / one["raw"], 3)
            summary[f"{short}_vector_threaded_steps_per_s"] = round(many["vector"], 1)
            summary[f"{short}_raw_threaded_steps_per_s"] = round(many["raw"], 1)
            summary[f"{short}_vector_over_raw_threaded"] = round(many["vector"] / many["raw"], 3)
        out[f"{name}/single_steps_per_s"] = round(single, 1)
        out[f"{name}/vector_steps_per_s"] = round(vec, 1)
        out[f"{name}/vector_speedup"] = round(vec / single, 2)
        out[f"{name}/sim_seconds_per_wall_s"] = round(vec * 0.1, 1)
    return {**out, **summary}
