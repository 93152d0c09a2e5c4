"""Per-seed values of a PALM recipe's run and a linear read-out of the hidden parameter.

    .venv/bin/python docs/scripts/palm_seeds.py runs/palm-reacher            # reacher: alpha_H
    .venv/bin/python docs/scripts/palm_seeds.py runs/palm-itch itch_s,c_p    # itch: parameters named

One line per method label (every palm-eval JSON in RUN/eval, in palm-table's order): the
normalised reward in and out of distribution per seed (success in brackets), and the R^2 of a
least-squares read-out of the hidden parameter ((cos, sin) of alpha_H, or the parameters named)
from each training human's mean latent, in-sample on the training humans and applied unchanged
to the held-out humans (negative: worse than their mean), mean ± std over seeds (docs/palm.md).
"""

import glob
import json
import sys

import numpy as np

from hrirobust.palm.report import ORDER


def _target(member, param):
    p = member["params"]
    if param == "alpha_h":
        return [np.cos(p["alpha_h"]), np.sin(p["alpha_h"])]
    return [member["c_p"] if k == "c_p" else p[k] for k in param.split(",")]


def _xy(run, param):
    x = np.array([np.mean(m["latents"], 0) for m in run["members"]])
    y = np.array([_target(m, param) for m in run["members"]], dtype=float)
    return x, y


def _r2(pred, y):
    return 1 - ((pred - y) ** 2).sum() / ((y - y.mean(0)) ** 2).sum()


def main(root, param="alpha_h"):
    runs: dict = {}  # label -> split ("id"/"ood") -> seed -> palm-eval document
    for path in sorted(glob.glob(f"{root}/eval/*.json")):
        d = json.load(open(path))
        split = "id" if d["split"] == "train" else "ood"
        runs.setdefault(d["label"], {}).setdefault(split, {})[d["seed"]] = d
    for label in sorted(runs, key=lambda k: (ORDER.index(k) if k in ORDER else len(ORDER), k)):
        parts = []
        for split in ("id", "ood"):
            docs = [runs[label][split][s]["summary"] for s in sorted(runs[label].get(split, {}))]
            if docs:
                parts.append(f"{split} " + " / ".join(f"{r['normalised_mean']:.2f}" for r in docs)
                             + " (success " + " / ".join(f"{r['success']:.2f}" for r in docs) + ")")
        r2, r2_test = [], []
        for seed, train in sorted(runs[label].get("id", {}).items()):
            if not train["members"][0].get("latents"):
                continue
            x, y = _xy(train, param)
            a = np.c_[x, np.ones(len(x))]
            w = np.linalg.lstsq(a, y, rcond=None)[0]
            r2.append(_r2(a @ w, y))
            test = runs[label].get("ood", {}).get(seed)
            if test:
                xt, yt = _xy(test, param)
                r2_test.append(_r2(np.c_[xt, np.ones(len(xt))] @ w, yt))
        tail = (f" | read-out R^2 train {np.mean(r2):.2f} ± {np.std(r2):.2f}, "
                f"held-out humans {np.mean(r2_test):.2f} ± {np.std(r2_test):.2f}") if r2_test else ""
        print(label.ljust(13), " | ".join(parts) + tail)


if __name__ == "__main__":
    main(*sys.argv[1:3])
