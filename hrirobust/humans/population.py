"""Synthetic human populations by co-optimisation (thesis §5.4, eq. 5.3; §6.6).

For every member of a population spec, a human and a robot PPO policy are trained together on the
task's shared reward plus the human action penalty R_p = -c_p |0.05 a_H|^2 (the env's
`reward_human_action` term, on the applied joint-angle delta). The member's hidden parameters
(itch position, or alpha_H / k_H on the reacher) are fixed env parameters, so each pair learns
one person; the robot policy is that person's co-optimised expert (PALM's behaviour-cloning
target) and the human policy is the synthetic human.

Population spec (YAML), either explicit members::

    env: hrirobust/ItchScratching-v0
    env_kwargs: {max_episode_steps: 100}
    members:
      - {name: fore-lateral, params: {itch_s: 0.8, itch_theta: -1.5708}, c_p: 3, seed: 0, split: train}

or generated ones (the product of itch positions x penalties x seeds)::

    env: hrirobust/ItchScratching-v0
    penalties: [3.0, 3.5, 4.0]
    seeds: [0, 1]
    itch: {mode: line, per_region: 3, regions: [q1, q2, q3, q4]}   # s drawn inside each region
    splits: {train: [q1, q2, q3], test: [q4]}                      # named splits by region

    env: hrirobust/AssistiveReacher-v0
    reacher: {train: 36, test: 12}    # alpha_H in [-pi, pi/2] (train) and [pi/2, pi] (test)

Feeding has no hidden parameter: members are penalties x seeds, all in the "train" split.

Artifact (kind "human-population", schema 1): `members.jsonl` (name, split, region, params, c_p,
seed, metrics, policy specs), `<name>-human.safetensors`, `<name>-robot.safetensors`; meta holds
`env_id`, `env_kwargs` and `splits` {split: [member names]}.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hrirobust.core.errors import UsageError

KIND = "human-population"
SCHEMA = 1
ENVS = ("hrirobust/ItchScratching-v0", "hrirobust/Feeding-v0", "hrirobust/AssistiveReacher-v0")


@dataclasses.dataclass(frozen=True)
class CooptimizeConfig:
    env: str | None = None
    """Two-agent env id (default: the population spec's `env`)."""
    population: str = ""
    """Population spec YAML file."""
    steps: int = 200_000
    """PPO environment steps per member (summed over its parallel envs)."""
    num_envs: int = 8
    """Parallel envs per member."""
    n_steps: int = 200
    """Steps per env per PPO iteration."""
    epochs: int = 10
    """PPO epochs per batch (the original used 50 epochs of minibatch 128)."""
    minibatch_size: int = 256
    """PPO minibatch size."""
    lr: float = 3e-4
    """Adam learning rate."""
    hidden: tuple[int, ...] = (100, 100)
    """Hidden sizes of both agents' actor and critic (REFERENCE.md: 100 x 100)."""
    ent_coef: float = 0.0
    """Entropy bonus."""
    eval_episodes: int = 16
    """Evaluation episodes per member after training, run twice: with the policies' mean actions
    (`eval_*`) and with sampled actions (`eval_*_stochastic`, the policies as PPO trained them;
    scratching needs the tool to keep moving, which the mean action of a young policy may not do)."""
    executor: str = "local"
    """local or ray: how members train in parallel."""
    jobs: int = 1
    """Members trained at once (processes, or Ray tasks)."""
    address: str | None = None
    """Ray cluster address (executor ray); default: start a local Ray."""
    seed: int = 0
    """Base seed; each member adds its own `seed`."""

    def __post_init__(self):
        for k in ("steps", "num_envs", "n_steps", "epochs", "minibatch_size", "jobs"):
            if getattr(self, k) < 1:
                raise UsageError(f"--{k.replace('_', '-')} {getattr(self, k)} must be at least 1")
        if self.eval_episodes < 0:
            raise UsageError(f"--eval-episodes {self.eval_episodes} must be at least 0")


# ------------------------------------------------------------------ population spec

def _region_of(s: float) -> str:
    return f"q{min(int(s * 4), 3) + 1}"


def read_spec(path: str | Path, env: str | None = None, seed: int = 0) -> dict[str, Any]:
    """Parse a population spec into {env, env_kwargs, members: [...], splits: {...}}."""
    p = Path(path)
    if not str(path) or not p.is_file():
        raise UsageError(f"--population {path}: no such file; give a population spec YAML (see docs/assistive.md)")
    try:
        spec = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as e:
        raise UsageError(f"--population {path}: not valid YAML ({e})") from e
    if not isinstance(spec, dict):
        raise UsageError(f"--population {path}: expected a mapping with env / members / penalties keys")
    known = {"env", "env_kwargs", "members", "penalties", "seeds", "itch", "splits", "reacher"}
    unknown = sorted(set(spec) - known)
    if unknown:
        raise UsageError(f"--population {path}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    env_id = env or spec.get("env")
    if env_id not in ENVS:
        raise UsageError(f"--env {env_id!r}: co-optimisation needs a two-agent env, one of {', '.join(ENVS)}")
    if env and spec.get("env") and spec["env"] != env:
        raise UsageError(f"--env {env} differs from the population's env {spec['env']}; drop one of them")
    env_kwargs = dict(spec.get("env_kwargs") or {})
    rng = np.random.default_rng(seed)
    members: list[dict] = []
    if "members" in spec:
        for i, m in enumerate(spec["members"]):
            if not isinstance(m, dict):
                raise UsageError(f"--population {path}: members[{i}] must be a mapping")
            params = dict(m.get("params") or {})
            region = m.get("region") or (_region_of(params["itch_s"]) if "itch_s" in params else None)
            members.append({"name": str(m.get("name", f"m{i}")), "params": params, "c_p": float(m.get("c_p", 0.0)),
                            "seed": int(m.get("seed", i)), "split": str(m.get("split", "train")), "region": region})
    else:
        penalties = [float(c) for c in spec.get("penalties", [0.0])]
        seeds = [int(s) for s in spec.get("seeds", [0])]
        people = _people(env_id, spec, rng, path)
        for who in people:
            for c_p in penalties:
                for s in seeds:
                    name = f"{who['name']}-cp{c_p:g}-s{s}"
                    members.append({**who, "name": name, "c_p": c_p, "seed": s})
    names = [m["name"] for m in members]
    if len(set(names)) != len(names):
        raise UsageError(f"--population {path}: member names repeat; give each member a unique name")
    if not members:
        raise UsageError(f"--population {path}: the spec defines no members")
    for m in members:
        if not re.fullmatch(r"[A-Za-z0-9_.\-]+", m["name"]):
            raise UsageError(f"--population {path}: member name {m['name']!r} may only use letters, digits, _ . -")
    splits: dict[str, list[str]] = {}
    for m in members:
        splits.setdefault(m["split"], []).append(m["name"])
    return {"env": env_id, "env_kwargs": env_kwargs, "members": members, "splits": splits}


def _people(env_id: str, spec: dict, rng: np.random.Generator, path) -> list[dict]:
    if env_id == "hrirobust/ItchScratching-v0":
        from hrirobust.envs.assistive.itch import LATERAL, REGIONS

        itch = dict(spec.get("itch") or {})
        mode = itch.get("mode", "line")
        regions = list(itch.get("regions", ["q1", "q2", "q3", "q4"]))
        per = int(itch.get("per_region", 1))
        split_of = {}
        for split, regs in (spec.get("splits") or {"train": regions}).items():
            for r in regs:
                split_of[r] = split
        out = []
        for r in regions:
            if r not in REGIONS or r == "all":
                raise UsageError(f"--population {path}: itch region {r!r} is not one of q1, q2, q3, q4")
            for j in range(per):
                lo, hi = REGIONS[r]
                s = float(rng.uniform(lo, hi))
                theta = LATERAL if mode == "line" else float(rng.uniform(-math.pi, math.pi))
                out.append({"name": f"{r}-{j}", "params": {"itch_s": round(s, 4), "itch_theta": round(theta, 4)},
                            "split": split_of.get(r, "train"), "region": r})
        return out
    if env_id == "hrirobust/AssistiveReacher-v0":
        counts = dict(spec.get("reacher") or {"train": 36, "test": 12})
        ranges = {"train": (-math.pi, math.pi / 2), "test": (math.pi / 2, math.pi)}
        out = []
        for split, n in counts.items():
            if split not in ranges:
                raise UsageError(f"--population {path}: reacher splits are train and test, not {split!r}")
            for j in range(int(n)):
                out.append({"name": f"{split}{j}", "split": split, "region": split,
                            "params": {"alpha_h": round(float(rng.uniform(*ranges[split])), 4),
                                       "k_h": round(float(rng.uniform(0.5, 1.5)), 4)}})
        return out
    return [{"name": "feeding", "params": {}, "split": "train", "region": None}]


# ------------------------------------------------------------------ training

def train_member(job: dict) -> dict:
    """Co-train one member's human and robot (module-level, so process pools and Ray can run it)."""
    import torch

    from hrirobust.envs.assistive import make_vec
    from hrirobust.rl.ppo import PPOConfig, train_ppo

    cfg = CooptimizeConfig(**job["config"])
    env_kwargs = {**job["env_kwargs"], **job["params"], "human_action_penalty": job["c_p"]}
    ppo = PPOConfig(total_steps=cfg.steps, num_envs=cfg.num_envs, n_steps=cfg.n_steps, epochs=cfg.epochs,
                    minibatch_size=cfg.minibatch_size, lr=cfg.lr, hidden=tuple(cfg.hidden), ent_coef=cfg.ent_coef,
                    checkpoint_every=0)
    seed = cfg.seed + job["seed"]
    t0 = time.perf_counter()
    env = make_vec(job["env"], cfg.num_envs, **env_kwargs)
    result = train_ppo(env, ppo, seed=seed)
    env.close()
    wall = time.perf_counter() - t0
    metrics = {"train_steps": result.global_step, "train_wall_s": round(wall, 1)}
    last = result.history[-1] if result.history else {}
    for k in ("rollout/ep_return", "rollout/success"):
        if k in last:
            metrics[k.replace("rollout/", "train_")] = float(last[k])
    if cfg.eval_episodes:
        pair = (result.policies["robot"], result.policies["human"])
        metrics.update(evaluate_pair(job["env"], env_kwargs, *pair, cfg.eval_episodes, seed=10_000 + seed))
        sampled = evaluate_pair(job["env"], env_kwargs, *pair, cfg.eval_episodes, seed=10_000 + seed,
                                deterministic=False)
        metrics.update({f"{k}_stochastic": v for k, v in sampled.items() if k != "eval_episodes"})
    return {"name": job["name"], "metrics": metrics,
            "specs": {a: p.spec() for a, p in result.policies.items()},
            "states": {a: {k: v.detach().clone() for k, v in p.state_dict().items()} for a, p in result.policies.items()},
            "torch_threads": torch.get_num_threads()}


def evaluate_pair(env_id: str, env_kwargs: dict, robot, human, episodes: int, seed: int,
                  deterministic: bool = True) -> dict:
    """Episodes of a robot with a human policy (None: static human): mean return and success.

    `deterministic=False` samples both policies' actions (seeded from `seed`).
    """
    from hrirobust.envs.assistive import make_vec

    n = min(episodes, 16)
    env = make_vec(env_id, n, **env_kwargs)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rets, succ, ret = [], [], np.zeros(n)
    while len(rets) < episodes:
        act = {"robot": robot.act(obs["robot"], deterministic, rng)}
        act["human"] = (np.zeros((n, env.act_dims["human"])) if human is None
                        else human.act(obs["human"], deterministic, rng))
        obs, rew, term, trunc, info = env.step(act)
        ret += rew
        for i in np.flatnonzero(term | trunc):
            rets.append(ret[i])
            succ.append(bool(info["success"][i]))
            ret[i] = 0.0
    env.close()
    return {"eval_return": float(np.mean(rets[:episodes])), "eval_success": float(np.mean(succ[:episodes])),
            "eval_episodes": episodes}


def cooptimize(cfg: CooptimizeConfig, out: str | Path) -> dict:
    """Train every member of the population (through the executor) and write the population artifact."""
    from hrirobust.core import progress
    from hrirobust.core.artifacts import write_artifact
    from hrirobust.core.executors import make_executor

    spec = read_spec(cfg.population, cfg.env, cfg.seed)
    cfg = dataclasses.replace(cfg, env=spec["env"])
    conf = dataclasses.asdict(cfg)
    jobs = [{"config": conf, "env": spec["env"], "env_kwargs": spec["env_kwargs"], **m} for m in spec["members"]]
    t0 = time.perf_counter()
    task = progress.task("human-cooptimize", total=len(jobs))
    with make_executor(cfg.executor, cfg.jobs, cfg.address) as ex:
        futures = [ex.submit(train_member, j) for j in jobs]
        results = []
        for f in futures:
            results.append(f.result())
            task.advance(1)
    task.close()
    wall = time.perf_counter() - t0
    rows = []
    with write_artifact(out, KIND, SCHEMA, config=cfg) as w:
        for m, r in zip(spec["members"], results):
            for agent in ("human", "robot"):
                w.save_tensors(r["states"][agent], f"{m['name']}-{agent}.safetensors")
            rows.append({**m, "metrics": r["metrics"], "specs": r["specs"]})
        w.save_jsonl(rows, "members.jsonl")
        w.meta.update({"env_id": spec["env"], "env_kwargs": spec["env_kwargs"], "splits": spec["splits"]})
        summary = _summary(rows, spec["splits"])
        w.metrics.update({**summary, "wall_s": round(wall, 1), "members": len(rows)})
    return {"out": str(out), "members": len(rows), "wall_s": round(wall, 1), **summary}


def _summary(rows: list[dict], splits: dict) -> dict:
    out = {}
    for split, names in splits.items():
        ms = [r["metrics"] for r in rows if r["name"] in names and "eval_success" in r["metrics"]]
        for suffix in ("", "_stochastic"):
            if ms and f"eval_success{suffix}" in ms[0]:
                out[f"{split}/eval_success{suffix}"] = round(float(np.mean([m[f"eval_success{suffix}"] for m in ms])), 3)
                out[f"{split}/eval_return{suffix}"] = round(float(np.mean([m[f"eval_return{suffix}"] for m in ms])), 2)
    return out


# ------------------------------------------------------------------ loading

def load_population(path: str | Path, what: str = "--population") -> tuple[list[dict], dict]:
    """Members (each with "human" and "robot" `Policy`s) and the artifact's meta."""
    from hrirobust.core.artifacts import load_artifact
    from hrirobust.rl.policies import policy_from_spec

    art = load_artifact(path, KIND, SCHEMA, what=what)
    members = []
    for row in art.load_jsonl("members.jsonl"):
        row = dict(row)
        for agent in ("human", "robot"):
            p = policy_from_spec(row["specs"][agent], art.load_tensors(f"{row['name']}-{agent}.safetensors"))
            p.env_id, p.agent = art.meta["env_id"], agent
            row[agent] = p
        members.append(row)
    return members, dict(art.meta)


def load_member_policy(path: str | Path, member: str, agent: str):
    members, _ = load_population(path)
    for m in members:
        if m["name"] == member:
            return m[agent]
    raise UsageError(f"population {path} has no member {member!r}; it has {', '.join(m['name'] for m in members)}")
