"""Benchmark: reward-fit's batched schedule against the thesis' fitting loop, same data, same process.

Data: the L-size Reacher set (324 training trajectories, 52,326 pairs; 60 + 60 held out) made by
the real pipeline (epsilon-greedy rollouts of an expert in hrirobust/Reacher-v0, oracle labels).
The expert is the policy artifact named by $HRIROBUST_BENCH_EXPERT when set, else the scripted
Jacobian-transpose PD controller `hrirobust.prefs.scripted.ReacherPD` (no RL needed).

Runs, all on one torch (and BLAS) thread, same net shape, lr, weight decay, patience:

* thesis loop, as published — the papers' `learn_reward` (autograd, one `torch.optim.Adam` step
  per pair, pairs reshuffled every epoch, raw inputs; `reward-fit --schedule thesis`'s reference
  path). It is timed for $HRIROBUST_BENCH_THESIS_EPOCHS epochs (default 2; 0: to early
  stopping); its epochs to early stopping and its test accuracy come from the same loop run to
  the end by reward-fit's NumPy engine (which follows it step by step, see
  tests/test_reward_fit_thesis.py), so its wall time is per-epoch time x those epochs unless it
  ran to the end.
* thesis loop, NumPy engine — `reward-fit --schedule thesis` as shipped, to early stopping.
* batched — `reward-fit`'s default (16 steps per epoch, standardised inputs), to early stopping.
* imitation's settings — imitation's `BasicRewardTrainer` (preference comparisons) cannot be
  installed beside gymnasium 1.x (imitation 1.0.1 pins gymnasium~=0.29 and
  stable-baselines3~=2.2.1), so its loss and optimiser settings are re-run here: Bradley-Terry
  cross-entropy, Adam lr 1e-3, minibatches of 32 pairs, no weight decay (standardised inputs,
  as its RunningNorm input layer), to early stopping.
* accumulate — the batched schedule with per-pair forward/backward passes accumulated into each
  step (the same optimisation path as batched; what earlier versions of this benchmark called
  "per-pair Algorithm 1"), timed for the same epochs as the published loop and scaled to the
  batched fit's epochs.

--quick: the M-size set (7,140 pairs), every run capped at 5 epochs, the published loop and
accumulate timed for 1 epoch.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

NAME = "reward-fit"
DESCRIPTION = ("Bradley-Terry fit on the L Reacher set (52,326 pairs): batched schedule vs the thesis' "
               "one-step-per-pair loop (as published and NumPy engine) and the accumulating variant")


def _expert():
    path = os.environ.get("HRIROBUST_BENCH_EXPERT")
    if path:
        from hrirobust.rl.policies import load_policy

        return load_policy(path, what="$HRIROBUST_BENCH_EXPERT"), f"policy {path}"
    from hrirobust.prefs.scripted import ReacherPD

    return ReacherPD(), "scripted ReacherPD"


def _timed_epochs(quick: bool) -> int:
    raw = os.environ.get("HRIROBUST_BENCH_THESIS_EPOCHS", "1" if quick else "2")
    try:
        n = int(raw)
    except ValueError:
        from hrirobust.core.errors import UsageError

        raise UsageError(f"$HRIROBUST_BENCH_THESIS_EPOCHS={raw!r}: give a whole number (0: to early stopping)") from None
    return max(n, 0)


def run(quick: bool = False) -> dict:
    import time

    from hrirobust.prefs.generate import GenerateConfig, generate
    from hrirobust.reward.fit import FitConfig, fit_bradley_terry

    expert, expert_name = _expert()
    timed = _timed_epochs(quick)
    t0 = time.perf_counter()
    ds = generate([expert], GenerateConfig(size="M" if quick else "L"), np.random.default_rng(0))
    gen_seconds = time.perf_counter() - t0
    cols = np.arange(ds.trajectories.features.shape[2])
    base = FitConfig(max_epochs=5 if quick else 100)  # threads = 1 for every run
    thesis_cfg = dataclasses.replace(base, schedule="thesis")  # inputs auto -> raw, as published
    cpu: dict[str, float] = {}

    def fit(name, cfg, **kw):
        c0 = time.process_time()
        res = fit_bradley_terry(ds, cols, cfg, **kw)
        cpu[name] = time.process_time() - c0
        return res

    fast = fit("batched", base)
    thesis = fit("thesis_numpy", thesis_cfg)
    imit = fit("imitation", dataclasses.replace(base, batch_pairs=32, lr=1e-3, weight_decay=0.0))
    if timed == 0:
        published = fit("thesis_loop", thesis_cfg, reference=True)
        published_epochs, published_s = published.epochs, published.seconds
        published_acc = published.metrics["test/accuracy"]
    else:
        part = fit("thesis_loop", thesis_cfg, reference=True, epochs=min(timed, thesis.epochs))
        published_epochs = thesis.epochs
        published_s = part.seconds / part.epochs * thesis.epochs
        cpu["thesis_loop"] *= thesis.epochs / part.epochs
        published_acc = thesis.metrics["test/accuracy"]
    acc_epochs = min(timed or fast.epochs, fast.epochs)
    acc = fit("accumulate", dataclasses.replace(base, schedule="accumulate"), epochs=acc_epochs)
    acc_s = acc.seconds / acc.epochs * fast.epochs
    cpu["accumulate"] *= fast.epochs / acc.epochs
    r = lambda v, n=4: round(float(v), n)  # noqa: E731
    return {
        "expert": expert_name,
        "train_pairs": len(ds.splits["train"]),
        "test_pairs": len(ds.splits["test"]),
        "speedup_vs_thesis_loop": r(published_s / fast.seconds, 1),
        "test_accuracy": r(fast.metrics["test/accuracy"]),
        "thesis_loop_test_accuracy": r(published_acc),
        "thesis_loop_accuracy_from": "published loop" if timed == 0 else "numpy engine (same loop)",
        "seconds": r(fast.seconds, 2),
        "epochs": fast.epochs,
        "batch_pairs": fast.metrics["batch_pairs"],
        "thesis_loop_seconds": r(published_s, 1),
        "thesis_loop_epochs": published_epochs,
        "thesis_loop_timed_epochs": timed or published_epochs,
        "thesis_loop_seconds_per_epoch": r(published_s / published_epochs, 2),
        "thesis_numpy_seconds": r(thesis.seconds, 1),
        "thesis_numpy_epochs": thesis.epochs,
        "thesis_numpy_test_accuracy": r(thesis.metrics["test/accuracy"]),
        "speedup_vs_thesis_numpy": r(thesis.seconds / fast.seconds, 1),
        "speedup_thesis_numpy_vs_published": r(published_s / thesis.seconds, 1),
        "imitation_seconds": r(imit.seconds, 1),
        "imitation_epochs": imit.epochs,
        "imitation_test_accuracy": r(imit.metrics["test/accuracy"]),
        "accumulate_seconds": r(acc_s, 1),
        "accumulate_timed_epochs": acc.epochs,
        "accumulate_test_accuracy": r(acc.metrics["test/accuracy"]) if acc.epochs == fast.epochs else None,
        "speedup_vs_accumulate": r(acc_s / fast.seconds, 1),
        **{f"cpu_seconds/{k}": r(v, 1) for k, v in cpu.items()},
        "cpu_speedup_vs_thesis_loop": r(cpu["thesis_loop"] / cpu["batched"], 1),
        "data_seconds": r(gen_seconds, 2),
        "torch_threads": base.threads,
    }
