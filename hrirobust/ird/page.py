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
from hrirobust.ird.loop import DesignConfig, weights_tensor
from hrirobust.ird.planner import Plan, PlannerConfig, plan_batch

RANGE_SLACK = 1e-5
"""Relative slack at the ends of the weight range (rounding of the page's numbers)."""
SLIDER_GRID = 16
"""Weights per feature planned to find a slider's useful range (log-spaced over the prior's)."""
SLIDER_MOVE = 0.01
"""Mean distance over time (road units; a lane is 0.13) between the plans at two neighbouring
grid weights above which the plan is said to change there (about 2 pixels on the page)."""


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
    terms = plan.feature_sums.double() * weights.double()  # (m, 6): each feature's part of the reward
    rewards = terms.sum(1)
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
            "terms": _terms(terms[i]),
            "violations": [{"kind": core.VIOLATIONS[int(k)], "step": int(s) + 1,
                            "x": round(float(xy[s, 0]), 4), "y": round(float(xy[s, 1]), 4)}
                           for s, k in zip(steps.tolist(), kinds.tolist())],
        })
    digest = hashlib.sha1(np.round(plan.states[:, :, :2].double().numpy(), 4).tobytes()).hexdigest()[:12]
    return {"plans": out, "hash": digest, "reward": round(float(rewards.sum()), 4),
            "terms": _terms(terms.sum(0)), "violations": int(viol.sum())}


def _terms(terms: torch.Tensor) -> dict[str, dict[str, float]]:
    """Per feature: its term w_i * f_i of the reward (signed: a penalty is negative) and its
    share, |term| / sum of |terms| (the shares add up to 1; all 0 when every term is 0), a scale
    a person can compare across features whatever the reward's magnitude."""
    mag = float(terms.abs().sum())
    return {n: {"value": float(f"{float(v):.6g}"), "share": round(abs(float(v)) / mag, 4) if mag > 0 else 0.0}
            for n, v in zip(core.FEATURES, terms)}


def slider_ranges(env: torch.Tensor, start: dict[str, float], names: tuple[str, ...], unit: str | None,
                  cfg: DesignConfig, planner: PlannerConfig | None = None) -> dict[str, dict]:
    """Per free weight, the part of the prior's range over which the plan of `env` (8,) changes
    when that weight alone moves from the weights `start`: the slider's range.

    Each weight is set in turn to `SLIDER_GRID` values log-spaced over the prior's range, the
    others held at `start`, and all of those plans are made in one batch. The plan changes
    between two neighbouring values when its trajectories are more than `SLIDER_MOVE` apart
    (mean over time); the range runs from one grid step below the first change to one above
    the last ({"lo", "hi", "changes": True}). A weight that changes nothing anywhere keeps the
    prior's range ("changes": False): at these weights, in this environment, it does not matter.
    """
    lo, hi = weight_range(cfg)
    free = [n for n in names if n != unit]
    if not free:
        return {}
    k = SLIDER_GRID
    grid = torch.linspace(-cfg.log_max, cfg.log_max, k, dtype=torch.float64).exp()
    rows = weights_tensor(start).double().repeat(len(free) * k, 1)
    for i, n in enumerate(free):
        rows[i * k:(i + 1) * k, core.FEATURES.index(n)] = grid
    plan = plan_batch(rows, env[None].expand(rows.shape[0], -1), planner or cfg.planner())
    xy = plan.states[:, 1:, :2].reshape(len(free), k, -1, 2)
    moved = (xy[:, 1:] - xy[:, :-1]).norm(dim=-1).mean(-1) > SLIDER_MOVE  # (free, k - 1)
    out = {}
    for i, n in enumerate(free):
        at = torch.nonzero(moved[i]).flatten().tolist()
        if not at:
            out[n] = {"lo": lo, "hi": hi, "changes": False}
            continue
        a, b = max(at[0] - 1, 0), min(at[-1] + 2, k - 1)
        out[n] = {"lo": lo if a == 0 else float(f"{float(grid[a]):.6g}"),
                  "hi": hi if b == k - 1 else float(f"{float(grid[b]):.6g}"), "changes": True}
    return out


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
            "features": list(core.FEATURES), "max_speed": core.MAX_SPEED, "steps": PlannerConfig().steps,
            "fence_line": core.FENCE_LINE}
