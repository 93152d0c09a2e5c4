"""Fig. 5.6's didactic run, in numbers: how well each c_KL's latents order the humans by alpha_H.

    .venv/bin/python docs/scripts/palm_didactic.py runs/palm-didactic

For each model of recipes/palm-didactic.yaml (eval/KEY-train.json and KEY-test.json, every human
having been trained on), the R^2 of a least-squares read-out of (cos alpha_H, sin alpha_H) from each
human's mean latent (in-sample, all humans), and the latents' spread (mean std of mu over humans).
"""

import glob
import json
import sys
from pathlib import Path

import numpy as np


def main(run: str) -> None:
    for train in sorted(glob.glob(f"{run}/eval/*-train.json")):
        key = Path(train).name[: -len("-train.json")]
        members = []
        for split in ("train", "test"):
            members += json.loads(Path(f"{run}/eval/{key}-{split}.json").read_text())["members"]
        x = np.array([np.mean(m["latents"], 0) for m in members])
        y = np.array([[np.cos(m["params"]["alpha_h"]), np.sin(m["params"]["alpha_h"])] for m in members])
        a = np.c_[x, np.ones(len(x))]
        coef, *_ = np.linalg.lstsq(a, y, rcond=None)
        r2 = 1 - ((a @ coef - y) ** 2).sum() / ((y - y.mean(0)) ** 2).sum()
        print(f"{key}: humans {len(members)}, R^2 of (cos, sin) alpha_H {r2:.2f}, latent spread {x.std(0).mean():.3f}")


if __name__ == "__main__":
    main(sys.argv[1])
