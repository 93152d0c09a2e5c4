"""Per-seed values of a PALM recipe's run and a linear read-out of the hidden parameter.

    .venv/bin/python docs/scripts/palm_seeds.py runs/palm-reacher            # reacher: alpha_H
    .venv/bin/python docs/scripts/palm_seeds.py runs/palm-itch itch_s,c_p    # itch: parameters named

One line per method: the normalised reward in and out of distribution for seeds 0, 1, 2 (success
in brackets), and the R^2 of a least-squares read-out of the hidden parameter ((cos, sin) of
alpha_H, or the parameters named) from each training human's mean latent, in-sample on the
training humans and applied unchanged to the held-out humans (negative: worse than their mean),
mean ± std over seeds (docs/palm.md).
"""

import json
import os
import sys

import numpy as np

LABELS = ["palm", "palm+adapt", "palm-no-pred", "palm-no-kl", "palm-frozen", "rma-param",
          "rma-onehot", "mlp", "rnn", "lili", "rili"]


def _load(path):
    return json.load(open(path)) if os.path.exists(path) else None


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
    for label in LABELS:
        parts = []
        for split in ("id", "ood"):
            runs = [_load(f"{root}/eval/{label}-s{s}-{split}.json") for s in range(3)]
            runs = [r["summary"] for r in runs if r]
            if runs:
                parts.append(f"{split} " + " / ".join(f"{r['normalised_mean']:.2f}" for r in runs)
                             + " (success " + " / ".join(f"{r['success']:.2f}" for r in runs) + ")")
        r2, r2_test = [], []
        for s in range(3):
            train = _load(f"{root}/eval/{label}-s{s}-id.json")
            test = _load(f"{root}/eval/{label}-s{s}-ood.json")
            if not train or not train["members"][0].get("latents"):
                continue
            x, y = _xy(train, param)
            a = np.c_[x, np.ones(len(x))]
            w = np.linalg.lstsq(a, y, rcond=None)[0]
            r2.append(_r2(a @ w, y))
            if test:
                xt, yt = _xy(test, param)
                r2_test.append(_r2(np.c_[xt, np.ones(len(xt))] @ w, yt))
        tail = (f" | read-out R^2 train {np.mean(r2):.2f} ± {np.std(r2):.2f}, "
                f"held-out humans {np.mean(r2_test):.2f} ± {np.std(r2_test):.2f}") if r2 else ""
        if parts:
            print(label.ljust(13), " | ".join(parts) + tail)


if __name__ == "__main__":
    main(*sys.argv[1:3])
