"""`ird-render`: plan a driving environment for some weights and draw it top-down."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from hrirobust.core.config import read_yaml
from hrirobust.core.errors import UsageError
from hrirobust.envs.driving import core
from hrirobust.envs.driving.render import render_png
from hrirobust.ird.designer import parse_weights
from hrirobust.ird.history import env_from_dict
from hrirobust.ird.loop import weights_tensor
from hrirobust.ird.planner import plan_batch


def load_env(path: str | os.PathLike, what: str = "--env") -> torch.Tensor:
    """(8,) the environment of a YAML file: a mapping with an 'env' entry, a proposal.yaml (a
    list of such entries: the last) or a history (its last design)."""
    p = Path(path)
    data = read_yaml(p, what)
    if isinstance(data, list) and data:
        data = data[-1]
    if isinstance(data, dict) and "designs" in data and data["designs"]:
        data = data["designs"][-1]
    if not isinstance(data, dict) or "env" not in data:
        raise UsageError(f"{what} {p}: expected a mapping with an 'env' entry (car0, car1, cone0, cone1)")
    return env_from_dict(data["env"], f"{what} {p}")


def parse_weight_list(text: str, what: str = "--weights") -> tuple[torch.Tensor, list[str]]:
    """(k, 6) weights and their labels from 'true' or name=value pairs, several separated by ';'.

    Features not named weigh zero, except `car`, the unit, which defaults to 1.
    """
    ws, labels = [], []
    for part in [p for p in text.split(";") if p.strip()]:
        if part.strip() == "true":
            ws.append(core.true_weights())
            labels.append("true w*")
            continue
        try:
            wd = parse_weights(part, ("car",), default={"car": 1.0}, partial_ok=True)
        except ValueError as err:
            raise UsageError(f"{what} {part!r}: {err}") from err
        ws.append(weights_tensor(wd))
        labels.append(part.strip()[:40])
    if not ws:
        raise UsageError(f"{what} is empty; give 'true' or name=value pairs")
    return torch.stack(ws), labels


def render_plans(out: str | os.PathLike, env: torch.Tensor, weights: torch.Tensor,
                 labels: list[str]) -> dict:
    """Plan `env` (8,) for each of `weights` (k, 6), draw the plans to the PNG `out`, and return
    each plan's true reward and violation count by label."""
    plan = plan_batch(weights, env[None].repeat(len(weights), 1))
    render_png(out, env, list(plan.states), labels)
    rewards = (plan.feature_sums * core.true_weights()).sum(1)
    return {**{f"true_reward[{lab}]": round(float(r), 3) for lab, r in zip(labels, rewards)},
            **{f"violations[{lab}]": int(v) for lab, v in zip(labels, plan.violations().sum((1, 2)))}}
