"""`hrirobust bench rigid`: the cost of a RIGID frontier on a task where the robot matters, and
whether the frontier ranks a robot that does nothing below the co-optimised one.

On the RIGID reacher case (`KW`: the 2-D assistive reacher with `dynamics="hold"`, where the robot
must carry the human), a co-optimised pair is trained first (not counted) and rolled out as the
canonical data; a robot that does nothing (zero actions) gets canonical data of its own with the
same synthetic human (the key features include the robot's pose, so its discriminator must know a
still robot). Both frontiers run the same schedule (Alg. 5) over one return range, the co-optimised
pair's (`range_from`: natural = its mean return, worst = the static robot's with that human).
Reported: `run_cpu_seconds`, the mean CPU seconds of one adversary run at the default budget
(`hrirobust.rigid.adversary.AdversaryConfig`: warm start from the synthetic human, 160 k PPO steps;
process time of the run: PPO, discriminator steps and the scoring rollouts, a batched run's share);
`curve_cpu_core_hours` = 54 x that (the thesis' 3 seeds x 6 lambdas x 3 rounds; the thesis spent
648 CPU-core-hours per curve); `robot_auc` and `static_robot_auc` (lower is more robust: the static
robot's must be higher), the two canonical returns (`robot_return`, `static_robot_return`). The
full run adds a `LONG_FACTOR`-times-budget curve of the co-optimised robot and `auc_agreement` =
1 - |robot_auc - auc_long|. One torch thread.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

NAME = "rigid"
DESCRIPTION = ("cost of one RIGID adversary run and of a 54-run frontier on the RIGID reacher case (the robot "
               "carries the human), and the frontiers of the co-optimised robot and of one that does nothing")
ENV_ID = "hrirobust/AssistiveReacher-v0"
KW = {"alpha_h": 0.5, "k_h": 1.0, "human_action_penalty": 0.5, "dynamics": "hold", "human_step": 0.03}
"""The RIGID reacher case: the robot must hold the human and carry it to the target it cannot see
(`dynamics="hold"`); the human can walk (0.03 m per unit action, at an effort cost c_p = 0.5) but
the co-optimised human leaves the carrying to the robot. A robot that does nothing earns clearly
less with the synthetic human than its co-optimised robot (pair of 500 k steps: -13.8 vs -33.7 per
40-step episode, success 0.63 vs 0.0), and a purely adversarial human can hurt the robot (lambda 0:
-57.9). With the default `carry` dynamics the human does the task alone and the robot does not
matter (-23.2 vs -22.7); with `human_step` 0.01 the human cannot hurt it (a lambda-0 adversary
left the robot's return at -17 against the canonical -20)."""
LONG_FACTOR = 3


def _pair(d: Path, steps: int) -> dict:
    import numpy as np

    from hrirobust.core.trajectories import save_pair_trajectories
    from hrirobust.envs.assistive import make_vec
    from hrirobust.rigid.adversary import episode_robot_returns
    from hrirobust.rl.pair_rollout import pair_rollout
    from hrirobust.rl.policies import save_policy
    from hrirobust.rl.ppo import PPOConfig, train_ppo

    env = make_vec(ENV_ID, 16, **KW)
    res = train_ppo(env, PPOConfig(total_steps=steps, num_envs=16, n_steps=40, epochs=10, minibatch_size=320,
                                   hidden=(64, 64), checkpoint_every=0), seed=0)
    env.close()
    save_policy(d / "pair", res.policies, ENV_ID)
    out = {}
    for name, robot in (("canonical", res.policies["robot"]), ("canonical-static", None)):
        trajs = pair_rollout(ENV_ID, robot, res.policies["human"], 40, np.random.default_rng(0), env_kwargs=KW,
                             deterministic=False)
        save_pair_trajectories(d / name, trajs)
        out[name] = (round(float(episode_robot_returns(trajs).mean()), 3), round(float(trajs.success.mean()), 3))
    return out


def run(quick: bool = False) -> dict:
    import numpy as np
    import torch

    from hrirobust.rigid.adversary import AdversaryConfig
    from hrirobust.rigid.frontier import FrontierConfig, load_frontier, run_frontier

    torch.set_num_threads(1)
    sched = dict(rounds=1, per_round=3, seeds=1) if quick else dict(rounds=2, per_round=4, seeds=1)
    out: dict = {"env": ENV_ID, "env_kwargs": KW, **sched}
    with tempfile.TemporaryDirectory(prefix="bench-rigid-") as tmp:
        d = Path(tmp)
        t = time.perf_counter()
        canon = _pair(d, 300_000 if quick else 500_000)
        out["pair_wall_s"] = round(time.perf_counter() - t, 1)
        out["robot_return"], out["robot_success"] = canon["canonical"]
        out["static_robot_return"], out["static_robot_success"] = canon["canonical-static"]
        base = dataclasses.replace(AdversaryConfig(), range_from=str(d / "canonical"))
        out["run_steps"] = base.ppo.total_steps
        curves = [("robot", "pair", "canonical", 1), ("static_robot", "static", "canonical-static", 1)]
        if not quick:
            curves.append(("long", "pair", "canonical", LONG_FACTOR))
        for name, robot, canonical, factor in curves:
            adv = dataclasses.replace(base, ppo=dataclasses.replace(base.ppo, total_steps=base.ppo.total_steps * factor))
            cfg = FrontierConfig(adversary=adv, videos=False, **sched)
            t, c = time.perf_counter(), time.process_time()
            spec = robot if robot == "static" else str(d / robot)
            res = run_frontier(spec, str(d / "pair"), str(d / canonical), cfg, d / f"frontier-{name}")
            fr = load_frontier(d / f"frontier-{name}")
            rows = fr["rows"]
            out["return_range"] = fr["meta"].get("return_range")
            out[f"{name}_wall_s"] = round(time.perf_counter() - t, 1)
            out[f"{name}_cpu_s"] = round(time.process_time() - c, 1)
            out[f"{name}_run_cpu_s"] = round(float(np.mean([float(r["cpu_s"]) for r in rows])), 2)
            out[f"{name}_auc" if name != "long" else "auc_long"] = res["auc"]
            out[f"{name}_max_naturalness"] = round(max(float(r["naturalness"]) for r in rows), 3)
            out[f"{name}_points"] = [(round(r["lambda"], 6), r["naturalness"], r["adversarialness"]) for r in rows]
    out["run_cpu_seconds"] = out["robot_run_cpu_s"]
    out["curve_cpu_core_hours"] = round(54 * out["run_cpu_seconds"] / 3600, 3)
    out["static_above_robot"] = bool(out["static_robot_auc"] > out["robot_auc"])
    if not quick:
        out["auc_agreement"] = round(1 - abs(out["robot_auc"] - out["auc_long"]), 3)
    out["goal_core_hours"] = 2.0
    out["goal_met"] = bool(out["curve_cpu_core_hours"] <= 2.0 and out["static_above_robot"])
    return out
