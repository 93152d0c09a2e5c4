"""Batched gradient-MPC planning speed (trajectories per second) and one `ird-propose` step.

Plans batches of 1, 500 and 32,000 (weights, environment) problems (500 particles x 64
candidates is the proposal step's load) with the compiled planner, and batches of 1 and 500
with eager torch, its peer, in the same run; then times one full proposal step (belief from a
one-design history, 500 x 64 information gain). Thesis figures (JAX, 4 vCPUs): 2.57
trajectories/s one at a time, 157.72 batched, 4 minutes per proposal.
"""

from __future__ import annotations

import os
import time

import numpy as np

NAME = "planner"
DESCRIPTION = "driving MPC trajectories/s at batch 1, 500, 32000 (compiled vs eager) and one ird-propose step"


def _problems(n: int, rng: np.random.Generator):
    from hrirobust.envs.driving.distributions import M_DEVEL
    from hrirobust.ird.belief import WeightSpace

    return WeightSpace().full(WeightSpace().sample_prior(n, rng)), M_DEVEL.sample(n, rng)


def _rate(n: int, mode: str, rng: np.random.Generator) -> tuple[float, float, float]:
    """(trajectories per wall second, per CPU second of this process, seconds of the first
    call) planning n problems. CPU seconds are what the planner costs when the shared
    machine is busy with other work; wall seconds are what a user waits."""
    from hrirobust.ird.planner import PlannerConfig, plan_batch

    w, e = _problems(n, rng)
    cfg = PlannerConfig(compile=mode)
    t0 = time.perf_counter()
    plan_batch(w[:2], e[:2], cfg)  # compiles (or warms up) once
    first = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    plan_batch(w, e, cfg)
    return n / (time.perf_counter() - t0), n / max(time.process_time() - c0, 1e-9), first


def run(quick: bool = False) -> dict:
    import torch  # here, not at module level: `hrirobust --help` lists benches without torch

    from hrirobust.envs.driving import core
    from hrirobust.envs.driving.distributions import M_DEVEL
    from hrirobust.ird.history import Design, History
    from hrirobust.ird.loop import DesignConfig, propose
    from hrirobust.ird.planner import FeatureSumCache

    rng = np.random.default_rng(0)
    big = 4000 if quick else 32000
    out: dict = {"torch_threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
                 "load_average_1min": round(os.getloadavg()[0], 2)}
    r1, c1, compile_s = _rate(1, "on", rng)
    out["compile_seconds"] = round(compile_s, 1)
    out["traj_per_s_1"], out["traj_per_cpu_s_1"] = round(r1, 2), round(c1, 2)
    r, c, _ = _rate(500, "on", rng)
    out["traj_per_s_500"], out["traj_per_cpu_s_500"] = round(r, 1), round(c, 1)
    r, c, _ = _rate(big, "on", rng)
    out[f"traj_per_s_{big}"], out[f"traj_per_cpu_s_{big}"] = round(r, 1), round(c, 1)
    if quick:  # the keys the JSON contract names
        out["traj_per_s_32000"], out["traj_per_cpu_s_32000"] = out[f"traj_per_s_{big}"], out[f"traj_per_cpu_s_{big}"]
        out["note"] = f"quick: batch {big} stands in for 32000"
    r, c, _ = _rate(1, "off", rng)
    out["eager_traj_per_s_1"], out["eager_traj_per_cpu_s_1"] = round(r, 3), round(c, 3)
    out["speedup_1"] = round(out["traj_per_s_1"] / out["eager_traj_per_s_1"], 1)
    if not quick:
        r, c, _ = _rate(500, "off", rng)
        out["eager_traj_per_s_500"], out["eager_traj_per_cpu_s_500"] = round(r, 2), round(c, 2)
        out["speedup_500"] = round(out["traj_per_s_500"] / out["eager_traj_per_s_500"], 1)

    particles, candidates = (100, 16) if quick else (500, 64)
    cfg = DesignConfig(particles=particles, candidates=candidates)
    hist = History("joint", (Design(M_DEVEL.sample(1, rng)[0], dict(core.TRUE_WEIGHTS)),))
    t0, c0 = time.perf_counter(), time.process_time()
    propose(hist, "infogain", cfg, np.random.default_rng(1), FeatureSumCache(cfg.planner()))
    out["propose_seconds"] = round(time.perf_counter() - t0, 2)
    out["propose_cpu_seconds"] = round(time.process_time() - c0, 2)
    out["propose_load"] = f"{particles} particles x {candidates} candidates"
    out["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    out["thesis_traj_per_s_1"] = 2.57
    out["thesis_traj_per_s_500"] = 157.72
    out["thesis_propose_seconds"] = 240.0
    return out
