"""Steps per second of each assistive task, both agents acting, physics sub-steps included.

For each task: the single env through `gymnasium.make` (gymnasium's wrapper stack, one env) and
the batched vector env (`vector_entry_point`, N envs in one process), both with uniformly random
actions for both agents, measured in the same process one after the other. Each env step is 0.1 s
of simulated time (10 MuJoCo steps of 0.01 s for the MuJoCo tasks).

For the MuJoCo tasks the vector env is set beside raw MuJoCo doing the same physics: the scene's
XML model as authored (without the env's contact sensors), and for each of the vector env's steps
the N states its batch stepped from (its own writes, such as parked food, included) and the
controls it applied, recorded in an untimed pass, stepped with nothing else: `substeps` MuJoCo
steps per env step, by `mujoco.batch.Batch.step` on the same thread count ("raw", one C call per
step), and by a Python loop of `mj_setState` + `mj_step` over N `MjData` ("raw_loop", one
thread). The timed part replays the recorded episode REPEATS times (reset with the same seed; the
replay is checked to end in the recorded state) in chunks of CHUNK steps, the sides taking turns
chunk by chunk (the order flipped every repeat), so a burst of load from other processes hits
both alike; each side's figure is its summed best time per chunk. Vector env and raw run on one
thread, then on one thread per free CPU core (`physics_threads`: `hrirobust.core.device.free_cores()`
at the start, the usable cores less those other processes keep busy).
"""

from __future__ import annotations

import time

import numpy as np

NAME = "envs"
DESCRIPTION = "steps/s of each assistive task, single env vs vectorised vs raw MuJoCo (both agents acting)"
TASKS = ("hrirobust/ItchScratching-v0", "hrirobust/Feeding-v0", "hrirobust/AssistiveReacher-v0")
SHORT = {"ItchScratching": "itch", "Feeding": "feeding"}
REPEATS = 7
CHUNK = 1
"""Vector env steps per timed chunk: the sides take turns step by step (a step, about a
millisecond, mostly fits in one time slice of a busy machine), best of REPEATS per step."""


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
    """Steps/s of the vector env and of raw MuJoCo doing its physics, interleaved (module docstring)."""
    import mujoco  # here, not at module level: `hrirobust --help` lists benches without MuJoCo
    from mujoco.batch import Batch

    from hrirobust.envs.assistive import make_vec
    from hrirobust.envs.assistive.core import ASSETS

    env = make_vec(env_id, num_envs, physics_threads=threads)
    physics = env._stepper  # the batch the vector env steps
    acts = [{k: rng.uniform(-1, 1, (num_envs, *s.shape)) for k, s in env.single_action_space.spaces.items()}
            for _ in range(steps)]
    # an untimed pass records what the batch steps from at each step (the env's state, its own
    # writes such as parked food included) and the controls it applies
    states, ctrls = [], np.zeros((steps, num_envs, env.model.nu))
    step = physics.step

    def recording_step(ctrl, nstep):
        physics.flush()
        states.append(physics.batch.state.copy())
        step(ctrl, nstep)

    physics.step = recording_step
    env.reset(seed=0)
    for k, a in enumerate(acts):
        env.step(a)
        ctrls[k] = physics.view("ctrl")
    physics.step = step
    physics.flush()
    final = physics.batch.state.copy()

    model = mujoco.MjModel.from_xml_path(str(ASSETS / env.scene))
    assert mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION) == physics.batch.nstate
    raw = Batch(model, num_envs, nthread=threads)
    raw_ctrl = raw.bind("ctrl")
    datas = [mujoco.MjData(model) for _ in range(num_envs)]
    mj_step, set_state, full = mujoco.mj_step, mujoco.mj_setState, mujoco.mjtState.mjSTATE_INTEGRATION
    substeps = env.substeps

    def vector(ks):
        for k in ks:
            env.step(acts[k])

    def raw_batch(ks):
        for k in ks:
            raw.state[:] = states[k]
            raw_ctrl[:] = ctrls[k]
            raw.step(nstep=substeps)

    def raw_loop(ks):
        for k in ks:
            for d, si, ci in zip(datas, states[k], ctrls[k]):
                set_state(model, d, si, full)
                d.ctrl[:] = ci
                mj_step(model, d, nstep=substeps)

    sides = {"vector": vector, "raw": raw_batch, **({"raw_loop": raw_loop} if loop else {})}
    chunks = [range(i, min(i + CHUNK, steps)) for i in range(0, steps, CHUNK)]
    best = {name: np.full(len(chunks), np.inf) for name in sides}
    for r in range(REPEATS):
        env.reset(seed=0)  # the same episode again: the vector env replays the recorded states
        order = list(sides) if r % 2 == 0 else list(sides)[::-1]
        for j, ks in enumerate(chunks):
            for name in order:
                t = time.perf_counter()
                sides[name](ks)
                best[name][j] = min(best[name][j], time.perf_counter() - t)
        physics.flush()
        if not np.array_equal(physics.batch.state, final):
            raise RuntimeError(f"{env_id}: the vector env did not replay its recorded episode; raw would "
                               "not be doing its physics")
    env.close()
    n = num_envs * steps
    return {name: n / float(b.sum()) for name, b in best.items()}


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
            per = 60 if quick else 150  # steps per repeat, within one 200-step episode (no autoreset)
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
