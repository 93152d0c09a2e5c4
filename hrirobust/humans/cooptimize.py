"""Synthetic human populations by co-optimisation (thesis §5.4, eq. 5.3; §6.6).

For every member of a population spec, a human and a robot PPO policy are trained together on the
task's shared reward plus the human action penalty R_p = -c_p |a_H|^2 (the env's
`reward_human_action` term, on the human's action as the policy outputs it). The member's hidden parameters
(itch position, or alpha_H / k_H on the reacher) are fixed env parameters, so each pair learns
one person; the robot policy is that person's co-optimised expert (PALM's behaviour-cloning
target) and the human policy is the synthetic human.

One concern: training the members of a population spec (`hrirobust.humans.spec`), each pair a
job for the executor (`train_member`, module-level so process pools and Ray can run it), with
retries below `min_success`, an optional shared base pair or warm start from another population,
and writing the population artifact (`hrirobust.humans.population`, which loads it).
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import time
from pathlib import Path
from typing import Literal

import numpy as np

from hrirobust.core.config import check_positive, config_from_dict
from hrirobust.core.errors import UsageError
from hrirobust.humans.population import KIND, SCHEMA
from hrirobust.humans.spec import check_member_envs, member_env_kwargs, read_spec
from hrirobust.rl.ppo import PPOConfig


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
    batch_members: int | None = None
    """Members trained together in one process by population-batched PPO (`hrirobust.rl.population`;
    each member's result is the one it gets alone). Default: the members split evenly over the
    `jobs` workers, as many per group as fit the memory; 1: one member per job, the per-process
    path (`--jobs` processes or Ray tasks, one member each)."""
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
    expert: Literal["cooptimized", "scripted", "best"] = "cooptimized"
    """Each member's expert robot (PALM's behaviour-cloning target, the normalised reward's "1"):
    the co-optimised robot; the task's scripted privileged controller, which knows the member's
    hidden parameters (`hrirobust.rl.scripted`; only a task whose human is scripted has one: the
    assistive reacher with `dynamics: hold`, `human_step: 0`); or the better of the two on the
    member's evaluation episodes (success with mean actions, then return), recorded per member
    (`expert`, and both candidates' `eval_*_cooptimized` / `eval_*_scripted`). `scripted` trains
    nothing: the human's policy cannot act on such a task, so each member's human is a fresh
    policy whose mean action is zero, and `base_steps` / `ppo.total_steps` go unused."""

    def __post_init__(self):
        check_positive(self, "jobs", "batch_members")
        check_positive(self, "eval_episodes", "retries", "base_steps", allow_zero=True)
        if self.min_success is not None:
            if not 0.0 <= self.min_success <= 1.0:
                raise UsageError(f"--min-success {self.min_success} must be in [0, 1]")
            if self.eval_episodes == 0:
                raise UsageError("--min-success needs evaluation episodes; give --eval-episodes >= 1")
        if self.init_population and self.base_steps:
            raise UsageError("--base-steps and init_population both say where members start; give one of them")
        if self.expert != "cooptimized" and self.eval_episodes == 0:
            raise UsageError(f"--set expert={self.expert} needs evaluation episodes; give --eval-episodes >= 1")


def train_member(job: dict) -> dict:
    """Co-train one member's human and robot (module-level, so process pools and Ray can run it)."""
    from hrirobust.rl.ppo import train_ppo

    cfg = config_from_dict(CooptimizeConfig, job["config"])
    t0 = time.perf_counter()
    env, ppo, seed, env_kwargs, init = _member_setup(cfg, job)
    result = train_ppo(env, ppo, seed=seed, policies=init)
    env.close()
    return _member_result(cfg, job, result, env_kwargs, seed, time.perf_counter() - t0)


def train_members(job: dict) -> list[dict]:
    """Co-train a group of members (`job["members"]`, each a `train_member` job) together in this
    process with population-batched PPO (`hrirobust.rl.population`): each member's policies are
    those `train_member` gives it, at a fraction of the cost. Module-level, for the executors."""
    from hrirobust.rl.population import Member, train_population

    cfg = config_from_dict(CooptimizeConfig, job["config"])
    t0 = time.perf_counter()
    setups = [_member_setup(cfg, m) for m in job["members"]]
    members = [Member(env, seed, policies=init) for env, _, seed, _, init in setups]
    results = train_population(members, cfg.ppo, batch_members=len(members), name="human-cooptimize-batch")
    for env, *_ in setups:
        env.close()
    wall = time.perf_counter() - t0
    return [_member_result(cfg, m, res, env_kwargs, seed, wall, batch=len(members))
            for m, res, (_, _, seed, env_kwargs, _) in zip(job["members"], results, setups)]


def _member_setup(cfg: CooptimizeConfig, job: dict):
    """(env, PPO config, seed, env kwargs, warm-start policies or None) of one member job."""
    from hrirobust.envs.assistive import TWO_AGENT, make_vec

    env_kwargs = member_env_kwargs(job["env_kwargs"], job)
    seed = cfg.seed + job["seed"] + RETRY_SEED_STRIDE * job.get("attempt", 0)
    threads = {}
    if job.get("physics_threads") and TWO_AGENT.get(job["env"]) in ("itch", "feeding"):
        threads = {"physics_threads": job["physics_threads"]}  # bit-identical at any count
    env = make_vec(job["env"], cfg.ppo.num_envs, **env_kwargs, **threads)
    ppo = cfg.ppo if "total_steps" not in job else dataclasses.replace(cfg.ppo, total_steps=job["total_steps"])
    init = None
    if job.get("init") is not None:  # warm start from the shared base pair
        from hrirobust.rl.policies import policy_from_spec

        init = {a: policy_from_spec(job["init"]["specs"][a], job["init"]["states"][a]) for a in ("robot", "human")}
    return env, ppo, seed, env_kwargs, init


def _member_result(cfg: CooptimizeConfig, job: dict, result, env_kwargs: dict, seed: int, wall: float,
                   batch: int = 1) -> dict:
    """One member's row: metrics (training, evaluation), policy specs and states. `wall` is the
    run's wall time; a member trained in a batch of `batch` is given its share (wall / batch)."""
    import torch

    from hrirobust.core.device import torch_threads

    metrics = {"train_steps": result.global_step, "train_wall_s": round(wall / batch, 1)}
    if batch > 1:
        metrics["train_batch_members"] = batch
    last = result.history[-1] if result.history else {}
    for k in ("rollout/ep_return", "rollout/success"):
        if k in last:
            metrics[k.replace("rollout/", "train_")] = float(last[k])
    if cfg.eval_episodes:
        pair = (result.policies["robot"], result.policies["human"])
        # acting on a few observations at a time: on PPO's rollout threads (torch's default, one per
        # core, only waits on itself at this size, and stalls when the cores are shared)
        with torch_threads(cfg.ppo.threads):
            metrics.update(_evaluate_both(job["env"], env_kwargs, *pair, cfg, seed))
    policies, expert = dict(result.policies), "cooptimized"
    if cfg.expert == "best" and not job.get("base"):  # the base pair stays the members' warm start
        scripted = scripted_robot(job["env"], env_kwargs)
        got = _evaluate_both(job["env"], env_kwargs, scripted, policies["human"], cfg, seed)
        got.pop("eval_episodes")
        metrics.update({f"{k}_cooptimized": metrics[k] for k in got})
        metrics.update({f"{k}_scripted": v for k, v in got.items()})
        if (got["eval_success"], got["eval_return"]) > (metrics["eval_success"], metrics["eval_return"]):
            policies["robot"], expert = scripted, "scripted"
            metrics.update(got)
    return {"name": job["name"], "metrics": metrics, "expert": expert,
            "specs": {a: p.spec() for a, p in policies.items()},
            "states": {a: {k: v.detach().clone() for k, v in p.state_dict().items()} for a, p in policies.items()},
            "torch_threads": torch.get_num_threads()}


def scripted_robot(env_id: str, env_kwargs: dict):
    """The task's scripted expert robot for a member's env kwargs (`member_env_kwargs`: its hidden
    parameters among them), or a UsageError."""
    from hrirobust.rl.scripted import CONTROLLERS, ScriptedPolicy

    name = _scripted_name(env_id, env_kwargs)
    return ScriptedPolicy(name, {k: env_kwargs[k] for k in CONTROLLERS[name]["params"] if k in env_kwargs})


def _scripted_name(env_id: str, env_kwargs: dict, expert: str = "best") -> str:
    from hrirobust.rl.scripted import CONTROLLERS, scripted_expert

    name = scripted_expert(env_id, env_kwargs)
    if name is None:
        raise UsageError(f"{env_id} with env_kwargs {env_kwargs} has no scripted expert (the assistive "
                         "reacher with dynamics: hold and human_step: 0 has one, and itch scratching where the robot "
                         "observes the itch); use --expert cooptimized")
    if expert == "scripted" and not CONTROLLERS[name]["scripted_human"]:
        raise UsageError(f"--expert scripted: {env_id}'s human learns (only a scripted human may go untrained), so "
                         "its scripted robot is a candidate beside the co-optimised one; use --expert best")
    return name


def _evaluate_both(env_id: str, env_kwargs: dict, robot, human, cfg: CooptimizeConfig, seed: int) -> dict:
    """A robot's `eval_*` metrics with mean and sampled actions (`*_stochastic`), on the member's
    evaluation episodes."""
    out = evaluate_pair(env_id, env_kwargs, robot, human, cfg.eval_episodes, seed=10_000 + seed)
    sampled = evaluate_pair(env_id, env_kwargs, robot, human, cfg.eval_episodes, seed=10_000 + seed,
                            deterministic=False)
    out.update({f"{k}_stochastic": v for k, v in sampled.items() if k != "eval_episodes"})
    return out


def scripted_member(job: dict) -> dict:
    """A member of `expert=scripted`: the task's scripted robot and a human policy whose mean action
    is zero (the task's human is scripted: its policy cannot move it), evaluated; nothing trains."""
    import torch

    from hrirobust.envs.assistive import make_vec
    from hrirobust.rl.policies import make_policies

    cfg = config_from_dict(CooptimizeConfig, job["config"])
    t0 = time.perf_counter()
    env_kwargs = member_env_kwargs(job["env_kwargs"], job)
    seed = cfg.seed + job["seed"]
    env = make_vec(job["env"], 1, **env_kwargs)
    human = make_policies(env, cfg.ppo, seed)["human"]
    env.close()
    with torch.no_grad():
        human.actor_net[-1].weight.zero_()
        human.actor_net[-1].bias.zero_()
    robot = scripted_robot(job["env"], env_kwargs)
    metrics = {"train_steps": 0, **_evaluate_both(job["env"], env_kwargs, robot, human, cfg, seed)}
    metrics["train_wall_s"] = round(time.perf_counter() - t0, 1)
    pols = {"robot": robot, "human": human}
    return {"name": job["name"], "metrics": metrics, "expert": "scripted",
            "specs": {a: p.spec() for a, p in pols.items()},
            "states": {a: {k: v.detach().clone() for k, v in p.state_dict().items()} for a, p in pols.items()},
            "torch_threads": torch.get_num_threads()}


def evaluate_pair(env_id: str, env_kwargs: dict, robot, human, episodes: int, seed: int,
                  deterministic: bool = True) -> dict:
    """Episodes of a robot with a human policy (None: static human, `pair_rollout`'s): mean return
    and success, from the one two-agent rollout (`rl.pair_rollout`: 16 envs at most, episode i in
    slot i mod 16, the env reset with `seed` and the actions' noise drawn from a generator of it).

    `deterministic=False` samples both policies' actions (seeded from `seed`).
    """
    from hrirobust.rl.pair_rollout import pair_rollout

    traj = pair_rollout(env_id, robot, human, episodes, np.random.default_rng(seed), env_kwargs,
                        deterministic=deterministic, num_envs=16, reset_seed=seed)
    return {"eval_return": float(traj.rewards.sum(1).mean()), "eval_success": float(traj.success.mean()),
            "eval_episodes": episodes}


RETRY_SEED_STRIDE = 100_003
"""Seed offset of a member's retraining attempt k (k * stride), far from other members' seeds."""


def batch_size(cfg: CooptimizeConfig, n_jobs: int) -> int:
    """Members per batched group: `cfg.batch_members`, else as many as share the `cfg.jobs`
    workers evenly (capped by `rl.population.default_batch_members`'s memory estimate); 1 when
    population batching does not apply to `cfg.ppo` (each member then trains alone)."""
    from hrirobust.rl.population import default_batch_members, why_not_batched_config

    if cfg.batch_members is not None:
        return cfg.batch_members
    if n_jobs <= 1 or why_not_batched_config(cfg.ppo) is not None:
        return 1
    return max(1, min(-(-n_jobs // cfg.jobs), default_batch_members(n_jobs, cfg.ppo)))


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
    from hrirobust.core.device import free_cores
    from hrirobust.core.executors import make_executor

    spec = read_spec(cfg.population, cfg.env, cfg.seed)
    check_member_envs(spec, cfg.population)
    cfg = dataclasses.replace(cfg, env=spec["env"])
    conf = dataclasses.asdict(cfg)
    jobs = [{"config": conf, "env": spec["env"], "env_kwargs": spec["env_kwargs"], **m} for m in spec["members"]]
    if cfg.expert != "cooptimized":
        _scripted_name(spec["env"], spec["env_kwargs"], cfg.expert)  # the task has one, or a UsageError
    if cfg.expert == "scripted":
        t0 = time.perf_counter()
        return _write(cfg, spec, out, [scripted_member(j) for j in jobs], [1] * len(jobs), None, t0)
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
                "name": "base", "base": True, "params": {}, "c_p": spec["base_env_kwargs"]["human_action_penalty"],
                "seed": 0, "total_steps": cfg.base_steps,
                # the base pair trains alone: its physics on every worker's core that is free
                "physics_threads": min(cfg.jobs, free_cores())}).result()
            task.advance(1)
            jobs = [{**j, "init": {"specs": base["specs"], "states": base["states"]}} for j in jobs]
        # members train in groups of `batch` (one batched process each); a member below min_success
        # is resubmitted with the rest of its group's failures as soon as they are known
        batch = batch_size(cfg, len(jobs))

        def submit(idx: list[int]) -> None:
            group = [{**jobs[i], "attempt": attempts[i]} for i in idx]
            if batch == 1:
                pending[ex.submit(train_member, group[0])] = idx
            else:
                pending[ex.submit(train_members, {"config": conf, "members": group})] = idx

        pending: dict = {}
        for g in range(0, len(jobs), batch):
            submit(list(range(g, min(g + batch, len(jobs)))))
        while pending:
            done, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
            for f in done:
                idx = pending.pop(f)
                got = f.result()
                again = []
                for i, r in zip(idx, got if isinstance(got, list) else [got]):
                    results[i] = r
                    attempts[i] += 1
                    if _passed(r["metrics"], cfg.min_success) is False and attempts[i] <= cfg.retries:
                        again.append(i)
                    else:
                        task.advance(1)
                for g in range(0, len(again), batch):
                    submit(again[g:g + batch])
    task.close()
    return _write(cfg, spec, out, results, attempts, base, t0)


def _write(cfg: CooptimizeConfig, spec: dict, out: str | Path, results: list[dict], attempts: list[int],
           base: dict | None, t0: float) -> dict:
    """Check `min_success` and write the population artifact of the members' `results`."""
    from hrirobust.core.artifacts import write_artifact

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
                         "passed": _passed(r["metrics"], cfg.min_success), "expert": r.get("expert", "cooptimized")})
        w.save_jsonl(rows, "members.jsonl")
        w.meta.update({"env_id": spec["env"], "env_kwargs": spec["env_kwargs"], "splits": spec["splits"]})
        if base is not None:
            for agent in ("human", "robot"):
                w.save_tensors(base["states"][agent], f"base-{agent}.safetensors")
            w.meta["base"] = {"env_kwargs": spec["base_env_kwargs"], "metrics": base["metrics"]}
        summary = _summary(rows, spec["splits"])
        summary["experts_scripted"] = sum(r["expert"] == "scripted" for r in rows)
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
