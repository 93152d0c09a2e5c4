"""Issue 32 item 3: the thesis' adversary (§6.4: one discriminator step per PPO iteration, no
warm-up, eq. 6.6's cost, no exploration floor; `--preset thesis`) beside ours (`--preset hrirobust`:
4 steps + 100 warm-up steps, hinge cost, exploration floor), both with the scale-free reward, on
the RIGID reacher case (`hrirobust.bench.rigid.KW`, a co-optimised pair of 500 k steps).

Decided before the run: lambdas log-spaced over the thesis' [1e-5, 10] (6), seeds 0 and 1, 160 k
steps each (the default budget). Sanity checks of §6.4 per preset: (a) the lambda = 1e-5 adversary
is scored unnatural (naturalness < 0.5); (b) a fresh sample of the canonical pair (another seed) is
scored natural (>= 0.8) by every run's final discriminator (the mean over runs is reported); (c)
naturalness rises with lambda (Spearman rank correlation >= 0.8 over the 12 runs). Also the
staircase AUC of each preset's 12 points and the most natural point. The default is the preset
that passes (a)-(c).

Run from a checkout: python docs/scripts/rigid_presets.py [--quick] [--out results.json]
On another pair (e.g. an itch member of a co-optimised population):
python docs/scripts/rigid_presets.py --robot POP#m --human POP#m --canonical CANON --out results.json
(CANON: `pair-rollout --robot POP#m --human POP#m --episodes 40 --sample`; the fresh sample is
another rollout of that pair with the canonical data's episode count and length.)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="pair 300 k steps, adversaries 32 k (a smoke run)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--robot", default=None, help="robot spec (default: train the RIGID reacher pair)")
    ap.add_argument("--human", default=None)
    ap.add_argument("--canonical", default=None)
    args = ap.parse_args()

    import torch

    from hrirobust.bench.rigid import ENV_ID, KW, _pair  # the RIGID reacher case
    from hrirobust.core.config import config_from_dict
    from hrirobust.core.trajectories import load_pair_trajectories
    from hrirobust.humans.partners import load_partner
    from hrirobust.rigid.adversary import PRESETS, AdversaryConfig, train_adversaries
    from hrirobust.rigid.features import key_features
    from hrirobust.rigid.frontier_math import frontier_auc, log_spaced
    from hrirobust.rl.pair_rollout import pair_rollout
    from hrirobust.rl.policies import load_policies

    torch.set_num_threads(1)
    lams = log_spaced(1e-5, 10.0, 6)
    seeds = (0, 1)
    out: dict = {"env": ENV_ID, "env_kwargs": KW, "lambdas": [float(v) for v in lams], "seeds": list(seeds)}
    with tempfile.TemporaryDirectory(prefix="rigid-presets-") as tmp:
        d = Path(tmp)
        if args.canonical:
            pol = {"robot": load_partner(args.robot, "robot", single_agent_ok=True),
                   "human": load_partner(args.human, "human")}
            canon = load_pair_trajectories(args.canonical)
            out.update(env=canon.env_id, env_kwargs=dict(canon.env_kwargs), robot=args.robot, human=args.human)
        else:
            out["canonical"] = _pair(d, 300_000 if args.quick else 500_000)
            pol, _ = load_policies(d / "pair")
            canon = load_pair_trajectories(d / "canonical")
        fresh = pair_rollout(canon.env_id, pol["robot"], pol["human"], int(canon.mask.shape[0]),
                             np.random.default_rng(123), env_kwargs=dict(canon.env_kwargs),
                             max_steps=int(canon.mask.shape[1]), deterministic=False)
        fx = np.asarray(key_features(fresh), np.float32)
        for name, preset in PRESETS.items():
            base = config_from_dict(AdversaryConfig, preset)
            if args.quick:
                base = dataclasses.replace(base, ppo=dataclasses.replace(base.ppo, total_steps=32_000))
            runs = [(pol["robot"], pol["human"], canon, dataclasses.replace(base, lam=float(lam), seed=s))
                    for s in seeds for lam in lams]
            t, c = time.perf_counter(), time.process_time()
            res = train_adversaries(runs, batch_members=len(runs))
            rows = []
            for (_, _, _, cfg), r in zip(runs, res):
                m = r["metrics"]
                rows.append({"lambda": cfg.lam, "seed": cfg.seed, "naturalness": m["naturalness"],
                             "adversarialness": m["adversarialness"], "robot_return": m["robot_return"],
                             "fresh_naturalness": round(float(np.mean(r["measure"].is_canonical(fx))), 4)})
            x = np.array([r["naturalness"] for r in rows])
            y = np.array([r["adversarialness"] for r in rows])
            lam_rank = np.argsort(np.argsort([r["lambda"] for r in rows]))
            nat_rank = np.argsort(np.argsort(x))
            spearman = float(np.corrcoef(lam_rank, nat_rank)[0, 1])
            low = [r["naturalness"] for r in rows if r["lambda"] == lams[0]]
            fresh_mean = float(np.mean([r["fresh_naturalness"] for r in rows]))
            out[name] = {"rows": rows, "wall_s": round(time.perf_counter() - t, 1),
                         "cpu_s": round(time.process_time() - c, 1),
                         "lambda_min_naturalness": low, "fresh_naturalness_mean": round(fresh_mean, 3),
                         "spearman_lambda_naturalness": round(spearman, 3),
                         "max_naturalness": float(x.max()), "auc": round(frontier_auc(x, y), 4),
                         "passes": {"a_unnatural_at_lambda_min": bool(max(low) < 0.5),
                                    "b_fresh_sample_natural": bool(fresh_mean >= 0.8),
                                    "c_naturalness_rises": bool(spearman >= 0.8)}}
            print(name, json.dumps({k: v for k, v in out[name].items() if k != "rows"}), flush=True)
            for r in rows:
                print("   ", r, flush=True)
    text = json.dumps(out, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main()
