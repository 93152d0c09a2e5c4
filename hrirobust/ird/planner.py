"""Gradient MPC for a batch of (reward weights, environment) problems at once.

Shooting: the control sequence over the horizon is the decision variable; the reward
`w . sum_t phi(s_t, u_t)` is differentiated through the functional driving simulator
(`hrirobust.envs.driving.core`) and climbed with Adam, projecting the controls onto their
bounds after every step. The plan is executed for `replan_every` steps, then re-planned from
the state reached, warm-started with the rest of the previous plan (thesis §4.3: Adam, 200
iterations, horizon 10, replan every 5).

Every problem in the batch is independent: the loss is a sum over rows, so row b's gradient
depends on row b only, and planning a batch gives each row the plan it would get alone.

The gradient is the adjoint (costate) recursion of the shooting problem, written out by hand
over (batch,) vectors (`_adjoint_grad`; a test checks it against autograd through
`core.step` / `core.features`). One Adam iteration (rollout, costates, update) is then a single
pointwise program, which `torch.compile` (inductor) turns into one vectorised loop, faster to
run and to compile than the autograd version (docs/BENCHMARKS.md has the figures). Eager torch
runs it when HRIROBUST_NO_COMPILE=1 or compiling fails.

Planning flushes denormal floats to zero in the planning thread (`_flushing_denormals`): the
optimisation makes many, each costing about a hundred normal operations, and flushing them
changes nothing above 1.2e-38 (on 4,000 problems: controls and states bit-identical, features
within 3e-37).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os

import torch

from hrirobust.core.errors import UsageError
from hrirobust.envs.driving import core

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    steps: int = 10
    """Length of the executed trajectory."""
    horizon: int = 10
    """Planning horizon (steps looked ahead at each (re)plan)."""
    replan_every: int = 5
    """Steps executed before re-planning."""
    iterations: int = 200
    """Adam iterations per (re)plan."""
    lr: float = 0.05
    """Adam step size on the controls."""
    chunk: int = 32768
    """Problems planned together (larger batches are split; memory stays small)."""
    compile: str = "auto"
    """torch.compile the Adam iteration: "auto" (unless HRIROBUST_NO_COMPILE=1 is set, or
    the batch is below `compile_min_batch`), "on" or "off"."""
    compile_min_batch: int = 1
    """Smallest batch for which "auto" compiles (compiling once costs tens of seconds)."""

    def __post_init__(self):
        for name in ("steps", "horizon", "replan_every", "iterations", "chunk"):
            if getattr(self, name) < 1:
                raise UsageError(f"planner {name} must be at least 1, got {getattr(self, name)}")
        if self.replan_every > self.horizon:
            raise UsageError("planner replan_every must not exceed horizon")
        if self.compile not in ("auto", "on", "off"):
            raise UsageError(f"planner compile must be auto, on or off, got {self.compile!r}")


@dataclasses.dataclass(frozen=True)
class Plan:
    """Executed trajectories of a batch of planning problems."""

    controls: torch.Tensor
    """(batch, steps, 2) steer, accel."""
    states: torch.Tensor
    """(batch, steps + 1, 12) from the initial state."""
    features: torch.Tensor
    """(batch, steps, 6) per-step features (core.FEATURES order)."""

    def __post_init__(self):
        b, t, _ = self.controls.shape
        if self.states.shape != (b, t + 1, core.STATE_DIM):
            raise ValueError(f"states has shape {tuple(self.states.shape)}, expected ({b}, {t + 1}, 12)")
        if self.features.shape != (b, t, len(core.FEATURES)):
            raise ValueError(f"features has shape {tuple(self.features.shape)}, expected ({b}, {t}, 6)")

    @property
    def feature_sums(self) -> torch.Tensor:
        """(batch, 6) features summed over the trajectory: R_w(xi) = w . feature_sums."""
        return self.features.sum(1)

    def violations(self) -> torch.Tensor:
        """(batch, steps, 7) bool violation checks of every step."""
        b, t, _ = self.controls.shape
        v = core.violations(self.states[:, 1:].reshape(b * t, -1), self.controls.reshape(b * t, -1))
        return v.reshape(b, t, -1)


# --- one Adam iteration -------------------------------------------------------------------

BETA1, BETA2, EPS = 0.9, 0.999, 1e-8


def _neg_reward(u: torch.Tensor, s0: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """-(sum over rows and steps of w . phi) for controls u (horizon, 2, batch).

    Time- and component-major layouts (u here, column-major s0 and w from the caller) make
    every per-component slice a contiguous (batch,) vector, which the compiler vectorises.
    """
    s = s0
    total = s0.new_zeros(())
    for t in range(u.shape[0]):
        ut = u[t].transpose(0, 1)  # (batch, 2)
        s = core.step(s, ut)
        total = total + (core.features(s, ut) * w).sum()
    return -total


def _adjoint_grad(u: torch.Tensor, s0: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """The gradient of `_neg_reward` with respect to u (horizon, 2, batch), by hand: a forward
    pass through the dynamics, then the adjoint (costate) recursion backwards in time.

    Equal to autograd's (a test checks); written out because it is a short, purely pointwise
    program over (batch,) vectors, which inductor compiles quickly into one vectorised loop and
    which costs eager torch far fewer ops than the autograd graph.
    """
    dt, fr = core.DT, core.FRICTION
    x, y, h, v = s0[:, 0], s0[:, 1], s0[:, 2], s0[:, 3]
    cars = [(s0[:, 4], s0[:, 5]), (s0[:, 6], s0[:, 7])]
    cones = [(s0[:, 8], s0[:, 9]), (s0[:, 10], s0[:, 11])]
    saved, direct = [], []
    for t in range(u.shape[0]):
        st, acc = u[t, 0], u[t, 1]
        c, sn = torch.cos(h), torch.sin(h)
        saved.append((h, v, c, sn, st))
        x, y, h, v = x + dt * v * c, y + dt * v * sn, h + dt * v * st, v + dt * (acc - fr * v)
        dyc = dt * core.CAR_SPEED * (t + 1)
        terms = core.feature_terms(x, y, v, st, acc, [(cx, cy + dyc) for cx, cy in cars], cones)
        # d(w . phi)/d(x, y, v, steer, accel): the features' own derivatives, weighted
        g = [torch.zeros_like(x) for _ in range(5)]
        for i, term in enumerate(terms):
            for k in range(5):
                if term[k + 1] is not None:
                    g[k] = g[k] + w[:, i] * term[k + 1]
        direct.append(tuple(g))
    lx = ly = lh = lv = torch.zeros_like(x)
    grads = [None] * u.shape[0]
    for t in reversed(range(u.shape[0])):
        h0, v0, c, sn, st = saved[t]
        g_x, g_y, g_v, g_st, g_acc = direct[t]
        ax, ay, ah, av = lx + g_x, ly + g_y, lh, lv + g_v  # costate of the state after step t
        grads[t] = torch.stack([-(ah * dt * v0 + g_st), -(av * dt + g_acc)])
        lx, ly = ax, ay
        lh = ax * (-dt * v0 * sn) + ay * (dt * v0 * c) + ah
        lv = ax * dt * c + ay * dt * sn + ah * dt * st + av * (1 - dt * fr)
    return torch.stack(grads)


def _adam_iteration(u, m, v, lr_t, c2, s0, w, lo, hi):
    """One projected Adam step on u (horizon, 2, batch); lr_t and c2 carry the bias
    corrections as 0-d tensors so a compiled version serves every iteration."""
    g = _adjoint_grad(u, s0, w)
    m = BETA1 * m + (1 - BETA1) * g
    v = BETA2 * v + (1 - BETA2) * g * g
    u = u - lr_t * m / (torch.sqrt(v * c2) + EPS)
    return torch.maximum(torch.minimum(u, hi), lo), m, v


def autograd_grad(u: torch.Tensor, s0: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """The same gradient by autograd through `core.step` / `core.features` (the reference)."""
    with torch.enable_grad():
        u = u.detach().requires_grad_(True)
        return torch.autograd.grad(_neg_reward(u, s0, w), u)[0]


_compiled = None
_compile_failed = False


def _iteration_fn(batch: int, cfg: PlannerConfig):
    """The compiled Adam iteration when wanted and available, else the eager one."""
    global _compiled, _compile_failed
    want = cfg.compile == "on" or (
        cfg.compile == "auto" and batch >= cfg.compile_min_batch
        and os.environ.get("HRIROBUST_NO_COMPILE", "") in ("", "0"))
    if not want or _compile_failed:
        return _adam_iteration
    if _compiled is None:
        # only the batch dimension is symbolic (marked in _optimise): with dynamic=True, a
        # batch equal to another dimension (2 controls, 6 features, ...) would be unified
        # with it by duck sizing and force a recompile at the next batch size
        # one thread: the iteration's loops are written single-threaded whatever the first
        # batch (inductor would share them among torch's threads when the first call's batch
        # is large, and not when it is small, as in the bench's warm-up); on the shared 2-core
        # machine the threads' barriers (about 17 an iteration) cost more than they save
        _compiled = torch.compile(_adam_iteration, fullgraph=True, options={"cpp.threads": 1})
    return _compiled


@contextlib.contextmanager
def _flushing_denormals():
    """Flush denormal floats (magnitudes below 1.2e-38) to zero in this thread, then stop.

    The optimisation makes many: far cars' and cones' Gaussian bumps underflow through the
    denormal range, and Adam's second moments of near-zero gradients (g * g) live there. Each
    denormal operation costs the CPU about a hundred times a normal one, and flushing them
    changes no value by more than 1.2e-38. (torch.set_flush_denormal sets the calling
    thread's flags, which the single-threaded compiled iteration runs on; the setting has no
    getter, so it is switched off afterwards.)"""
    if not torch.set_flush_denormal(True):  # the CPU cannot: nothing to restore
        yield
        return
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


def _optimise(u, s0, w, cfg: PlannerConfig, fn):
    global _compile_failed
    lo, hi = u.new_tensor(core.U_LOW)[:, None], u.new_tensor(core.U_HIGH)[:, None]
    m, v = torch.zeros_like(u), torch.zeros_like(u)
    if fn is not _adam_iteration:
        for t, dim in ((u, 2), (m, 2), (v, 2), (s0, 0), (w, 0)):
            torch._dynamo.mark_dynamic(t, dim)
    for i in range(1, cfg.iterations + 1):
        lr_t = u.new_tensor(cfg.lr / (1 - BETA1 ** i))
        c2 = u.new_tensor(1.0 / (1 - BETA2 ** i))
        try:
            u, m, v = fn(u, m, v, lr_t, c2, s0, w, lo, hi)
        except Exception as e:  # a compiler that fails here falls back to eager torch
            if fn is _adam_iteration:
                raise
            log.warning("torch.compile failed (%s); planning in eager mode", type(e).__name__)
            _compile_failed = True
            fn = _adam_iteration
            u, m, v = fn(u, m, v, lr_t, c2, s0, w, lo, hi)
    return u


@torch.no_grad()
@_flushing_denormals()
def _plan_chunk(weights: torch.Tensor, envs: torch.Tensor, cfg: PlannerConfig) -> Plan:
    b = envs.shape[0]
    fn = _iteration_fn(b, cfg)
    s = core.initial(envs)
    w_cols = weights.t().contiguous().t()  # column-major (batch, 6)
    u = envs.new_zeros(cfg.horizon, core.CONTROL_DIM, b)
    states, controls, feats = [s], [], []
    for _ in range(math.ceil(cfg.steps / cfg.replan_every)):
        u = _optimise(u, s.t().contiguous().t(), w_cols, cfg, fn)
        for t in range(min(cfg.replan_every, cfg.steps - len(controls))):
            ut = u[t].t().contiguous()
            s = core.step(s, ut)
            states.append(s)
            controls.append(ut)
            feats.append(core.features(s, ut))
        u = torch.cat([u[cfg.replan_every:], torch.zeros_like(u[:cfg.replan_every])], 0)
    return Plan(torch.stack(controls, 1), torch.stack(states, 1), torch.stack(feats, 1))


def plan_batch(weights: torch.Tensor, envs: torch.Tensor, cfg: PlannerConfig | None = None) -> Plan:
    """Plan each row's environment (batch, 8) for its reward weights (batch, 6), by MPC.

    A weight vector of one row (6,) is broadcast to every environment. Deterministic: the
    controls start at zero.
    """
    cfg = cfg or PlannerConfig()
    envs = envs.to(torch.float32)
    weights = weights.to(torch.float32)
    if weights.ndim == 1:
        weights = weights.expand(envs.shape[0], -1)
    if weights.shape != (envs.shape[0], len(core.FEATURES)):
        raise ValueError(f"weights has shape {tuple(weights.shape)}, expected ({envs.shape[0]}, 6)")
    if envs.shape[0] == 0:
        z = envs.new_zeros
        return Plan(z(0, cfg.steps, 2), z(0, cfg.steps + 1, core.STATE_DIM), z(0, cfg.steps, 6))
    if envs.shape[0] == 1:  # torch.compile specialises size 1: plan two copies, one graph serves all
        p = plan_batch(weights.repeat(2, 1), envs.repeat(2, 1), cfg)
        return Plan(p.controls[:1], p.states[:1], p.features[:1])
    parts = [_plan_chunk(weights[i:i + cfg.chunk].contiguous(), envs[i:i + cfg.chunk].contiguous(), cfg)
             for i in range(0, envs.shape[0], cfg.chunk)]
    if len(parts) == 1:
        return parts[0]
    return Plan(*(torch.cat([getattr(p, f) for p in parts]) for f in ("controls", "states", "features")))


class FeatureSumCache:
    """Feature sums of planned trajectories, keyed by (weights, environment), so that a
    (weights, environment) pair met again (the normaliser or designer pool on an environment
    already seen) is not planned twice."""

    def __init__(self, cfg: PlannerConfig | None = None):
        self.cfg = cfg or PlannerConfig()
        self._sums: dict[bytes, torch.Tensor] = {}
        self.planned = 0

    def sums(self, weights: torch.Tensor, envs: torch.Tensor) -> torch.Tensor:
        """(n, 6) feature sums for rows of weights (n, 6) and environments (n, 8)."""
        weights, envs = weights.to(torch.float32), envs.to(torch.float32)
        keys = [k.tobytes() for k in torch.cat([weights, envs], 1).numpy()]
        miss = [i for i, k in enumerate(keys) if k not in self._sums]
        if miss:
            # several rows may share a key; plan each key once
            first: dict[bytes, int] = {}
            for i in miss:
                first.setdefault(keys[i], i)
            rows = torch.tensor(list(first.values()))
            phi = plan_batch(weights[rows], envs[rows], self.cfg).feature_sums
            self.planned += len(rows)
            for r, p in zip(rows.tolist(), phi):
                self._sums[keys[r]] = p
        return torch.stack([self._sums[k] for k in keys])

    def grid(self, weights: torch.Tensor, envs: torch.Tensor) -> torch.Tensor:
        """(n_weights, n_envs, 6) sums for every pair of weights (n_w, 6) and envs (n_e, 8)."""
        nw, ne = weights.shape[0], envs.shape[0]
        w = weights.repeat_interleave(ne, 0)
        e = envs.repeat(nw, 1)
        return self.sums(w, e).reshape(nw, ne, -1)
