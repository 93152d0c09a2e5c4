"""What the `ird-serve` page sends and sees: checks of its requests, and the JSON of plans and
of the driving world.

Requests from the page are checked before anything changes: weights must lie in the prior's
range with the unit feature at 1 (`check_page_weights`). Refusals are `PageError`s: an HTTP
status and one sentence for the page.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import torch

from hrirobust.envs.driving import core
from hrirobust.ird.designer import check_weights
from hrirobust.ird.history import env_to_dict
from hrirobust.ird.loop import DesignConfig
from hrirobust.ird.planner import Plan

RANGE_SLACK = 1e-5
"""Relative slack at the ends of the weight range (rounding of the page's numbers)."""


class PageError(Exception):
    """A request the server refuses: `status` (HTTP) and a one-sentence `message` for the page."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


def weight_range(cfg: DesignConfig) -> tuple[float, float]:
    """The prior's range of each free weight: [exp(-log_max), exp(log_max)]."""
    return math.exp(-cfg.log_max), math.exp(cfg.log_max)


def check_page_weights(raw, names: tuple[str, ...], unit: str | None, cfg: DesignConfig) -> dict[str, float]:
    """Weights by name from a request body, or a PageError (400) saying what is wrong.

    Every feature of `names` must be given (the unit may be left out: it weighs 1), as a
    positive finite number inside the prior's range (`weight_range`).
    """
    if not isinstance(raw, dict):
        raise PageError(400, "'weights' must be an object of feature names to numbers")
    unknown = [k for k in raw if k not in names]
    if unknown:
        raise PageError(400, f"unknown feature(s) {', '.join(map(str, unknown))}; this design weighs "
                             f"{', '.join(names)}")
    w: dict[str, float] = {}
    lo, hi = weight_range(cfg)
    for n in names:
        v = raw.get(n, 1.0 if n == unit else None)
        if v is None:
            raise PageError(400, f"no weight given for {n}")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise PageError(400, f"{n}={v!r} is not a number")
        v = float(v)
        if n != unit and math.isfinite(v) and v > 0:
            # a slider at its end sends the bound rounded to a few digits: within RANGE_SLACK, clamp
            if not lo * (1 - RANGE_SLACK) <= v <= hi * (1 + RANGE_SLACK):
                raise PageError(400, f"{n}={v:.4g} is outside the prior's range [{lo:.3g}, {hi:.3g}] "
                                     f"(config key log_max = {cfg.log_max:g})")
            v = min(max(v, lo), hi)
        w[n] = v
    try:
        check_weights(w, unit)
    except ValueError as e:
        raise PageError(400, str(e)) from None
    return w


def _rounded(t: torch.Tensor) -> list:
    return np.round(t.double().numpy(), 4).tolist()


def plan_json(plan: Plan, envs: torch.Tensor, weights: torch.Tensor) -> dict:
    """The page's view of a plan of environments envs (m, 8) for weights (6,): per environment
    the ego states over time, the other cars' positions, the violations (kind, step, where), and
    the plan's reward under the weights; a short hash of all trajectories (changes when a plan
    does)."""
    rewards = (plan.feature_sums.double() * weights.double()).sum(1)
    viol = plan.violations()
    out = []
    for i in range(envs.shape[0]):
        steps, kinds = torch.nonzero(viol[i], as_tuple=True)
        xy = plan.states[i, 1:, :2]
        out.append({
            "env": env_to_dict(envs[i]),
            "ego": _rounded(plan.states[i, :, :4]),
            "cars": _rounded(plan.states[i, :, 4:8]),
            "reward": round(float(rewards[i]), 4),
            "features": {n: round(float(v), 4) for n, v in zip(core.FEATURES, plan.feature_sums[i])},
            "violations": [{"kind": core.VIOLATIONS[int(k)], "step": int(s) + 1,
                            "x": round(float(xy[s, 0]), 4), "y": round(float(xy[s, 1]), 4)}
                           for s, k in zip(steps.tolist(), kinds.tolist())],
        })
    digest = hashlib.sha1(np.round(plan.states[:, :, :2].double().numpy(), 4).tobytes()).hexdigest()[:12]
    return {"plans": out, "hash": digest, "reward": round(float(rewards.sum()), 4),
            "violations": int(viol.sum())}


def most_divergent(xy: torch.Tensor, k: int) -> list[int]:
    """Indices of `k` trajectories xy (n, T, 2) that are far apart: the farthest pair, then
    greedily the one farthest (mean distance over time) from those chosen."""
    n = xy.shape[0]
    if n <= k:
        return list(range(n))
    d = (xy[:, None] - xy[None]).norm(dim=-1).mean(-1)  # (n, n)
    i, j = divmod(int(torch.argmax(d)), n)
    chosen = [i, j]
    while len(chosen) < k:
        chosen.append(int(torch.argmax(d[:, chosen].min(1).values)))
    return chosen


def world() -> dict:
    """The driving world's geometry and timing, for drawing."""
    return {"lanes": list(core.LANES), "lane_width": core.LANE_WIDTH, "fences": list(core.FENCES),
            "goal_lane": core.GOAL_LANE, "wrong_lane": core.WRONG_LANE, "car_length": core.CAR_LENGTH,
            "car_width": core.CAR_WIDTH, "dt": core.DT, "car_speed": core.CAR_SPEED,
            "d_min_car": core.D_MIN_CAR, "d_min_cone": core.D_MIN_CONE, "violations": list(core.VIOLATIONS),
            "features": list(core.FEATURES)}
