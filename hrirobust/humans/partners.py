"""Partners loaded from artifacts: a policy artifact's agent, or a population member.

The envs take any partner with `act(obs, deterministic, rng)`; this module turns the strings a
user gives (`--human PATH`, `POPULATION_DIR#member`, `static`) into such partners, and provides
the entry points of the registered robot-only assistive ids (`gymnasium.make(id, human=PATH)`).

Artifacts of kinds a higher layer defines are loaded by the loader that layer registers here
(`register_partner_loader(kind, loader)`): `hrirobust.palm` registers "palm-model" when it is
imported, so `load_partner` gives a PALM robot (a stateful partner that acts on its window of the
episode, `hrirobust.palm.partner`) to whoever asks for a robot, RIGID included, without RIGID
importing PALM (they are sibling layers). The CLI imports `hrirobust.palm` before the verbs that
load robots by spec; code that sends loading to other processes ships the registered loaders with
the work (`partner_loaders()`; `hrirobust.rigid.frontier` does), since a spawned worker has imported
only what it unpickled.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from hrirobust.core.errors import UsageError
from hrirobust.envs.assistive import wrappers
from hrirobust.humans import MEMBER_NAME_RULE, member_name_ok, short

PartnerLoader = Callable[[str, str, str], Any]
"""loader(path, agent, what) -> the partner (what names the argument in errors, e.g. "--robot")."""

_LOADERS: dict[str, PartnerLoader] = {}


def register_partner_loader(kind: str, loader: PartnerLoader) -> None:
    """Let `load_partner` load artifacts of `kind` with `loader` (module-level, so that it pickles)."""
    _LOADERS[str(kind)] = loader


def partner_loaders() -> dict[str, PartnerLoader]:
    """The loaders registered in this process, {kind: loader}: for work sent to other processes,
    which register them again (`register_partner_loader`) before loading partners."""
    return dict(_LOADERS)


def parse_partner(spec: str, what: str = "POPULATION#member") -> tuple[str, str | None]:
    """(path, member) of a partner spec: `POPULATION#member` gives the population's path and the
    member's name (split at the last `#`), anything else `(spec, None)`. The member name is checked
    here, where it is read, by the rule the population spec writes names with (`MEMBER_NAME_RULE`):
    a name such as `../evil` is a UsageError before any file is opened."""
    spec = str(spec)
    if "#" not in spec:
        return spec, None
    path, member = spec.rsplit("#", 1)
    if not path:
        raise UsageError(f"{what} {short(spec, 120)}: give the population directory before '#' "
                         "(POPULATION#member)")
    if not member_name_ok(member):
        raise UsageError(f"{what} {short(spec, 120)}: member name {short(member)} is not valid "
                         f"({MEMBER_NAME_RULE}); give POPULATION#member with a member of that population")
    return path, member


def load_partner(spec: str | None, agent: str, single_agent_ok: bool = False):
    """None or "static" -> None; a policy artifact path, or `POPULATION#member`, -> that agent's Policy;
    an artifact of a registered kind (`register_partner_loader`) -> what its loader gives.

    With `single_agent_ok`, a single-agent policy artifact (a robot trained with `policy-train` on
    a static- or fixed-human env) also serves as `agent`."""
    if spec is None or spec == "static":
        return None
    if not isinstance(spec, str):
        return spec  # already a partner object
    path, member = parse_partner(spec, f"--{agent}")
    if member is not None:
        from hrirobust.humans.population import load_member_policy

        return load_member_policy(path, member, agent)
    if _LOADERS:
        from hrirobust.core.artifacts import artifact_kind

        loader = _LOADERS.get(artifact_kind(spec) or "")
        if loader is not None:
            return loader(spec, agent, f"--{agent}")
    from hrirobust.rl.policies import load_policies, load_policy

    if single_agent_ok:
        agents, _ = load_policies(spec, f"--{agent}")
        if agent not in agents and len(agents) == 1:
            return load_policy(spec, agent=None, what=f"--{agent}")
    return load_policy(spec, agent=agent, what=f"--{agent}")


def member_env(spec: str | None, what: str = "POPULATION#member") -> tuple[str, dict] | None:
    """(env_id, env_kwargs) of a `POPULATION#member` spec (its hidden parameters, c_p and
    episode length); None for anything else. These win over any kwargs given with the spec."""
    if not isinstance(spec, str) or "#" not in spec:
        return None
    from hrirobust.humans.population import load_member

    path, member = parse_partner(spec, what)
    m = load_member(path, member)
    return m["env_id"], m["env_kwargs"]


def member_humans(specs: list[str], what: str = "--human") -> tuple[str, dict, list[tuple]]:
    """(env id, env kwargs, humans) of population members `specs` (POPULATION#member, all of one
    env): each human is (its policy, its hidden parameters and c_p), so each episode with it is
    that person (`humans.mixture.MixtureVecEnv`'s partners)."""
    from hrirobust.humans.population import load_member

    envs = [member_env(h, what) for h in specs]
    if any(e is None for e in envs):
        raise UsageError(f"{what}: give population members (POPULATION#member), whose env the robot is trained in")
    env_id, env_kwargs = envs[0]
    if any(e[0] != env_id for e in envs):
        raise UsageError(f"{what}: the members live in different envs ({', '.join(sorted({e[0] for e in envs}))})")
    humans = []
    for spec in specs:
        m = load_member(*parse_partner(spec, what), what=what)
        humans.append((m["human"], {**m["params"], "human_action_penalty": float(m["c_p"])}))
    return env_id, env_kwargs, humans


def recorded_env(spec: str | None) -> tuple[str, dict] | None:
    """(env_id, env_kwargs) an agent spec carries: a population member's (`member_env`), or those a
    policy artifact recorded when it was trained in a non-default env (a RIGID adversary's
    `meta.rigid.env_kwargs`, a RIGID robot's `meta.rigid_robot.env_kwargs`); None otherwise."""
    env = member_env(spec)
    if env is not None or not isinstance(spec, str) or spec == "static":
        return env
    from hrirobust.core.artifacts import is_artifact, load_artifact

    if not is_artifact(spec):
        return None
    meta = load_artifact(spec).meta or {}
    for key in ("rigid", "rigid_robot"):
        rec = meta.get(key)
        if isinstance(rec, dict) and isinstance(rec.get("env_kwargs"), dict) and meta.get("env_id"):
            return meta["env_id"], dict(rec["env_kwargs"])
    return None


def _task_kwargs(task: str, human, kwargs: dict) -> dict:
    """kwargs for the robot env of `task`; a population member's own env parameters win over
    the registration's defaults (e.g. the static-human id's `itch_mode`), and so do the env
    parameters a policy artifact recorded (a RIGID adversary's)."""
    env = recorded_env(human)
    if env is None:
        return kwargs
    from hrirobust.envs.assistive import TWO_AGENT

    if TWO_AGENT.get(env[0]) != task:
        raise UsageError(f"--human {human}: that member lives in {env[0]}, not in a {task} env")
    return {**kwargs, **env[1]}


def make_robot_vec(num_envs: int = 1, task: str = "itch", human: str | None = "static", max_episode_steps=None,
                   **kwargs) -> wrappers.FixedPartnerVecEnv:
    """Robot env of `task` with a static (`human="static"`) or fixed learned human (a policy
    artifact path, or `POPULATION#member`, whose env parameters are restored)."""
    # a member's own episode length wins too (gymnasium passes the registration's 200 here)
    kw = _task_kwargs(task, human, {"max_episode_steps": max_episode_steps, **kwargs})
    return wrappers.make_robot_vec(num_envs, task, load_partner(human, "human"), **kw)


def make_robot_env(task: str = "itch", human: str | None = "static", render_mode: str | None = None,
                   **kwargs) -> wrappers.FixedPartnerEnv:
    """Single-env version of `make_robot_vec` (for `gymnasium.make`)."""
    return wrappers.make_robot_env(task, load_partner(human, "human"), render_mode, **_task_kwargs(task, human, kwargs))
