"""How much each member's human moves: mean |a_H| and ||a_H||^2 over 16 paired episodes.

    .venv/bin/python docs/scripts/human_activity.py runs/cp5-pop

One JSON line per member (c_p, the activity with mean and with sampled actions, success), as in
docs/assistive.md's c_p table.
"""

import json
import sys

import numpy as np

from hrirobust.humans.population import load_member, load_population
from hrirobust.rl.pair_rollout import pair_rollout


def main(pop: str) -> None:
    members, _ = load_population(pop)
    for m in members:
        mm = load_member(pop, m["name"])
        row = {"member": m["name"], "c_p": m["c_p"]}
        for deterministic, key in ((True, "mean"), (False, "sampled")):
            t = pair_rollout(mm["env_id"], mm["robot"], mm["human"], 16, np.random.default_rng(0),
                             env_kwargs=mm["env_kwargs"], deterministic=deterministic)
            a = t.human_actions[t.mask]  # (steps, act_dim), real steps only
            row[f"abs_aH_{key}"] = round(float(np.abs(a).mean()), 4)
            row[f"sq_aH_{key}"] = round(float((a ** 2).sum(-1).mean()), 4)
            row[f"success_{key}"] = round(float(t.success.mean()), 3)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
