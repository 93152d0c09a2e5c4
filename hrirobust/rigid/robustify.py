"""Robot policies for the comparison of thesis Fig. 6.10: personalised robots and Robust GT.

* Vanilla RL (§6.5): the personalised robot of one synthetic human, PPO on the task reward with a
  behaviour-cloning loss towards the co-optimised expert robot (the thesis weighs RL 0.1 and BC 1;
  here the PPO loss keeps weight 1 and BC gets `bc_weight` = 10, the same ratio).
* Gleave et al.: one robot trained with several humans of different seeds at once (a uniform
  `hrirobust.humans.mixture.MixtureVecEnv` over them, redrawn per episode).
* Robust GT (§6.5): from a frontier, the adversaries with naturalness in [0.2, 0.8] and the lowest
  robot reward; the robot's training continues from its policy with them sampled `rate` (15%) of
  the time beside the original human.

Every robot is evaluated with the original synthetic human (success and return, sampled actions
as PPO trained them), the "Success" column of Fig. 6.10.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hrirobust.core.config import check_positive
from hrirobust.core.errors import UsageError
from hrirobust.core.rng import torch_seed
from hrirobust.rl.ppo import PPOConfig
from hrirobust.rl.scripted import is_scripted


def _robot_ppo() -> PPOConfig:
    """§6.5 scaled down: clip 0.3, gradient norm clipped by 20, value clipping; 100-unit layers."""
    return PPOConfig(total_steps=400_000, num_envs=16, n_steps=100, epochs=10, minibatch_size=400, lr=3e-4,
                     clip_coef=0.3, max_grad_norm=20.0, clip_vloss=False, hidden=(100, 100), checkpoint_every=0)


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    ppo: PPOConfig = dataclasses.field(default_factory=_robot_ppo)
    """The robot's PPO (`--set ppo.total_steps=...`)."""
    bc_weight: float = 10.0
    """Weight of the BC loss towards the expert (0: no BC)."""
    eval_episodes: int = 32
    deterministic_eval: bool = False
    seed: int = 0

    def __post_init__(self):
        if not np.isfinite(self.bc_weight) or self.bc_weight < 0:
            raise UsageError(f"config key 'bc_weight' = {self.bc_weight} must be >= 0")
        check_positive(self, "eval_episodes")


def train_robot(env_id: str, env_kwargs: dict, humans: Sequence, weights: Sequence[float] | None,
                cfg: RobotConfig, expert=None, init=None, eval_human=None) -> dict[str, Any]:
    """PPO (+ BC towards `expert`) of a robot with `humans` drawn per episode by `weights`.

    Args:
        env_id, env_kwargs: the two-agent task and its parameters (the canonical human's).
        humans: [(human policy, its hidden parameters)] (`MixtureVecEnv` members; the first is the
            original human; {} keeps the env's own parameters).
        weights: their sampling weights (default uniform).
        cfg: see `RobotConfig`.
        expert: the co-optimised robot for the BC loss (None: no BC).
        init: a robot `Policy` to continue from (Robust GT) instead of a fresh one.
        eval_human: the human of the success evaluation (default humans[0]).

    Returns:
        {policy, history, metrics}
    """

    from hrirobust.envs.assistive import make_vec
    from hrirobust.humans.mixture import MixtureVecEnv
    from hrirobust.rl.bc import bc_aux_loss
    from hrirobust.rl.ppo import train_ppo

    t0, c0 = time.perf_counter(), time.process_time()
    pcfg = cfg.ppo
    if is_scripted(init):
        raise UsageError("the robot is a scripted controller (a population's scripted expert): it has no "
                         "weights to continue; give a trained robot (a policy artifact or a palm-model)")
    if init is not None:  # a continuation keeps the robot's own network shape
        pcfg = dataclasses.replace(pcfg, hidden=tuple(init.hidden), activation=init.activation)
    task = make_vec(env_id, pcfg.num_envs, **dict(env_kwargs))
    env = MixtureVecEnv(task.unwrapped if hasattr(task, "unwrapped") else task, list(humans),
                        weights, learner="robot", deterministic=False, rng=np.random.default_rng([cfg.seed, 5]))
    aux = bc_aux_loss(expert, cfg.bc_weight) if expert is not None and cfg.bc_weight > 0 else None
    with torch_seed(cfg.seed):
        res = train_ppo(env, pcfg, seed=cfg.seed, aux_loss=aux,
                        policies=None if init is None else {"agent": copy.deepcopy(init)})
    env.close()
    robot = res.policies["agent"]
    robot.env_id, robot.agent = env_id, "robot"
    metrics = evaluate_robot(env_id, env_kwargs, robot, eval_human if eval_human is not None else humans[0][0], cfg)
    metrics.update(train_steps=res.global_step, wall_s=round(time.perf_counter() - t0, 2),
                   cpu_s=round(time.process_time() - c0, 2))
    return {"policy": robot, "history": res.history, "metrics": metrics}


