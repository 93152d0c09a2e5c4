"""Scripted (privileged) controllers as policies: an expert where a task has one.

A `ScriptedPolicy` acts like a `hrirobust.rl.policies.Policy` (`act(obs, deterministic, rng)`,
`spec()`, an empty `state_dict()`), so it can stand where a population member's co-optimised
expert robot stands (PALM's behaviour-cloning target and the normalised reward's "1", thesis
§5.4; `human-cooptimize --set expert=scripted|best`). It is a function of the observation and of
parameters the controller is given: a person's hidden parameters, which the expert of that
person may know. Its spec (`algo: "scripted"`, the controller's name and its parameters) is all an
artifact needs to rebuild it; `policy_from_spec` does.

Controllers (`CONTROLLERS`): `assistive-reacher-hold` (the 2-D assistive reacher with
`dynamics="hold"` and `human_step=0`, `hrirobust.envs.assistive.reacher2d.scripted_robot_action`;
parameters alpha_h, k_h) and `itch-scratch` (itch scratching with the robot's full observation,
`robot_observes_target=True`, `hrirobust.envs.assistive.itch_expert.scripted_robot_action`; no
parameters, the observation holds the itch; it is made for a still arm: with a static human it
succeeds in 0.92 / 1.00 of two_point episodes of 100 / 200 steps, fewer in line and exposed
modes, and in at most half with a moving human; tests/test_itch_scripted.py has the table).
`scripted_expert(env_id, env_kwargs)` names the controller of a task or returns None. A scripted policy does not train: it is deterministic (sampled actions are its
actions) and trainers refuse it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from torch import nn

from hrirobust.core.errors import UsageError


def _reacher_hold(obs: np.ndarray, params: Mapping[str, np.ndarray]) -> np.ndarray:
    from hrirobust.envs.assistive.reacher2d import scripted_robot_action

    return scripted_robot_action(obs, params["alpha_h"], params["k_h"])


def _itch_scratch(obs: np.ndarray, params: Mapping[str, np.ndarray]) -> np.ndarray:
    from hrirobust.envs.assistive.itch_expert import scripted_robot_action

    return scripted_robot_action(obs)


CONTROLLERS = {"assistive-reacher-hold": {"act": _reacher_hold, "obs_dim": 11, "act_dim": 2,
                                          "params": ("alpha_h", "k_h"), "scripted_human": True},
               "itch-scratch": {"act": _itch_scratch, "obs_dim": 30, "act_dim": 7, "params": (),
                                "scripted_human": False}}
"""name -> {act(obs (N, d), {param: (N,) values}) -> (N, act_dim), obs_dim, act_dim, params,
scripted_human: whether the task's human is scripted (its policy cannot move it), so that a
population may take this controller as every member's expert without training anything
(`human-cooptimize --expert scripted`); where the human learns, only `--expert best` uses it}."""
ITCH_IDS = ("hrirobust/ItchScratching-v0", "hrirobust/ItchScratchingStaticHuman-v0")


def scripted_expert(env_id: str, env_kwargs: Mapping[str, Any]) -> str | None:
    """The scripted robot controller of a task (env id and kwargs), or None where it has none:
    the assistive reacher whose human is scripted (`dynamics: hold`, `human_step: 0`), and itch
    scratching (two-agent or static human) where the robot observes the itch
    (`robot_observes_target`, the default)."""
    if env_id in ITCH_IDS:
        return "itch-scratch" if env_kwargs.get("robot_observes_target", True) else None
    if env_id != "hrirobust/AssistiveReacher-v0":
        return None
    if env_kwargs.get("dynamics", "carry") == "hold" and float(env_kwargs.get("human_step", 0.01)) == 0.0:
        return "assistive-reacher-hold"
    return None


class ScriptedPolicy(nn.Module):
    """A controller of `CONTROLLERS` with its parameters (e.g. one person's alpha_h and k_h)."""

    discrete = False

    def __init__(self, controller: str, params: Mapping[str, float]):
        super().__init__()
        if controller not in CONTROLLERS:
            raise UsageError(f"scripted controller {controller!r} is not one of {', '.join(CONTROLLERS)}")
        c = CONTROLLERS[controller]
        missing = [k for k in c["params"] if k not in params]
        if missing:
            raise UsageError(f"scripted controller {controller} needs parameters {', '.join(missing)}")
        self.controller = controller
        self.params = {k: float(params[k]) for k in c["params"]}
        self.obs_dim, self.act_dim = int(c["obs_dim"]), int(c["act_dim"])

    def spec(self) -> dict[str, Any]:
        return {"algo": "scripted", "controller": self.controller, "params": dict(self.params),
                "observation_space": {"type": "box", "shape": [self.obs_dim]},
                "action_space": {"type": "box", "shape": [self.act_dim], "low": [-1.0] * self.act_dim,
                                 "high": [1.0] * self.act_dim}}

    def act(self, obs: np.ndarray, deterministic: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions (N, act_dim) float32; `deterministic` and `rng` are accepted and unused."""
        x = np.asarray(obs, dtype=np.float64).reshape(-1, self.obs_dim)
        p = {k: np.full(len(x), v) for k, v in self.params.items()}
        return CONTROLLERS[self.controller]["act"](x, p).astype(np.float32)


class StackedScripted:
    """Scripted policies of one controller acting per row with the row's member's parameters:
    `act(obs, index)` equals `policies[index[i]].act(obs[i:i+1])` row by row, in one call."""

    def __init__(self, policies: Sequence[ScriptedPolicy]):
        names = {p.controller for p in policies}
        if len(names) != 1:
            raise ValueError("StackedScripted needs policies of one controller")
        p0 = policies[0]
        self.controller, self.obs_dim, self.act_dim = p0.controller, p0.obs_dim, p0.act_dim
        self.table = {k: np.array([p.params[k] for p in policies]) for k in p0.params}
        self.size = len(policies)  # a controller without parameters has an empty table

    def __len__(self) -> int:
        return self.size

    def act(self, obs: np.ndarray, index: np.ndarray, deterministic: bool = True,
            rng: np.random.Generator | None = None) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64).reshape(-1, self.obs_dim)
        idx = np.asarray(index, dtype=np.int64)
        return CONTROLLERS[self.controller]["act"](x, {k: v[idx] for k, v in self.table.items()}).astype(np.float32)


def scripted_from_spec(spec: Mapping[str, Any]) -> ScriptedPolicy:
    return ScriptedPolicy(spec.get("controller", ""), spec.get("params", {}))


def is_scripted(policy: Any) -> bool:
    return isinstance(policy, ScriptedPolicy)
