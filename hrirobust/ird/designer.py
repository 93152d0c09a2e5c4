"""Reward designers: whoever answers a design query with proxy weights.

A simulated designer and a person at the terminal are both a `Designer`: they answer the same
`respond(query)`, so `ird-propose --interactive` and `ird-experiment` run the same
`hrirobust.ird.loop.design_loop` with a different designer.

The simulated designer follows the designer model of eq. 4.1 with beta = 0.1 / |M|
(`hrirobust.ird.likelihood.DesignerModel`, the same object the belief inverts): it picks a proxy
from a pool of prior weights with probability proportional to
exp(beta * sum_i R_w*(xi_{w~, M_i})), i.e. it is noisily optimal on the environments it sees.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import IO, Protocol, runtime_checkable

import numpy as np
import torch

from hrirobust.envs.driving import core
from hrirobust.ird.belief import WeightSpace
from hrirobust.ird.likelihood import DesignerModel
from hrirobust.ird.planner import FeatureSumCache


@dataclasses.dataclass(frozen=True)
class DesignQuery:
    """What the designer is asked: weights that work on `envs`."""

    envs: torch.Tensor
    """(m, 8) the environments the proxy should work on (all so far in joint mode, the new
    one in independent mode)."""
    names: tuple[str, ...]
    """Features to weigh."""
    suggestion: dict[str, float] | None = None
    """The robot's current estimate (MAP), offered as a starting point."""
    picture: Path | None = None
    """A top-down picture of the new environment with the suggestion's trajectory."""
    unit: str | None = None
    """The feature fixed at 1, if any."""


@runtime_checkable
class Designer(Protocol):
    """The role `design_loop` asks: proxy weights for the environments of a query."""

    def respond(self, query: DesignQuery) -> dict[str, float] | None:
        """Proxy weights by feature name, or None when the designer stops."""


class SimulatedDesigner:
    """Noisily optimal designer with true weights `w_true` (by feature name).

    It answers by sampling from the designer model over a pool of prior weights (rdb-cl's
    importance-sampling designer, `Designer.simulate_impt`, whose pool is the normaliser the
    inverse model uses): with the pool equal to the belief's normaliser, the belief's
    likelihood is exactly the distribution the answers are drawn from.
    """

    def __init__(self, w_true: dict[str, float], space: WeightSpace, cache: FeatureSumCache,
                 rng: np.random.Generator, pool: torch.Tensor | None = None, pool_size: int = 256,
                 model: DesignerModel | None = None, beta_scale: float | None = None,
                 draws_per_env: bool = False):
        self.w_true = space.full(torch.tensor([[w_true.get(n, 0.0) for n in space.names]],
                                              dtype=torch.float64))[0]
        self.space = space
        self.cache = cache
        self.rng = rng
        self.pool = pool if pool is not None else space.sample_prior(pool_size, rng)
        """(pool, dim) weights the designer chooses among."""
        model = model or DesignerModel()
        self.model = model if beta_scale is None else dataclasses.replace(model, beta_scale=beta_scale)
        self.draws_per_env = draws_per_env

    def probabilities(self, envs: torch.Tensor) -> torch.Tensor:
        """(pool,) probability of answering each pool member on environments envs (m, 8)."""
        phi = self.cache.grid(self.space.full(self.pool), envs).sum(1)  # (pool, 6)
        return torch.softmax(self.model.choice_logits(self.w_true, phi, envs.shape[0]), 0)

    def respond(self, query: DesignQuery) -> dict[str, float] | list[dict[str, float]]:
        """One proxy drawn from the designer model; with `draws_per_env`, as many independent
        draws as the query has environments (rdb-cl's joint mode: `[proxies.subsample(1) for _
        in obs]`), the first being the design."""
        p = self.probabilities(query.envs).numpy()
        k = query.envs.shape[0] if self.draws_per_env else 1
        js = self.rng.choice(len(p), size=k, p=p / p.sum())
        out = [{n: float(v) for n, v in zip(self.space.names, self.pool[int(j)])} for j in js]
        return out if k > 1 else out[0]


class OracleDesigner:
    """Answers every query with the true weights (a sanity check: the belief must then
    concentrate on them and regret fall)."""

    def __init__(self, w_true: dict[str, float], space: WeightSpace):
        self.answer = {n: float(w_true[n]) for n in space.names}

    def respond(self, query: DesignQuery) -> dict[str, float]:
        return dict(self.answer)


