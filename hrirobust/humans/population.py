"""Synthetic human populations by co-optimisation (thesis §5.4, eq. 5.3; §6.6).

For every member of a population spec, a human and a robot PPO policy are trained together on the
task's shared reward plus the human action penalty R_p = -c_p |a_H|^2 (the env's
`reward_human_action` term, on the human's action as the policy outputs it). The member's hidden parameters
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

import concurrent.futures as cf
import dataclasses
import math
import time
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hrirobust.core.config import SEED_LIMIT, check_positive, config_from_dict, read_yaml
from hrirobust.core.errors import UsageError
from hrirobust.humans import (
    MEMBER_NAME_MAX,
    MEMBER_NAME_RULE,
    POPULATION_KIND,
    member_name_ok,
    short,
)
from hrirobust.rl.ppo import PPOConfig

KIND = POPULATION_KIND
SCHEMA = 1
ENVS = ("hrirobust/ItchScratching-v0", "hrirobust/Feeding-v0", "hrirobust/AssistiveReacher-v0")


def _member_ppo() -> PPOConfig:
    """PPO defaults for one member: 100 x 100 networks as in the PALM paper's co-optimisation."""
    return PPOConfig(total_steps=200_000, num_envs=8, n_steps=200, epochs=10, minibatch_size=256,
                     hidden=(100, 100), checkpoint_every=0)


@dataclasses.dataclass(frozen=True)
class CooptimizeConfig:
    env: str | None = None
    """Two-agent env id (default: the population spec's `env`)."""
    population: str = ""
    """Population spec YAML file."""
    ppo: PPOConfig = dataclasses.field(default_factory=_member_ppo)
    """PPO settings of every member (`--set ppo.n_steps=40`); `--steps` is `ppo.total_steps` and
    `--num-envs` is `ppo.num_envs`."""
    eval_episodes: int = 16
    """Evaluation episodes per member after training, run twice: with the policies' mean actions
    (`eval_*`) and with sampled actions (`eval_*_stochastic`, the policies as PPO trained them;
    scratching needs the tool to keep moving, which a pair's mean action does not do unless it was
    fine-tuned with its noise capped, `ppo.max_log_std`)."""
    executor: Literal["local", "ray"] = "local"
    """local or ray: how members train in parallel."""
    jobs: int = 1
    """Members trained at once (processes, or Ray tasks)."""
    address: str | None = None
    """Ray cluster address (executor ray); default: start a local Ray."""
    seed: int = 0
    """Base seed; each member adds its own `seed`."""
    base_steps: int = 0
    """Train one shared base pair first, for this many steps, on the whole population (its hidden
    parameters drawn per episode from the spec's regions), and start every member from it; then
    `ppo.total_steps` is each member's fine-tuning budget. 0: every member starts from scratch."""
    init_population: str | None = None
    """Start every member from the member of the same name in this population artifact (its human
    and robot) instead of a fresh or a base pair: `ppo.total_steps` of fine-tuning, e.g. with a
    log-std ceiling (`ppo.max_log_std`) so that mean actions must do what exploration noise did.
    The two populations' env and each member's parameters and c_p must match; members keep the
    networks they had there (`ppo.hidden` does not apply). Excludes `base_steps`."""
    min_success: float | None = None
    """Success (mean actions, `eval_success`) a member must reach; a member below it is retrained
    with a new seed up to `retries` times. Every member is marked `passed` against it."""
    retries: int = 2
    """Retraining attempts for a member below `min_success`."""
    on_fail: Literal["error", "mark"] = "error"
    """A member still below `min_success` after its retries: `error` fails the verb (nothing is
    written), `mark` writes the population with that member's `passed` false."""

    def __post_init__(self):
        check_positive(self, "jobs")
        check_positive(self, "eval_episodes", "retries", "base_steps", allow_zero=True)
        if self.min_success is not None:
            if not 0.0 <= self.min_success <= 1.0:
                raise UsageError(f"--min-success {self.min_success} must be in [0, 1]")
            if self.eval_episodes == 0:
                raise UsageError("--min-success needs evaluation episodes; give --eval-episodes >= 1")
        if self.init_population and self.base_steps:
            raise UsageError("--base-steps and init_population both say where members start; give one of them")


