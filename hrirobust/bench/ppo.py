"""`hrirobust bench ppo`: our batched PPO against stable-baselines3's PPO on Reacher, same run.

Both train on `hrirobust/Reacher-v0` with the same hyperparameters (`BENCH_CONFIG`: envs, rollout
length, epochs, minibatch, gamma, GAE lambda, clip range, learning rate with linear decay, value
and entropy weights, gradient clipping, network sizes, observation and reward normalisation,
one torch thread for acting) and the same number of env steps. SB3 runs on a `DummyVecEnv` of
the single gymnasium env under `VecNormalize`, with one torch thread (its fastest here: its
default of one per core is slower); ours on the batched `ReacherVecEnv`, whose physics is
MuJoCo's batch API on one C thread per free core (`free_cores`, measured when the run starts),
and its minibatch updates on one torch thread (`bench_threads` says why).

Every training runs in a child process of its own (a fresh interpreter: no import, thread pool
or allocator state carried from one side to the other), under `OMP_WAIT_POLICY=PASSIVE` unless
the caller set it (`CHILD_ENV`), and times itself, wall and CPU (the child's, all its threads),
after its imports and setup. Three conditions, each side once in each, the order alternating:

* default: the thread counts above (`speedup`, `speedup_cpu`, and the return check);
* 1thread: both on one thread (SB3 one torch thread; ours physics 1 / update 1): `speedup_1thread`;
* contended: a busy process (a Python spin loop, pinned to one usable core where affinity
  allows) started before both runs and stopped after them, so both train while it holds a core;
  ours picks its threads from the cores free then, as in default: `speedup_contended`.

$HRIROBUST_PHYSICS_THREADS and $HRIROBUST_BENCH_THREADS override our physics and update threads
in default and contended. Each default run's final policy is evaluated deterministically on the
same seeded episodes. `speedup*` are ratios of env steps per wall second, `*_cpu` of CPU
seconds. stable-baselines3 is a dev/bench dependency only: the library never imports it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

NAME = "ppo"
DESCRIPTION = "our batched PPO vs stable-baselines3 PPO on hrirobust/Reacher-v0, equal steps and hyperparameters"
ENV_ID = "hrirobust/Reacher-v0"
CHILD_ENV = {"OMP_WAIT_POLICY": "PASSIVE"}
"""Set in each training's process where the caller has not set them: OpenMP's threads (torch's)
sleep when out of work instead of spinning for a while first (libgomp spins ~0.3 M iterations by
default), so an idle torch pool takes no CPU from the physics threads or another process."""
CONDITIONS = ("default", "1thread", "contended")


def bench_config(quick: bool):
    """policy-train's Reacher preset, with fewer steps."""
    from hrirobust.rl.ppo import PPOConfig
    from hrirobust.rl.train import ENV_PRESETS

    preset = {**ENV_PRESETS["ppo"][ENV_ID], "total_steps": 16_384 if quick else 262_144}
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


def bench_threads(free: int | None = None) -> tuple[int, int]:
    """(physics threads, update threads) of our run, unless $HRIROBUST_PHYSICS_THREADS /
    $HRIROBUST_BENCH_THREADS say otherwise: physics on one thread per free core (`free`, else
    `hrirobust.core.device.free_cores()` now), updates on one thread.

    MuJoCo's batch pool sleeps between calls (measured: ~0.1 ms of CPU per idle gap), so a
    physics thread costs nothing while the update runs. A torch update of minibatch 512 on the
    (64, 64) MLPs is a few dozen ops of ~10-100 us: a second torch thread gained ~20% of update
    wall time only while its OpenMP thread spun between ops (+60% update CPU), and with
    OMP_WAIT_POLICY=PASSIVE (no spinning) it was 2.5x slower than one thread, waking per op.
    Spinning threads are also what collapses under contention (a busy core made our update
    20-35x slower on two spinning threads, 2x slower on two passive ones). So the updates take one
    thread."""
    from hrirobust.core.device import free_cores
    from hrirobust.core.errors import UsageError

    out = []
    for var, default in (("HRIROBUST_PHYSICS_THREADS", None), ("HRIROBUST_BENCH_THREADS", 1)):
        raw = os.environ.get(var)
        if raw is None or raw == "":
            out.append(default if default is not None else (free if free is not None else free_cores()))
            continue
        if not raw.isdigit() or int(raw) < 1:
            raise UsageError(f"{var}={raw!r}: give a whole number of threads >= 1")
        out.append(int(raw))
    return out[0], out[1]


def _warm_torch() -> None:
    """What a first optimiser step imports (torch.optim's first Adam pulls in torch._dynamo,
    ~1.5 s), outside the timer, as SB3's constructor does for its side."""
    import torch

    torch.optim.Adam([torch.zeros(1, requires_grad=True)], fused=True)


def _train_ours(cfg, seed: int, physics: int, update: int):
    from hrirobust.rl.ppo import train_ppo
    from hrirobust.rl.vec import make_vec_env

    _warm_torch()
    cfg = dataclasses.replace(cfg, update_threads=update)
    env = make_vec_env(ENV_ID, cfg.num_envs, physics_threads=physics)
    t0, c0 = time.perf_counter(), time.process_time()
    res = train_ppo(env, cfg, seed)
    env.close()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return res.policies["agent"], wall, cpu, res.global_step


def _side(spec: dict) -> dict:
    """One training (in a child process): `spec` = {side, condition, quick, eval_episodes}."""
    import torch

    from hrirobust.core.device import free_cores

    torch.set_num_threads(1)  # both sides act on one thread; ours raises it for updates if told to
    cfg = bench_config(spec["quick"])
    row: dict = {}
    if spec["side"] == "sb3":
        pol, wall, cpu, steps = _train_sb3(cfg, 0)
    else:
        free = free_cores()
        physics, update = (1, 1) if spec["condition"] == "1thread" else bench_threads(free)
        from hrirobust.rl import ppo_fast

        pol, wall, cpu, steps = _train_ours(cfg, 0, physics, update)
        row.update(free_cores=free, physics_threads=physics, update_threads=update,
                   fast_update=ppo_fast.applies(pol, dataclasses.replace(cfg, update_threads=update)))
    row.update(wall_s=wall, cpu_s=cpu, env_steps=steps)
    return with_evaluation(row, pol, ENV_ID, spec["eval_episodes"])


def speedups(results: dict, conditions) -> dict:
    """{key: ours' steps per wall second over SB3's, key_cpu: SB3's CPU seconds over ours} for each
    (condition, key) of `conditions`, from `results[side, condition]` rows. CPU seconds are less
    sensitive than wall seconds to other jobs on a shared machine."""
    out = {}
    for cond, key in conditions:
        ours, sb3 = results["ours", cond], results["sb3", cond]
        out[key] = round((ours["env_steps"] / ours["wall_s"]) / (sb3["env_steps"] / sb3["wall_s"]), 2)
        out[f"{key}_cpu"] = round(sb3["cpu_s"] / ours["cpu_s"], 2)
    return out


def with_evaluation(row: dict, pol, env_id: str, episodes: int) -> dict:
    """`row` with the returns and successes of `episodes` evaluation episodes of `pol` (seeded
    alike for every side of a bench)."""
    if episodes:
        from hrirobust.rl.rollout import rollout

        trajs = rollout(pol, env_id, episodes, np.random.default_rng(12345))
        row.update(returns=[float(x) for x in trajs.returns], success=[float(x) for x in trajs.success])
    return row


def _child_main() -> None:
    """Entry point of a training's child process: argv = [spec JSON, result path]."""
    spec, out = json.loads(sys.argv[1]), Path(sys.argv[2])
    out.write_text(json.dumps(_side(spec)))


def _run_child(spec: dict, module: str = __name__) -> dict:
    """`_side(spec)` of bench module `module` (this one by default; `bench sac` runs its own) in a
    fresh interpreter that imports this checkout's hrirobust, under `CHILD_ENV`."""
    import hrirobust

    env = dict(os.environ)
    for k, v in CHILD_ENV.items():
        env.setdefault(k, v)
    root = str(Path(hrirobust.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    with tempfile.TemporaryDirectory(prefix="hrirobust-bench-ppo-") as tmp:
        env["TMPDIR"] = tmp  # SB3's learn() leaves a log folder in the temporary directory: this one
        out = Path(tmp) / "result.json"
        proc = subprocess.run([sys.executable, "-c", f"from {module} import _child_main; _child_main()",
                               json.dumps(spec), str(out)], env=env, stdin=subprocess.DEVNULL,
                              capture_output=True, text=True)
        if proc.returncode != 0 or not out.exists():
            tail = "\n".join((proc.stderr or "").strip().splitlines()[-5:])
            raise RuntimeError(f"bench {module.rsplit('.', 1)[-1]}: the {spec['side']} training ({spec['condition']}) exited "
                               f"{proc.returncode}: {tail}")
        return json.loads(out.read_text())


@contextlib.contextmanager
def busy_core():
    """A busy process for the block's duration: a Python spin loop in a child, pinned to the last
    usable core where the platform has affinity. Yields that core (None when not pinned)."""
    from hrirobust.core.device import usable_cores

    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    core = None
    try:
        if hasattr(os, "sched_setaffinity"):
            core = usable_cores()[-1]
            try:
                os.sched_setaffinity(proc.pid, {core})
            except OSError:
                core = None
        time.sleep(0.3)  # running before anything is measured
        yield core
    finally:
        proc.kill()
        proc.wait()


def run(quick: bool = False) -> dict:
    from hrirobust.core.device import free_cores, load_average

    cfg = bench_config(quick)
    n_eval = 20 if quick else 100
    load, free = load_average(), free_cores()
    physics, update = bench_threads(free)
    out: dict = {"env": ENV_ID, "steps": cfg.total_steps, "num_envs": cfg.num_envs, "n_steps": cfg.n_steps,
                 "epochs": cfg.epochs, "minibatch_size": cfg.minibatch_size, "eval_episodes": n_eval,
                 "load_at_start": None if load is None else round(load, 2), "free_cores": free,
                 "ours_physics_threads": physics, "ours_update_threads": update, "torch_threads": 1,
                 "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY") or CHILD_ENV["OMP_WAIT_POLICY"]}
    results: dict[tuple[str, str], dict] = {}
    for i, cond in enumerate(CONDITIONS):
        sides = ("sb3", "ours") if i % 2 == 0 else ("ours", "sb3")  # alternate who goes first
        with busy_core() if cond == "contended" else contextlib.nullcontext() as core:
            for side in sides:
                spec = {"side": side, "condition": cond, "quick": quick,
                        "eval_episodes": n_eval if cond == "default" else 0}
                results[side, cond] = _run_child(spec)
        if cond == "contended":
            out["contended_core"] = core
    for name in ("ours", "sb3"):
        r = results[name, "default"]
        ret, succ = np.array(r["returns"]), np.array(r["success"])
        out[f"{name}_wall_s"] = round(r["wall_s"], 2)
        out[f"{name}_cpu_s"] = round(r["cpu_s"], 2)
        out[f"{name}_env_steps"] = r["env_steps"]
        out[f"{name}_steps_per_s"] = round(r["env_steps"] / r["wall_s"], 1)
        out[f"{name}_return"] = round(float(ret.mean()), 3)
        out[f"{name}_return_std"] = round(float(ret.std()), 3)
        out[f"{name}_success"] = round(float(succ.mean()), 3)
    out["ours_free_cores"] = results["ours", "default"]["free_cores"]  # when its own run started
    out["ours_physics_threads"] = results["ours", "default"]["physics_threads"]  # as its child chose them
    out["ours_update_threads"] = results["ours", "default"]["update_threads"]
    out["ours_fast_update"] = results["ours", "default"]["fast_update"]  # it took ppo_fast's closed-form step
    for cond in ("1thread", "contended"):
        for name in ("ours", "sb3"):
            out[f"{name}_{cond}_wall_s"] = round(results[name, cond]["wall_s"], 2)
            out[f"{name}_{cond}_cpu_s"] = round(results[name, cond]["cpu_s"], 2)
    out["ours_contended_free_cores"] = results["ours", "contended"]["free_cores"]
    out["ours_contended_physics_threads"] = results["ours", "contended"]["physics_threads"]
    out["ours_contended_update_threads"] = results["ours", "contended"]["update_threads"]
    out.update(speedups(results, (("default", "speedup"), ("1thread", "speedup_1thread"),
                                  ("contended", "speedup_contended"))))
    out["return_ok"] = bool(out["ours_return"] >= out["sb3_return"] - out["sb3_return_std"])
    out["config"] = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("checkpoint_every",)}
    return out