def evaluate_robot(env_id: str, env_kwargs: dict, robot, human, cfg: RobotConfig) -> dict[str, float]:
    """Success and robot return of `robot` with `human` (Fig. 6.10's "Success")."""
    from hrirobust.rigid.adversary import episode_robot_returns
    from hrirobust.rl.pair_rollout import pair_rollout

    trajs = pair_rollout(env_id, robot, human, cfg.eval_episodes, np.random.default_rng([cfg.seed, 9]),
                         env_kwargs=dict(env_kwargs), deterministic=cfg.deterministic_eval,
                         num_envs=min(16, cfg.eval_episodes))
    r = episode_robot_returns(trajs)
    return {"success": round(float(trajs.success.mean()), 4), "robot_return": round(float(r.mean()), 4),
            "true_return": round(float(trajs.returns.mean()), 4)}


def pick_failures(rows: list[dict], band: tuple[float, float] = (0.2, 0.8), count: int = 3) -> list[dict]:
    """Robust GT's adversaries (§6.5): naturalness in `band`, lowest robot reward first."""
    inside = [r for r in rows if band[0] <= float(r["naturalness"]) <= band[1]]
    if not inside:
        raise UsageError(f"the frontier has no adversary with naturalness in [{band[0]}, {band[1]}]; "
                         "widen --band or compute more frontier points")
    return sorted(inside, key=lambda r: float(r["robot_return"]))[:count]


def parse_band(band: str, rate: float, count: int) -> tuple[float, float]:
    """The naturalness band "LO,HI" of Robust GT's adversaries, with its rate and count checked."""
    if not math.isfinite(rate) or not 0 < rate < 1:
        raise UsageError(f"--rate {rate} must be in (0, 1)")
    if count < 1:
        raise UsageError(f"--count {count} must be at least 1")
    try:
        lo, hi = (float(v) for v in band.split(","))
    except ValueError as e:
        raise UsageError(f"--band {band!r}: give LO,HI, two numbers in [0, 1]") from e
    if not 0 <= lo <= hi <= 1:
        raise UsageError(f"--band {band!r}: give LO,HI with 0 <= LO <= HI <= 1")
    return lo, hi


def robust_gt(robot: str, frontier: str | Path, human: str, expert: str | None, rate: float, count: int,
              band: tuple[float, float], cfg: RobotConfig) -> tuple[dict, str, dict, list[dict]]:
    """Robust GT (thesis §6.5): continue `robot` with the `count` frontier adversaries of
    naturalness in `band` that hurt it most, each drawn `rate / count` of the episodes, the
    original `human` the rest. Returns (the `train_robot` result, env id, env kwargs, the
    frontier rows of the adversaries picked)."""
    from hrirobust.humans.partners import load_partner, member_env
    from hrirobust.rigid.frontier import load_frontier
    from hrirobust.rl.policies import load_policy

    fr = load_frontier(frontier, robot)
    env = member_env(human, "--human")
    env_id, env_kwargs = env if env is not None else (fr["meta"]["env_id"], fr["meta"]["env_kwargs"])
    if env_id != fr["meta"]["env_id"]:
        raise UsageError(f"--human {human} lives in {env_id}, the frontier in {fr['meta']['env_id']}")
    picked = pick_failures(fr["rows"], band, count=count)
    advs = [load_policy(Path(frontier) / "runs" / r["name"], agent="human", what="--frontier") for r in picked]
    h = load_partner(human, "human")
    r0 = load_partner(robot, "robot", single_agent_ok=True)
    ex = load_partner(expert, "robot") if expert else (load_partner(human, "robot") if env else None)
    weights = [1.0 - rate] + [rate / len(advs)] * len(advs)
    res = train_robot(env_id, env_kwargs, [(a, {}) for a in (h, *advs)], weights, cfg, expert=ex, init=r0,
                      eval_human=h)
    return res, env_id, env_kwargs, picked


def save_robot(out, res: dict, env_id: str, env_kwargs: dict, config: Any, inputs=(), meta: dict | None = None) -> None:
    """A robot as a single-agent "policy" artifact (`--robot` of the rigid verbs and pair-rollout)."""
    from hrirobust.rl.policies import save_policy

    save_policy(out, {"agent": res["policy"]}, env_id, config=config, metrics=res["metrics"], inputs=inputs,
                meta={"rigid_robot": {"env_kwargs": dict(env_kwargs), **(meta or {})}}, history=res["history"])
