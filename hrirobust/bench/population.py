"""`hrirobust bench population`: K = 12 itch members co-optimised batched vs one member per process.

Both sides are `human-cooptimize` (`hrirobust.humans.cooptimize.cooptimize`) on the same 12-member
spec of the itch task (three members in each arm portion, line itch, c_p = 3: the 48-member
population's layout at a quarter of its size) with the 48-member run's member settings (16 envs,
200-step rollouts, minibatch 512, 64 x 64 networks, log-std ceiling -1.5; from scratch, no base
pair), the same steps and 16 evaluation episodes each way, `--jobs 2` (both cores):

* `batched`: the default, two worker processes each training a group of six members with
  population-batched PPO (`hrirobust.rl.population`);
* `per_member` (the peer, the path before batching): `--batch-members 1`, twelve jobs of one
  member each on the same two worker processes.

Reported: wall and CPU seconds of each side (CPU: this process plus its reaped workers),
`batched_speedup` (wall) and `batched_speedup_cpu`, `members_per_hour` of the batched side, and
`max_weight_diff`, the largest difference between the two populations' weights (each member's
batched run is its run alone, so ~0). Torch and physics on one thread per worker.
"""

from __future__ import annotations

import resource
import tempfile
import time
from pathlib import Path

NAME = "population"
DESCRIPTION = ("12 itch members co-optimised with population-batched PPO vs one member per process, "
               "--jobs 2 both ways")
SPEC = """# bench population: 3 members in each arm portion, line itch, c_p = 3
env: hrirobust/ItchScratching-v0
env_kwargs: {max_episode_steps: 200}
penalties: [3.0]
seeds: [0]
itch: {mode: line, per_region: 3, regions: [q1, q2, q3, q4]}
splits: {train: [q1, q2, q3], test: [q4]}
"""
MEMBERS = 12
STEPS_QUICK, STEPS_FULL = 6_400, 121_600


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run(quick: bool = False) -> dict:
    import dataclasses

    from hrirobust.humans.cooptimize import CooptimizeConfig, cooptimize
    from hrirobust.humans.population import load_population
    from hrirobust.rl.ppo import PPOConfig

    steps = STEPS_QUICK if quick else STEPS_FULL
    ppo = PPOConfig(total_steps=steps, num_envs=16, n_steps=200, epochs=10, minibatch_size=512, hidden=(64, 64),
                    max_log_std_start=-1.5, max_log_std=-1.5, checkpoint_every=0)
    out: dict = {"members": MEMBERS, "steps_per_member": steps, "jobs": 2}
    with tempfile.TemporaryDirectory(prefix="bench-population-") as tmp:
        d = Path(tmp)
        (d / "pop.yaml").write_text(SPEC)
        base = CooptimizeConfig(population=str(d / "pop.yaml"), ppo=ppo, eval_episodes=16, jobs=2)
        for side, cfg in (("per_member", dataclasses.replace(base, batch_members=1)), ("batched", base)):
            t, c = time.perf_counter(), _cpu_s()
            cooptimize(cfg, d / side)
            out[f"{side}_wall_s"] = round(time.perf_counter() - t, 2)
            out[f"{side}_cpu_s"] = round(_cpu_s() - c, 2)
        a, _ = load_population(d / "per_member")
        b, _ = load_population(d / "batched")
        diff = 0.0
        for x, y in zip(a, b):
            for agent in ("robot", "human"):
                sx, sy = x[agent].state_dict(), y[agent].state_dict()
                diff = max(diff, max(float((sx[k].double() - sy[k].double()).abs().max()) for k in sx))
        out["max_weight_diff"] = diff
        out["batched_eval_success"] = round(sum(m["metrics"]["eval_success"] for m in b) / len(b), 3)
        out["per_member_eval_success"] = round(sum(m["metrics"]["eval_success"] for m in a) / len(a), 3)
    out["batched_speedup"] = round(out["per_member_wall_s"] / out["batched_wall_s"], 2)
    out["batched_speedup_cpu"] = round(out["per_member_cpu_s"] / out["batched_cpu_s"], 2)
    out["members_per_hour"] = round(MEMBERS * 3600 / out["batched_wall_s"], 1)
    out["goal_batched_speedup"] = 4.0
    return out
