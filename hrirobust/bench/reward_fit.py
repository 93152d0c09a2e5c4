"""Benchmark: batched Bradley–Terry fit vs the thesis' per-pair Algorithm 1, same process.

Data: the L-size Reacher set (324 training trajectories, 52,326 pairs; 60 + 60 held out) made by
the real pipeline (epsilon-greedy rollouts of an expert in hrirobust/Reacher-v0, oracle labels).
The expert is the policy artifact named by $HRIROBUST_BENCH_EXPERT when set, else the scripted
Jacobian-transpose PD controller `hrirobust.prefs.scripted.ReacherPD` (no RL needed).

Both fits use the same net, initialisation, minibatches, optimiser and early stopping; the
baseline runs one forward per pair, so its gradients (and hence its epochs and accuracy) match
the batched fit up to float rounding. Torch runs on one thread for both: tiny per-pair ops
suffer most from thread hand-offs on a loaded 2-core machine, so this is the baseline's best
setting. --quick: the M-size set (7,140 pairs), both capped at 5 epochs.
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

NAME = "reward-fit"
DESCRIPTION = "Bradley-Terry fit on the L Reacher set (52,326 pairs): unique-trajectory batching vs per-pair Alg. 1"


def _expert():
    path = os.environ.get("HRIROBUST_BENCH_EXPERT")
    if path:
        from hrirobust.rl.policies import load_policy

        return load_policy(path, what="$HRIROBUST_BENCH_EXPERT"), f"policy {path}"
    from hrirobust.prefs.scripted import ReacherPD

    return ReacherPD(), "scripted ReacherPD"


def run(quick: bool = False) -> dict:
    from hrirobust.prefs.generate import GenerateConfig, generate
    from hrirobust.reward.fit import FitConfig, fit_bradley_terry

    expert, expert_name = _expert()
    t0 = time.perf_counter()
    ds = generate([expert], GenerateConfig(size="M" if quick else "L"), np.random.default_rng(0))
    gen_seconds = time.perf_counter() - t0
    cols = np.arange(ds.trajectories.features.shape[2])
    cfg = FitConfig(max_epochs=5 if quick else 100)
    fast = fit_bradley_terry(ds, cols, cfg)  # cfg.threads = 1 for both fits
    base = fit_bradley_terry(ds, cols, dataclasses.replace(cfg, max_epochs=fast.epochs), per_pair=True)
    return {
        "expert": expert_name,
        "train_pairs": len(ds.splits["train"]),
        "test_pairs": len(ds.splits["test"]),
        "batch_pairs": fast.metrics["batch_pairs"],
        "epochs": fast.epochs,
        "baseline_epochs": base.epochs,
        "seconds": round(fast.seconds, 3),
        "baseline_seconds": round(base.seconds, 3),
        "speedup": round(base.seconds / fast.seconds, 2),
        "test_accuracy": round(fast.metrics["test/accuracy"], 4),
        "baseline_test_accuracy": round(base.metrics["test/accuracy"], 4),
        "accuracy_gap": round(abs(fast.metrics["test/accuracy"] - base.metrics["test/accuracy"]), 4),
        "data_seconds": round(gen_seconds, 2),
        "torch_threads": cfg.threads,
    }
