"""Reward designers: whoever answers a design query with proxy weights.

A simulated designer and a person at the terminal are both a `Designer`: they answer the same
`respond(query)`, so `ird-propose --interactive` and `ird-experiment` run the same
`hrirobust.ird.loop.design_loop` with a different designer.

The simulated designer follows the designer model of eq. 4.1 with beta = 0.1 / |M|: it picks
a proxy from a pool of prior weights with probability proportional to
exp(beta * sum_i R_w*(xi_{w~, M_i})), i.e. it is noisily optimal on the environments it sees.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import IO, Protocol, runtime_checkable

import numpy as np
import torch

from hrirobust.envs.driving import core
from hrirobust.ird.belief import WeightSpace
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


@runtime_checkable
class Designer(Protocol):
    """The role `design_loop` asks: proxy weights for the environments of a query."""

    def respond(self, query: DesignQuery) -> dict[str, float] | None:
        """Proxy weights by feature name, or None when the designer stops."""


class SimulatedDesigner:
    """Noisily optimal designer with true weights `w_true` (by feature name)."""

    def __init__(self, w_true: dict[str, float], space: WeightSpace, cache: FeatureSumCache,
                 rng: np.random.Generator, pool_size: int = 256, beta_scale: float = 0.1):
        self.w_true = space.full(torch.tensor([[w_true.get(n, 0.0) for n in space.names]]))[0]
        self.space = space
        self.cache = cache
        self.rng = rng
        self.pool = space.sample_prior(pool_size, rng)
        self.beta_scale = beta_scale

    def respond(self, query: DesignQuery) -> dict[str, float]:
        phi = self.cache.grid(self.space.full(self.pool), query.envs).sum(1)  # (pool, 6)
        beta = self.beta_scale / query.envs.shape[0]
        logits = beta * (phi @ self.w_true)
        p = torch.softmax(logits.double(), 0).numpy()
        j = int(self.rng.choice(len(p), p=p / p.sum()))
        return {n: float(v) for n, v in zip(self.space.names, self.pool[j])}


class TerminalDesigner:
    """A person at the terminal: shows the query, reads weights from `stdin`."""

    def __init__(self, stdin: IO[str] | None = None, stdout: IO[str] | None = None, tries: int = 3):
        self.stdin = stdin or sys.stdin
        self.stdout = stdout or sys.stdout
        self.tries = tries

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
            self._say("Robot's estimate: " + ", ".join(f"{k}={v:.3g}" for k, v in query.suggestion.items()) + "\n")
        for _ in range(self.tries):
            self._say(f"Weights for {', '.join(query.names)} as name=value pairs or {len(query.names)} "
                      "numbers (empty: accept the estimate, q: stop): ")
            line = self.stdin.readline()
            if line == "" or line.strip().lower() in ("q", "quit", "exit"):
                return None
            try:
                return parse_weights(line, query.names, default=query.suggestion)
            except ValueError as e:
                self._say(f"  {e}\n")
        return None


def parse_weights(text: str, names: tuple[str, ...], default: dict[str, float] | None = None) -> dict[str, float]:
    """Weights from 'speed=2.5, car=1 ...' (others from `default`) or from len(names) numbers."""
    text = text.strip()
    if not text:
        if default is None:
            raise ValueError("no weights given and no estimate to accept")
        return dict(default)
    parts = [p for p in text.replace(",", " ").split() if p]
    if all("=" not in p for p in parts):
        if len(parts) != len(names):
            raise ValueError(f"expected {len(names)} numbers ({', '.join(names)}), got {len(parts)}")
        try:
            return {n: float(p) for n, p in zip(names, parts)}
        except ValueError as e:
            raise ValueError(f"not a number in {text!r}") from e
    out = dict(default or {})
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
    missing = [n for n in names if n not in out]
    if missing:
        raise ValueError(f"missing weights for {', '.join(missing)}")
    return out
