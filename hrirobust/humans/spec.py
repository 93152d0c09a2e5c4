"""Population specs: reading and checking the YAML that names a population's members.

One concern: a spec file in, a checked list of members out (`read_spec`), every value checked
so that a bad spec is one line naming the member and the key before anything trains
(`check_member_envs` builds each member's env once), and the env parameters that make a member
its person (`member_env_kwargs`). Co-optimisation is `hrirobust.humans.cooptimize`; the artifact
it writes is `hrirobust.humans.population`.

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
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from hrirobust.core.config import SEED_LIMIT, read_yaml
from hrirobust.core.errors import UsageError
from hrirobust.humans import MEMBER_NAME_MAX, MEMBER_NAME_RULE, member_name_ok, short

ENVS = ("hrirobust/ItchScratching-v0", "hrirobust/Feeding-v0", "hrirobust/AssistiveReacher-v0")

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
        from hrirobust.envs.assistive.itch import EXPOSED, LATERAL, REGIONS

        itch = spec.get("itch") or {}
        if not isinstance(itch, dict):
            raise UsageError(f"--population {path}: itch must be a mapping with mode, per_region, regions")
        _check_keys(itch, ITCH_KEYS, path, "itch.")
        mode = itch.get("mode", "line")
        if mode not in ("line", "around", "exposed"):
            raise UsageError(f"--population {path}: itch.mode {mode!r} is not one of line, around, exposed")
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
                # line: the lateral line; around: anywhere around the limb; exposed: the side that
                # faces the robot at the home posture (theta in EXPOSED, as the env's "exposed")
                theta = (LATERAL if mode == "line" else
                         float(rng.uniform(*EXPOSED)) if mode == "exposed" else float(rng.uniform(-math.pi, math.pi)))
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


def member_env_kwargs(env_kwargs: dict, member: dict) -> dict:
    """The env parameters that make `member` this person: the population's env kwargs, the
    member's hidden parameters and its action penalty c_p (thesis eq. 5.3)."""
    return {**env_kwargs, **member["params"], "human_action_penalty": member["c_p"]}
