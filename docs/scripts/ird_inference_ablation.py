"""Issue 31 item 2's ablation: information gain's final regret under rdb-cl's inference options.

Runs `ird-experiment --methods infogain` once per (design.inference, design.entropy) in
{resample-move, mcmc} x {exact, histogram}, in this one process (the planner compiles once), on
the same seeds (so the same initial environments, deployment sets, normalisers and designer
draws' streams), then prints a markdown table of the final relative regret and, for each
option, the paired difference over (seed, mode, the other option).

From a checkout:

    OMP_NUM_THREADS=1 nice -n 10 python docs/scripts/ird_inference_ablation.py --out runs/ird/ablation \
        --seeds 4 --iterations 5 --particles 48 --candidates 12 --deploy 60 \
        --set ratio_particles=2 --set ratio_deploy=10

Each configuration's artifact is `OUT/<inference>-<entropy>`; an interrupted run resumes
(ird-experiment's own resume) when started again with the same arguments.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import statistics
import sys
import time
from pathlib import Path

from hrirobust.cli.main import run

OPTIONS = list(itertools.product(("resample-move", "mcmc"), ("exact", "histogram")))
EXTRA = [("mcmc", "exact", "prior")]
"""Beside the 2 x 2: rdb-cl's MCMC with its chains started at prior draws instead of log w = 0
(which sits near the driving w*), to tell the inference from its starting point."""


def final_rows(out: Path) -> dict[tuple[str, int], dict]:
    """(mode, seed) -> the last iteration's row of results.csv."""
    last: dict[tuple[str, int], dict] = {}
    with open(out / "results.csv") as f:
        for r in csv.DictReader(f):
            key = (r["mode"], int(r["seed"]))
            if key not in last or int(r["iteration"]) > int(last[key]["iteration"]):
                last[key] = r
    return last


def sign_flip_p(d: list[float]) -> float:
    """One-sided paired sign-flip p of mean(d) < 0 (exact up to 16 pairs, 20,000 flips past)."""
    import numpy as np

    x = np.abs(np.asarray(d))
    if len(d) <= 16:
        signs = np.array(list(itertools.product((1, -1), repeat=len(d))))
    else:
        signs = np.random.default_rng(0).choice((1, -1), size=(20000, len(d)))
    return float(((signs * x).sum(1) <= sum(d) + 1e-12).mean())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--particles", type=int, default=64)
    ap.add_argument("--candidates", type=int, default=12)
    ap.add_argument("--deploy", type=int, default=100)
    ap.add_argument("--mode", default="both")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="further ird-experiment config settings (e.g. ratio_deploy=10)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    finals = {}
    for inference, ent, *init in OPTIONS + EXTRA:
        out = a.out / "-".join([inference, ent, *init])
        more = ["--set", f"design.mcmc_init={init[0]}"] if init else []
        t0 = time.time()
        if not (out / "results.csv").exists():
            code = run(["ird-experiment", "--methods", "infogain", "--mode", a.mode,
                        "--iterations", str(a.iterations), "--seeds", str(a.seeds), "--deploy", str(a.deploy),
                        "--particles", str(a.particles), "--candidates", str(a.candidates),
                        "--set", f"design.inference={inference}", "--set", f"design.entropy={ent}",
                        *more, *[x for kv in a.set for x in ("--set", kv)], "--out", str(out), "--format", "json"])
            if code:
                return code
        print(f"{out.name}: {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
        finals[(inference, ent, *init)] = final_rows(out)

    keys = sorted(next(iter(finals.values())))
    modes = sorted({m for m, _ in keys})
    print("| inference | entropy | " + " | ".join(f"{m}: samples (sd)" for m in modes)
          + " | all: samples | all: mean |")
    print("|---|---|" + "---|" * (len(modes) + 2))
    for opt in OPTIONS + EXTRA:
        cells = []
        for m in modes:
            v = [float(finals[opt][k]["regret_samples"]) for k in keys if k[0] == m]
            cells.append(f"{statistics.mean(v):.3f} ({statistics.stdev(v) if len(v) > 1 else math.nan:.3f})")
        s = [float(finals[opt][k]["regret_samples"]) for k in keys]
        mm = [float(finals[opt][k]["regret_mean"]) for k in keys]
        label = opt[0] + (f" (start: {opt[2]})" if len(opt) > 2 else "")
        print(f"| {label} | {opt[1]} | " + " | ".join(cells)
              + f" | {statistics.mean(s):.3f} | {statistics.mean(mm):.3f} |")
    print()
    print("| difference (paired over seed, mode and the other option) | metric | wins | mean diff | p (one-sided sign flip) |")
    print("|---|---|---|---|---|")
    for name, a_opt, b_opt in (("mcmc - resample-move", lambda e: ("mcmc", e), lambda e: ("resample-move", e)),
                               ("histogram - exact", lambda i: (i, "histogram"), lambda i: (i, "exact"))):
        others = ("exact", "histogram") if name.startswith("mcmc") else ("resample-move", "mcmc")
        for metric in ("regret_samples", "regret_mean"):
            d = [float(finals[a_opt(o)][k][metric]) - float(finals[b_opt(o)][k][metric])
                 for o in others for k in keys]
            # pairs over the other option are not independent of each other; p is only a guide
            p = sign_flip_p(d)
            wins = sum(x < 0 for x in d)
            print(f"| {name} | {metric} | {wins}/{len(d)} lower | {statistics.mean(d):+.3f} | {p:.3f} |")
    for metric in ("regret_samples", "regret_mean"):
        d = [float(finals["mcmc", "exact", "prior"][k][metric]) - float(finals["mcmc", "exact"][k][metric])
             for k in keys]
        print(f"| mcmc start prior - origin (exact) | {metric} | {sum(x < 0 for x in d)}/{len(d)} lower "
              f"| {statistics.mean(d):+.3f} | {sign_flip_p(d):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