class TerminalDesigner:
    """A person at the terminal: shows the query, reads weights from `stdin`.

    Every accepted answer is echoed back in full. A line naming only some features is refused
    unless it ends with `keep` (keep the robot's estimate for the rest); weights must be
    positive finite numbers (what the history file accepts); the unit feature, if there is
    one, stays 1. A bad line is explained and asked again; only `q` or the end of the input
    stops the loop, and it says so.
    """

    def __init__(self, stdin: IO[str] | None = None, stdout: IO[str] | None = None):
        self.stdin = stdin or sys.stdin
        self.stdout = stdout or sys.stdout

    def _say(self, text: str) -> None:
        self.stdout.write(text)
        self.stdout.flush()

    def respond(self, query: DesignQuery) -> dict[str, float] | None:
        env = query.envs[-1].tolist()
        self._say(
            f"\nNew environment: car0 ({env[0]:.3f}, {env[1]:.3f})  car1 ({env[2]:.3f}, {env[3]:.3f})  "
            f"cone0 ({env[4]:.3f}, {env[5]:.3f})  cone1 ({env[6]:.3f}, {env[7]:.3f})\n")
        if query.picture is not None:
            self._say(f"Picture with the robot's current plan: {query.picture}\n")
        if query.suggestion:
            self._say("Robot's estimate: " + ", ".join(f"{k}={v:.4g}" for k, v in query.suggestion.items()) + "\n")
        while True:
            self._say(f"Weights for {', '.join(query.names)}: name=value for each, or {len(query.names)} "
                      "numbers; some name=value pairs then 'keep' keeps the estimate for the rest; "
                      "empty: accept the estimate; q: stop: ")
            line = self.stdin.readline()
            if line == "":
                self._say("\nEnd of input: stopping the design loop.\n")
                return None
            if line.strip().lower() in ("q", "quit", "exit"):
                self._say("Stopping the design loop.\n")
                return None
            try:
                w = parse_weights(line, query.names, default=query.suggestion)
                check_weights(w, query.unit)
            except ValueError as e:
                self._say(f"  not accepted: {e}\n")
                continue
            self._say("Using: " + ", ".join(f"{k}={v:.6g}" for k, v in w.items()) + "\n")
            return w


def check_weights(w: dict[str, float], unit: str | None = None) -> None:
    """ValueError unless every weight is a positive finite number and the unit weighs 1."""
    for k, v in w.items():
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{k}={v:g}: weights must be positive finite numbers")
    if unit and w.get(unit) != 1.0:
        raise ValueError(f"{unit} is the unit weight and stays 1")


def parse_weights(text: str, names: tuple[str, ...], default: dict[str, float] | None = None,
                  partial_ok: bool = False) -> dict[str, float]:
    """Weights from 'speed=2.5, car=1 ...' or from len(names) numbers.

    Features not named take their value from `default` only when the text ends with `keep` (or
    `partial_ok`); otherwise a missing feature is an error.
    """
    text = text.strip()
    if not text:
        if default is None:
            raise ValueError("no weights given and no estimate to accept")
        return dict(default)
    parts = [p for p in text.replace(",", " ").split() if p]
    if parts and parts[-1].lower() == "keep":
        parts, partial_ok = parts[:-1], True
        if default is None:
            raise ValueError("'keep' keeps the robot's estimate, but there is none yet")
        if not parts:
            return dict(default)
    if all("=" not in p for p in parts):
        if len(parts) != len(names):
            raise ValueError(f"expected {len(names)} numbers ({', '.join(names)}), got {len(parts)}")
        try:
            return {n: float(p) for n, p in zip(names, parts)}
        except ValueError as e:
            raise ValueError(f"not a number in {text!r}") from e
    out = dict(default or {})
    given: set[str] = set()
    for p in parts:
        if "=" not in p:
            raise ValueError(f"{p!r} is not name=value")
        k, v = p.split("=", 1)
        if k not in core.FEATURES:
            raise ValueError(f"unknown feature {k!r}; features: {', '.join(core.FEATURES)}")
        try:
            out[k] = float(v)
        except ValueError as e:
            raise ValueError(f"{k}={v!r} is not a number") from e
        given.add(k)
    missing = [n for n in names if n not in out]
    if missing:
        raise ValueError(f"missing weights for {', '.join(missing)}")
    if not partial_ok:
        unset = [n for n in names if n not in given]
        if unset:
            raise ValueError(f"no weight given for {', '.join(unset)}; name them all, or end the "
                             "line with 'keep' to keep the estimate for them")
    return out
