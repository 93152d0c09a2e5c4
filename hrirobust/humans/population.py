"""Population artifacts: loading a co-optimised population and its members.

One concern: the "human-population" artifact that `hrirobust.humans.cooptimize` writes from a
spec (`hrirobust.humans.spec`): each member a synthetic human (its human policy) and its
co-optimised expert robot (thesis §5.4, eq. 5.3).

Artifact (kind "human-population", schema 1): `members.jsonl` (name, split, region, params, c_p,
seed, metrics, policy specs, `expert`: cooptimized or scripted; rows written before it have none
and read as cooptimized), `<name>-human.safetensors`, `<name>-robot.safetensors`; meta holds
`env_id`, `env_kwargs` and `splits` {split: [member names]}.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hrirobust.core.errors import UsageError
from hrirobust.humans import MEMBER_NAME_RULE, POPULATION_KIND, member_name_ok, short
from hrirobust.humans.spec import member_env_kwargs

KIND = POPULATION_KIND
SCHEMA = 1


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


def held_log_std(path: str | Path) -> dict | None:
    """The action log-std ceiling the population's co-optimisation held its pairs to
    ({max_log_std, max_log_std_start, max_log_std_frac} of its config's `ppo`), None when it held
    none (or was written without a config)."""
    from hrirobust.core.artifacts import load_artifact

    ppo = (load_artifact(path, KIND, SCHEMA, what="--population").config or {}).get("ppo") or {}
    if not isinstance(ppo, dict) or ppo.get("max_log_std") is None:
        return None
    return {"max_log_std": float(ppo["max_log_std"]), "max_log_std_start": float(ppo.get("max_log_std_start", 0.0)),
            "max_log_std_frac": float(ppo.get("max_log_std_frac", 1.0))}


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
    """One row per member for display: name, split, region, parameters, c_p, success, expert, passed."""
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
                     "attempts": m.get("attempts", 1), "expert": m.get("expert", "cooptimized"),
                     "passed": "-" if m.get("passed") is None else m["passed"]})
    return rows
