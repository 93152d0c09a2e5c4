"""Shared tiny RIGID inputs on the 2-D assistive reacher: a co-optimised pair and its canonical data."""

from __future__ import annotations

from pathlib import Path

import numpy as np

# the RIGID reacher case (dynamics hold: the robot must carry the human)
from hrirobust.bench.rigid import ENV_ID as ENV
from hrirobust.bench.rigid import KW


def make_pair(d: Path, steps: int = 60_000, hidden: tuple[int, ...] = (32, 32)) -> dict:
    """{pair: policy artifact (robot + human), canonical: pair-trajectories artifact} under `d`."""
    import torch

    from hrirobust.core.trajectories import save_pair_trajectories
    from hrirobust.envs.assistive import make_vec
    from hrirobust.rl.pair_rollout import pair_rollout
    from hrirobust.rl.policies import save_policy
    from hrirobust.rl.ppo import PPOConfig, train_ppo

    torch.set_num_threads(1)
    env = make_vec(ENV, 16, **KW)
    res = train_ppo(env, PPOConfig(total_steps=steps, num_envs=16, n_steps=40, epochs=10, minibatch_size=320,
                                   hidden=hidden, checkpoint_every=0), seed=0)
    env.close()
    save_policy(d / "pair", res.policies, ENV)
    trajs = pair_rollout(ENV, res.policies["robot"], res.policies["human"], 40, np.random.default_rng(0),
                         env_kwargs=KW, deterministic=False)
    save_pair_trajectories(d / "canonical", trajs)
    return {"pair": d / "pair", "canonical": d / "canonical", "robot": res.policies["robot"],
            "human": res.policies["human"], "trajs": trajs}