# ------------------------------------------------------------------ population spec

SPEC_KEYS = ("env", "env_kwargs", "members", "penalties", "seeds", "itch", "splits", "reacher")
MEMBER_KEYS = ("name", "params", "c_p", "seed", "split", "region")
ITCH_KEYS = ("mode", "per_region", "regions")
SPLITS = ("train", "val", "test")


def _check_keys(d: dict, known: tuple[str, ...], path, prefix: str) -> None:
    unknown = sorted(str(k) for k in set(d) - set(known))
    if unknown:
        raise UsageError(f"--population {path}: unknown key(s) {', '.join(prefix + k for k in unknown)}; "
                         f"known: {', '.join(prefix + k for k in known)}")


def _region_of(s: float) -> str:
    return f"q{min(int(s * 4), 3) + 1}"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_seed(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v < SEED_LIMIT


def _spec_member(m: Any, i: int, path) -> dict:
    """One explicit member of a spec, every value checked (exit 2 naming the member and the key)."""
    if not isinstance(m, dict):
        raise UsageError(f"--population {path}: members[{i}] must be a mapping (name, params, c_p, seed, split)")
    _check_keys(m, MEMBER_KEYS, path, f"members[{i}].")
    name = m.get("name", f"m{i}")
    if isinstance(name, int) and not isinstance(name, bool):
        name = str(name)
    if not member_name_ok(name):
        size = f" ({len(name)} characters)" if isinstance(name, str) and len(name) > MEMBER_NAME_MAX else ""
        raise UsageError(f"--population {path}: members[{i}].name {short(name)}{size} is not a member name "
                         f"({MEMBER_NAME_RULE})")

    def bad(key: str, value: Any, rule: str) -> UsageError:
        return UsageError(f"--population {path}: members[{i}].{key} {short(value)} (member {name!r}) {rule}")

    split = m.get("split", "train")
    if split not in SPLITS:
        raise bad("split", split, f"is not one of {', '.join(SPLITS)}")
    params = m.get("params") or {}
    if not isinstance(params, dict):
        raise bad("params", params, "must be a mapping of env parameter names to numbers, e.g. {alpha_h: 0.5}")
    for k, v in params.items():
        if not isinstance(k, str) or not k.isidentifier():
            raise bad("params", k, "is not an env parameter name")
        if not _is_number(v):
            raise bad(f"params.{k}", v, "must be a finite number")
    c_p = m.get("c_p", 0.0)
    if not _is_number(c_p) or c_p < 0:
        raise bad("c_p", c_p, "must be a finite number >= 0 (the human action penalty)")
    seed = m.get("seed", i)
    if not _is_seed(seed):
        raise bad("seed", seed, "must be a whole number from 0 to 2**32-1")
    region = m.get("region")
    if region is not None and not isinstance(region, str):
        raise bad("region", region, "must be a name (text)")
    region = region or (_region_of(params["itch_s"]) if "itch_s" in params else None)
    return {"name": name, "params": dict(params), "c_p": float(c_p), "seed": seed, "split": split, "region": region}


def read_spec(path: str | Path, env: str | None = None, seed: int = 0) -> dict[str, Any]:
    """Parse a population spec into {env, env_kwargs, members: [...], splits: {...}}."""
    spec = read_yaml(path, "--population", "give a population spec YAML (see docs/assistive.md)") or {}
    if not isinstance(spec, dict):
        raise UsageError(f"--population {path}: expected a mapping with env / members / penalties keys")
    _check_keys(spec, SPEC_KEYS, path, "")
    env_id = env or spec.get("env")
    if env_id not in ENVS:
        raise UsageError(f"--env {env_id!r}: co-optimisation needs a two-agent env, one of {', '.join(ENVS)}")
    if env and spec.get("env") and spec["env"] != env:
        raise UsageError(f"--env {env} differs from the population's env {spec['env']}; drop one of them")
    env_kwargs = spec.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise UsageError(f"--population {path}: env_kwargs must be a mapping of env parameters")
    env_kwargs = dict(env_kwargs)
    splits_spec = spec.get("splits")
    if splits_spec is not None:
        if not isinstance(splits_spec, dict) or not all(isinstance(v, list) for v in splits_spec.values()):
            raise UsageError(f"--population {path}: splits must map a split name to a list of regions")
        bad = sorted(set(splits_spec) - set(SPLITS))
        if bad:
            raise UsageError(f"--population {path}: unknown split name(s) {', '.join(map(str, bad))}; "
                             f"use {', '.join(SPLITS)}")
    rng = np.random.default_rng(seed)
    members: list[dict] = []
    if "members" in spec:
        if not isinstance(spec["members"], list):
            raise UsageError(f"--population {path}: members {short(spec['members'])} must be a list of member "
                             "mappings ({name, params, c_p, seed, split})")
        members = [_spec_member(m, i, path) for i, m in enumerate(spec["members"])]
    else:
        try:
            penalties = [float(c) for c in spec.get("penalties", [0.0])]
            seeds = list(spec.get("seeds", [0]))
        except (TypeError, ValueError) as e:
            raise UsageError(f"--population {path}: penalties must be a list of numbers and seeds a list of "
                             f"whole numbers ({e})") from e
        if not all(math.isfinite(c) and c >= 0 for c in penalties):
            raise UsageError(f"--population {path}: penalties {penalties} must be finite and >= 0")
        bad = [s for s in seeds if not _is_seed(s)]
        if bad:
            raise UsageError(f"--population {path}: seeds: {short(bad[0])} is not a whole number from 0 to "
                             "2**32-1")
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
        if m["name"] == "base":
            raise UsageError(f"--population {path}: 'base' is reserved for the shared base pair; rename that member")
        if not member_name_ok(m["name"]):
            raise UsageError(f"--population {path}: member name {short(m['name'])} is not valid ({MEMBER_NAME_RULE})")
    splits: dict[str, list[str]] = {}
    for m in members:
        splits.setdefault(m["split"], []).append(m["name"])
    base = {}
    if "members" not in spec and env_id == "hrirobust/ItchScratching-v0":
        itch = spec.get("itch") or {}
        base = {"itch_mode": itch.get("mode", "line"), "itch_region": list(itch.get("regions", ["q1", "q2", "q3", "q4"]))}
    penalties = sorted({m["c_p"] for m in members})
    base["human_action_penalty"] = float(np.mean(penalties))
    return {"env": env_id, "env_kwargs": env_kwargs, "members": members, "splits": splits, "base_env_kwargs": base}


def check_member_envs(spec: dict, path) -> None:
    """Build (and reset) each member's env once, before any training, so that env parameters the
    env refuses (`env_kwargs: {alpha_h: x}`, an itch_s outside [0, 1], an unknown parameter) are a
    usage error naming the member, not a failure after other members have trained."""
    from hrirobust.envs.assistive import make_vec

    for m in spec["members"]:
        kwargs = member_env_kwargs(spec["env_kwargs"], m)
        try:
            env = make_vec(spec["env"], 1, **kwargs)
            try:
                env.reset(seed=0)
            finally:
                env.close()
        except (UsageError, TypeError, ValueError) as e:
            msg = " ".join(str(e).split())  # one line
            raise UsageError(f"--population {path}: member {m['name']!r}: {spec['env']} refuses its env "
                             f"parameters {short(kwargs, 160)} (env_kwargs, params, c_p): {msg}") from e


def _people(env_id: str, spec: dict, rng: np.random.Generator, path) -> list[dict]:
    if env_id == "hrirobust/ItchScratching-v0":
        from hrirobust.envs.assistive.itch import LATERAL, REGIONS

        itch = spec.get("itch") or {}
        if not isinstance(itch, dict):
            raise UsageError(f"--population {path}: itch must be a mapping with mode, per_region, regions")
        _check_keys(itch, ITCH_KEYS, path, "itch.")
        mode = itch.get("mode", "line")
        if mode not in ("line", "around"):
            raise UsageError(f"--population {path}: itch.mode {mode!r} is not one of line, around")
        regions = list(itch.get("regions", ["q1", "q2", "q3", "q4"]))
        per = itch.get("per_region", 1)
        if isinstance(per, bool) or not isinstance(per, int) or per < 1:
            raise UsageError(f"--population {path}: itch.per_region {per!r} must be a whole number >= 1")
        split_of = {}
        for split, regs in (spec.get("splits") or {"train": regions}).items():
            for r in regs:
                if r not in regions:
                    raise UsageError(f"--population {path}: splits.{split} names region {r!r}, which is not "
                                     f"in itch.regions {regions}")
                split_of[r] = split
        missing = [r for r in regions if r not in split_of]
        if missing:
            raise UsageError(f"--population {path}: region(s) {', '.join(missing)} are in no split; "
                             "add them to splits")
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
        counts = spec.get("reacher") or {"train": 36, "test": 12}
        if not isinstance(counts, dict):
            raise UsageError(f"--population {path}: reacher must map train/test to member counts")
        ranges = {"train": (-math.pi, math.pi / 2), "test": (math.pi / 2, math.pi)}
        out = []
        for split, n in counts.items():
            if split not in ranges:
                raise UsageError(f"--population {path}: reacher splits are train and test, not {split!r}")
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise UsageError(f"--population {path}: reacher.{split} {n!r} must be a whole number >= 0")
            for j in range(n):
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
    from hrirobust.rl.ppo import train_ppo

    cfg = config_from_dict(CooptimizeConfig, job["config"])
    env_kwargs = member_env_kwargs(job["env_kwargs"], job)
    seed = cfg.seed + job["seed"] + RETRY_SEED_STRIDE * job.get("attempt", 0)
    t0 = time.perf_counter()
    env = make_vec(job["env"], cfg.ppo.num_envs, **env_kwargs)
    ppo = cfg.ppo if "total_steps" not in job else dataclasses.replace(cfg.ppo, total_steps=job["total_steps"])
    init = None
    if job.get("init") is not None:  # warm start from the shared base pair
        from hrirobust.rl.policies import policy_from_spec

        init = {a: policy_from_spec(job["init"]["specs"][a], job["init"]["states"][a]) for a in ("robot", "human")}
    result = train_ppo(env, ppo, seed=seed, policies=init)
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


RETRY_SEED_STRIDE = 100_003
"""Seed offset of a member's retraining attempt k (k * stride), far from other members' seeds."""


def member_env_kwargs(env_kwargs: dict, member: dict) -> dict:
    """The env parameters that make `member` this person: the population's env kwargs, the
    member's hidden parameters and its action penalty c_p (thesis eq. 5.3)."""
    return {**env_kwargs, **member["params"], "human_action_penalty": member["c_p"]}


def _passed(metrics: dict, min_success: float | None) -> bool | None:
    if min_success is None or "eval_success" not in metrics:
        return None
    return bool(metrics["eval_success"] >= min_success)


def cooptimize(cfg: CooptimizeConfig, out: str | Path) -> dict:
    """Train every member of the population (through the executor) and write the population artifact.

    With `min_success`, members below it are retrained with a new seed (up to `retries` times);
    every member row records its `attempts` and whether it `passed`.
    """
    from hrirobust.core import progress
    from hrirobust.core.artifacts import write_artifact
    from hrirobust.core.executors import make_executor

    spec = read_spec(cfg.population, cfg.env, cfg.seed)
    check_member_envs(spec, cfg.population)
    cfg = dataclasses.replace(cfg, env=spec["env"])
    conf = dataclasses.asdict(cfg)
    jobs = [{"config": conf, "env": spec["env"], "env_kwargs": spec["env_kwargs"], **m} for m in spec["members"]]
    if cfg.init_population:
        inits = init_members(cfg.init_population, spec)
        jobs = [{**j, "init": inits[j["name"]]} for j in jobs]
    t0 = time.perf_counter()
    task = progress.task("human-cooptimize", total=len(jobs) + bool(cfg.base_steps))
    results: list[dict | None] = [None] * len(jobs)
    attempts = [0] * len(jobs)
    base = None
    with make_executor(cfg.executor, cfg.jobs, cfg.address) as ex:
        if cfg.base_steps:
            # the base pair lives in an env whose hidden parameters vary per episode: no member's params
            base_kwargs = {k: v for k, v in spec["base_env_kwargs"].items() if k != "human_action_penalty"}
            base = ex.submit(train_member, {
                "config": conf, "env": spec["env"], "env_kwargs": {**spec["env_kwargs"], **base_kwargs},
                "name": "base", "params": {}, "c_p": spec["base_env_kwargs"]["human_action_penalty"],
                "seed": 0, "total_steps": cfg.base_steps}).result()
            task.advance(1)
            jobs = [{**j, "init": {"specs": base["specs"], "states": base["states"]}} for j in jobs]
        # a member below min_success is resubmitted as soon as it is known, so the workers stay busy
        pending = {ex.submit(train_member, {**jobs[i], "attempt": 0}): i for i in range(len(jobs))}
        while pending:
            done, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
            for f in done:
                i = pending.pop(f)
                results[i] = f.result()
                attempts[i] += 1
                if _passed(results[i]["metrics"], cfg.min_success) is False and attempts[i] <= cfg.retries:
                    pending[ex.submit(train_member, {**jobs[i], "attempt": attempts[i]})] = i
                else:
                    task.advance(1)
    task.close()
    wall = time.perf_counter() - t0
    failed = [m["name"] for m, r in zip(spec["members"], results) if _passed(r["metrics"], cfg.min_success) is False]
    if failed and cfg.on_fail == "error":
        raise RuntimeError(f"{len(failed)} member(s) stayed below --min-success {cfg.min_success} after "
                           f"{cfg.retries} retries: {', '.join(failed)}; raise the training budget, or keep "
                           "them marked with --set on_fail=mark")
    rows = []
    inputs = [cfg.init_population] if cfg.init_population else []
    with write_artifact(out, KIND, SCHEMA, config=cfg, inputs=inputs) as w:
        for m, r, k in zip(spec["members"], results, attempts):
            for agent in ("human", "robot"):
                w.save_tensors(r["states"][agent], f"{m['name']}-{agent}.safetensors")
            rows.append({**m, "metrics": r["metrics"], "specs": r["specs"], "attempts": k,
                         "passed": _passed(r["metrics"], cfg.min_success)})
        w.save_jsonl(rows, "members.jsonl")
        w.meta.update({"env_id": spec["env"], "env_kwargs": spec["env_kwargs"], "splits": spec["splits"]})
        if base is not None:
            for agent in ("human", "robot"):
                w.save_tensors(base["states"][agent], f"base-{agent}.safetensors")
            w.meta["base"] = {"env_kwargs": spec["base_env_kwargs"], "metrics": base["metrics"]}
        summary = _summary(rows, spec["splits"])
        if cfg.min_success is not None:
            summary["members_below_min_success"] = len(failed)
        w.metrics.update({**summary, "wall_s": round(wall, 1), "members": len(rows)})
    return {"out": str(out), "members": len(rows), "wall_s": round(wall, 1), **summary}


def init_members(path: str | Path, spec: dict) -> dict[str, dict]:
    """{member name: {"specs", "states"}} of population `path` for the members of `spec` (a
    `read_spec` result), checked to be the same people: env, parameters and c_p."""
    from hrirobust.core.artifacts import load_artifact

    what = "--set init_population"
    art = load_artifact(path, KIND, SCHEMA, what=what)
    if art.meta.get("env_id") != spec["env"]:
        raise UsageError(f"{what} {path} is a population of {art.meta.get('env_id')}, not {spec['env']}")
    rows = {r["name"]: r for r in art.load_jsonl("members.jsonl")}
    out = {}
    for m in spec["members"]:
        r = rows.get(m["name"])
        if r is None:
            raise UsageError(f"{what} {path} has no member {m['name']!r}; give the population spec it was "
                             "trained from")
        if dict(r["params"]) != dict(m["params"]) or float(r["c_p"]) != float(m["c_p"]):
            raise UsageError(f"{what} {path}: member {m['name']!r} there has params {r['params']} and c_p "
                             f"{r['c_p']}, the spec gives {m['params']} and {m['c_p']}; use the same spec and --seed")
        out[m["name"]] = {"specs": r["specs"], "states": {a: art.load_tensors(f"{m['name']}-{a}.safetensors")
                                                          for a in ("robot", "human")}}
    return out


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
    env_id = art.need("meta.env_id", str)
    members = []
    for i, row in enumerate(art.load_jsonl("members.jsonl"), 1):
        _check_row(row, i, f"{what} {path}")
        row = dict(row)
        for agent in ("human", "robot"):
            name = f"{row['name']}-{agent}.safetensors"
            state = art.load_tensors(name)
            with art.reading(f"members.jsonl line {i} specs.{agent}"):
                p = policy_from_spec(row["specs"][agent], state, art.path / name)
            p.env_id, p.agent = env_id, agent
            row[agent] = p
        members.append(row)
    return members, dict(art.meta)


def _check_row(row: Any, i: int, where: str) -> None:
    """A `members.jsonl` row names its member by the spec's rule before any file is opened by that
    name: a name such as `../evil` (an edited artifact) must not lead to weights outside it."""
    name = row.get("name") if isinstance(row, dict) else None
    if not member_name_ok(name):
        raise UsageError(f"{where}: members.jsonl row {i}: member name {short(name)} is not valid "
                         f"({MEMBER_NAME_RULE}); the artifact was edited or damaged: re-create it")


def load_member(path: str | Path, member: str, what: str = "--population") -> dict:
    """One member: its row (name, split, region, params, c_p, metrics...), its "human" and "robot"
    policies, and the env that makes it this person: `env_id` and `env_kwargs` (the population's
    env kwargs, the member's hidden parameters and c_p, its episode length)."""
    if not member_name_ok(member):
        raise UsageError(f"{what} {path}: member name {short(member)} is not valid ({MEMBER_NAME_RULE})")
    members, meta = load_population(path, what)
    for m in members:
        if m["name"] == member:
            return {**m, "env_id": meta["env_id"], "env_kwargs": member_env_kwargs(meta.get("env_kwargs", {}), m)}
    raise UsageError(f"population {path} has no member {member!r}; it has {', '.join(m['name'] for m in members)}")


def load_member_policy(path: str | Path, member: str, agent: str):
    return load_member(path, member)[agent]


def member_table(path: str | Path) -> list[dict]:
    """One row per member for display: name, split, region, parameters, c_p, success, passed."""
    members, _ = load_population(path)
    rows = []
    for m in members:
        met = m.get("metrics", {})
        rows.append({"member": m["name"], "split": m["split"], "region": m.get("region") or "-",
                     "params": ", ".join(f"{k}={v:g}" if isinstance(v, (int, float)) else f"{k}={v}"
                                         for k, v in m["params"].items()) or "-",
                     "c_p": m["c_p"], "seed": m["seed"],
                     "success": met.get("eval_success", "-"),
                     "success_sampled": met.get("eval_success_stochastic", "-"),
                     "attempts": m.get("attempts", 1),
                     "passed": "-" if m.get("passed") is None else m["passed"]})
    return rows
