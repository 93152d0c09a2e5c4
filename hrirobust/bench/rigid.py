"""`hrirobust bench rigid`: the cost of a RIGID frontier, and whether the cheap curve agrees with a
longer-budget one on the same robot.

On the 2-D assistive reacher, a co-optimised pair is trained first (not counted). Then the same
frontier schedule (Alg. 5) runs twice on that robot: at the default adversary budget
(`hrirobust.rigid.adversary.AdversaryConfig`: warm start from the synthetic human, 160 k PPO
steps, small networks, 16 batched envs) and at `LONG_FACTOR` times the steps. Reported:
`run_cpu_seconds`, the mean CPU seconds of one adversary run at the default budget (process time
of the run: PPO, discriminator steps and the scoring rollouts); `curve_cpu_core_hours` = 54 x that
(the thesis' 3 seeds x 6 lambdas x 3 rounds; the thesis spent 648 CPU-core-hours per curve);
`auc_cheap`, `auc_long` and `auc_agreement` = 1 - |auc_cheap - auc_long|. One torch thread.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

NAME = "rigid"
DESCRIPTION = ("cost of one RIGID adversary run and of a 54-run frontier on the assistive reacher, and the AUC "
               "agreement of the default-budget curve with a longer-budget one")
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


def _pair(d: Path, steps: int):
    import numpy as np

    from hrirobust.core.trajectories import save_pair_trajectories
    from hrirobust.envs.assistive import make_vec
    from hrirobust.rl.pair_rollout import pair_rollout
    from hrirobust.rl.policies import save_policy
    from hrirobust.rl.ppo import PPOConfig, train_ppo

    env = make_vec(ENV_ID, 16, **KW)
    res = train_ppo(env, PPOConfig(total_steps=steps, num_envs=16, n_steps=40, epochs=10, minibatch_size=320,
                                   hidden=(64, 64), checkpoint_every=0), seed=0)
    env.close()
    save_policy(d / "pair", res.policies, ENV_ID)
    trajs = pair_rollout(ENV_ID, res.policies["robot"], res.policies["human"], 40, np.random.default_rng(0),
                         env_kwargs=KW, deterministic=False)
    save_pair_trajectories(d / "canonical", trajs)


def run(quick: bool = False) -> dict:
    import numpy as np
    import torch

    from hrirobust.rigid.adversary import AdversaryConfig
    from hrirobust.rigid.frontier import FrontierConfig, load_frontier, run_frontier

    torch.set_num_threads(1)
    sched = dict(rounds=1, per_round=3, seeds=1) if quick else dict(rounds=2, per_round=4, seeds=1)
    out: dict = {"env": ENV_ID, **sched}
    with tempfile.TemporaryDirectory(prefix="bench-rigid-") as tmp:
        d = Path(tmp)
        t = time.perf_counter()
        _pair(d, 60_000 if quick else 200_000)
        out["pair_wall_s"] = round(time.perf_counter() - t, 1)
        base = AdversaryConfig()
        out["run_steps"] = base.ppo.total_steps
        curves = {}
        for name, factor in (("cheap", 1), ("long", LONG_FACTOR)):
            adv = dataclasses.replace(base, ppo=dataclasses.replace(base.ppo, total_steps=base.ppo.total_steps * factor))
            cfg = FrontierConfig(adversary=adv, videos=False, **sched)
            t, c = time.perf_counter(), time.process_time()
            res = run_frontier(str(d / "pair"), str(d / "pair"), str(d / "canonical"), cfg, d / f"frontier-{name}")
            rows = load_frontier(d / f"frontier-{name}")["rows"]
            curves[name] = res["auc"]
            out[f"{name}_wall_s"] = round(time.perf_counter() - t, 1)
            out[f"{name}_cpu_s"] = round(time.process_time() - c, 1)
            out[f"{name}_run_cpu_s"] = round(float(np.mean([float(r["cpu_s"]) for r in rows])), 2)
            out[f"auc_{name}"] = res["auc"]
            out[f"{name}_points"] = [(round(r["lambda"], 6), r["naturalness"], r["adversarialness"]) for r in rows]
    out["run_cpu_seconds"] = out["cheap_run_cpu_s"]
    out["curve_cpu_core_hours"] = round(54 * out["run_cpu_seconds"] / 3600, 3)
    out["auc_agreement"] = round(1 - abs(curves["cheap"] - curves["long"]), 3)
    out["goal_core_hours"] = 2.0
    out["goal_met"] = bool(out["curve_cpu_core_hours"] <= 2.0)
    return out
