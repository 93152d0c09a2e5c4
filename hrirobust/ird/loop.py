"""The assisted-reward-design loop (thesis §4.2): ask the designer, update the belief, propose.

`DesignState` is the robot's side of the loop: the weight space, the particle belief over w*,
the normaliser weights and the designs so far. `design_loop` runs query -> answer -> update ->
propose with any `Designer`: `ird-propose --interactive` passes a person at the terminal,
`ird-experiment` a simulated one, and hooks record each proposal and each answer. A proxy's
likelihood is the designer model of eq. 4.1 (`hrirobust.ird.likelihood.DesignerModel`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from hrirobust.core.config import check_positive
from hrirobust.core.errors import UsageError
from hrirobust.envs.driving import core
from hrirobust.envs.driving.distributions import M_DEVEL
from hrirobust.ird.acquisition import scores_for
from hrirobust.ird.belief import (
    ENTROPIES,
    INFERENCES,
    MCMC_INITS,
    Observation,
    ParticleBelief,
    WeightSpace,
)
from hrirobust.ird.designer import Designer, DesignQuery
from hrirobust.ird.history import Design, History
from hrirobust.ird.likelihood import DesignerModel
from hrirobust.ird.planner import FeatureSumCache, PlannerConfig


@dataclasses.dataclass(frozen=True)
class DesignConfig:
    """Settings of the belief and the proposals, shared by `ird-propose` and `ird-experiment`."""

    particles: int = 500
    """N_p, particles of the belief over w*."""
    candidates: int = 64
    """N_cand, candidate environments sampled from M_devel per proposal."""
    normalizers: int = 64
    """K, prior weights whose trajectories estimate the designer model's normaliser."""
    designer_beta: float = 0.1
    """The designer model's rationality: beta = designer_beta / |M| (thesis §4.3), used by the
    belief and by information gain alike."""
    inverse_exponent: float = 1.0
    """Outer exponent of the inverse model: log P_IRD = inverse_exponent * log P_design (the
    thesis' "beta = 1 in the inverse model", rdb-cl `ird_oc.py`)."""
    mcmc_steps: int = 20
    """Metropolis-Hastings moves after each belief update."""
    plan_iterations: int = 200
    """Adam iterations per (re)plan."""
    log_max: float = 15.0
    """Prior: log of each free weight uniform in [-log_max, log_max] (rdb-cl: 15)."""
    unit: str = "car"
    """The feature whose weight is fixed at 1, as rdb-cl's `normalized_key` does (its w* has
    dist_cars = 1 and its designer and evaluation normalise by that key). "": every weight free
    (rdb-cl's `LogUniformPrior` with `normalized_key="__dummy__"`); the weights' scale then acts
    as a free rationality and the belief grows overconfident (docs/ird.md)."""
    difficulty_pool: int = 1000
    """The difficulty method picks at random among this many hardest environments of all of
    M_devel (rdb-cl `active_ird.py`); 0: the hardest of the N_cand candidates."""
    inference: str = "resample-move"
    """Belief update: "resample-move" (reweight, resample, mcmc_steps MH moves) or "mcmc"
    (rdb-cl: fresh MH chains on all the evidence at every update; the mcmc_* keys)."""
    mcmc_chains: int = 1
    """inference=mcmc: chains run together (rdb-cl 1), ceil(particles / chains) samples each."""
    mcmc_warmup: int = 25
    """inference=mcmc: steps discarded per chain (rdb-cl 25)."""
    mcmc_proposal_var: float = 2.0
    """inference=mcmc: variance of the step on each free log weight (rdb-cl 2), times
    mcmc_decay ** (environments designed - 1)."""
    mcmc_decay: float = 0.7
    """inference=mcmc: decay of the step variance per environment designed (rdb-cl 0.7)."""
    mcmc_thin: int = 1
    """inference=mcmc: steps between kept states (rdb-cl 1)."""
    mcmc_init: str = "origin"
    """inference=mcmc: the chains' start: "origin" (rdb-cl: log w = 0, every weight 1; near
    the driving w*) or "prior" (a prior draw per chain)."""
    entropy: str = "exact"
    """Information gain's entropy: "exact" (of the reweighted particles) or "histogram"
    (rdb-cl: per-feature histograms of the log weights, entropy_bins bins over the prior)."""
    entropy_bins: int = 200
    """entropy=histogram: bins per feature over [-log_max, log_max] (rdb-cl 200)."""

    def __post_init__(self):
        if self.particles < 2:
            raise UsageError(f"config key 'particles' = {self.particles} must be at least 2")
        check_positive(self, "candidates", "normalizers", "designer_beta", "inverse_exponent",
                       "plan_iterations", "log_max")
        check_positive(self, "mcmc_steps", "difficulty_pool", "mcmc_warmup", allow_zero=True)
        check_positive(self, "mcmc_chains", "mcmc_proposal_var", "mcmc_decay", "mcmc_thin", "entropy_bins")
        for key, choices in (("inference", INFERENCES), ("entropy", ENTROPIES), ("mcmc_init", MCMC_INITS)):
            if getattr(self, key) not in choices:
                raise UsageError(f"config key {key!r} = {getattr(self, key)!r} must be one of {', '.join(choices)}")
        if self.unit and self.unit not in core.FEATURES:
            raise UsageError(f"config key 'unit' = {self.unit!r} must be empty or one of {', '.join(core.FEATURES)}")

    def planner(self) -> PlannerConfig:
        return PlannerConfig(iterations=self.plan_iterations)

    def model(self) -> DesignerModel:
        return DesignerModel(self.designer_beta, self.inverse_exponent)

    def space(self, names: tuple[str, ...] = core.FEATURES) -> WeightSpace:
        if self.unit and self.unit not in names:
            raise UsageError(f"the weights must include the unit feature {self.unit!r} (config key 'unit')")
        return WeightSpace(names, self.log_max, self.unit or None)

    def belief_options(self) -> dict:
        """The `ParticleBelief` keywords these settings give."""
        return {"mcmc_steps": self.mcmc_steps, "inference": self.inference,
                "mcmc_chains": self.mcmc_chains, "mcmc_warmup": self.mcmc_warmup,
                "mcmc_proposal_var": self.mcmc_proposal_var, "mcmc_decay": self.mcmc_decay,
                "mcmc_thin": self.mcmc_thin, "mcmc_init": self.mcmc_init}


def weights_tensor(weights: dict[str, float]) -> torch.Tensor:
    """(6,) full weights from a name -> weight mapping (missing features weigh zero)."""
    return torch.tensor([float(weights.get(n, 0.0)) for n in core.FEATURES])


def observation(proxy: torch.Tensor, envs: torch.Tensor, norm_full: torch.Tensor,
                cache: FeatureSumCache, model: DesignerModel) -> Observation:
    """The evidence of proxy weights (6,) designed on envs (m, 8)."""
    return Observation(cache.grid(proxy[None], envs).sum(1)[0], cache.grid(norm_full, envs).sum(1),
                       envs.shape[0], model)


@dataclasses.dataclass(frozen=True)
class Proposal:
    env: torch.Tensor
    """(8,) the proposed environment."""
    scores: torch.Tensor
    """(n_cand,) acquisition score of every candidate."""
    candidates: torch.Tensor
    """(n_cand, 8)."""
    map_weights: dict[str, float]
    """The belief's MAP weights when the environment was proposed."""


class DesignState:
    """The robot's belief over w* and the designs it came from; grows with each answer."""

    def __init__(self, cfg: DesignConfig, space: WeightSpace, belief: ParticleBelief,
                 norm_full: torch.Tensor, cache: FeatureSumCache, mode: str = "joint"):
        self.cfg = cfg
        self.space = space
        self.belief = belief
        self.norm_full = norm_full
        """(K, 6) normaliser weights."""
        self.cache = cache
        self.history = History(mode)
        self._evidence: list[tuple[torch.Tensor, torch.Tensor]] = []  # (proxy (6,), envs (m, 8))
        self.extra_draws: list[dict[str, float]] = []
        """Further independent answers to the latest joint query (a simulated designer sampled
        once per environment, as rdb-cl's joint mode does); they join the joint evidence."""
        self.joint_draws = False
        """Information gain expects one joint answer per environment (see `extra_draws`)."""

    @classmethod
    def start(cls, cfg: DesignConfig, rng: np.random.Generator, cache: FeatureSumCache | None = None,
              mode: str = "joint", names: tuple[str, ...] = core.FEATURES) -> DesignState:
        """The prior over weights on `names`, before any design."""
        space = cfg.space(names)
        norm_full = space.full(space.sample_prior(cfg.normalizers, rng))
        belief = ParticleBelief.from_prior(space, cfg.particles, rng, **cfg.belief_options())
        return cls(cfg, space, belief, norm_full, cache or FeatureSumCache(cfg.planner()), mode)

    @classmethod
    def from_history(cls, history: History, cfg: DesignConfig, rng: np.random.Generator,
                     cache: FeatureSumCache | None = None) -> DesignState:
        """The belief after every design in `history`, over the features its first design weighs."""
        names = tuple(history.designs[0].weights) if history.designs else core.FEATURES
        state = cls.start(cfg, rng, cache, history.mode, names)
        for d in history.designs:
            state.observe(d.env, d.weights, rng)
        return state

    @property
    def mode(self) -> str:
        return self.history.mode

    def design_envs(self, env: torch.Tensor) -> torch.Tensor:
        """(m, 8) the environments a proxy for the new `env` (8,) must work on: every one so far
        and `env` in joint mode, `env` alone in independent mode."""
        if self.mode == "joint":
            return torch.cat([self.history.envs, env[None]])
        return env[None]

    def query(self, env: torch.Tensor, suggestion: dict[str, float] | None = None,
              picture: Path | None = None) -> DesignQuery:
        return DesignQuery(self.design_envs(env), self.space.names, suggestion, picture, self.space.unit)

    def observe(self, env: torch.Tensor, weights: dict[str, float], rng: np.random.Generator) -> float:
        """Add the designer's proxy `weights` for `env`; returns the update's effective sample size
        (N_p after a re-inference).

        Independent mode adds the proxy's evidence to the earlier proxies'; in joint mode the
        new proxy covers every environment so far and replaces the earlier joint proxies
        (rdb-cl `active_ird.py`), so M_0 is not counted again at every iteration.

        A proxy that weighs a feature no earlier one did augments the space: the normaliser is
        redrawn there and the belief re-inferred from all the evidence so far (thesis §4.2).
        """
        envs = self.design_envs(env)
        new = [n for n in weights if n not in self.space.names]
        proxy = weights_tensor(weights)
        self._evidence.append((proxy, envs))
        self.history = self.history.with_design(Design(env, dict(weights)))
        if new:
            self.space = self.cfg.space(self.space.names + tuple(new))
            self.norm_full = self.space.full(self.space.sample_prior(self.cfg.normalizers, rng))
            self.belief.reinfer(self.space, self._current_evidence(), rng)
            return float(self.belief.n)
        return self.belief.set_evidence(self._current_evidence(), rng)

    def _current_evidence(self) -> list[Observation]:
        if self.mode != "joint":
            return [self._observation(p, e) for p, e in self._evidence]
        proxy, envs = self._evidence[-1]
        draws = [proxy] + [weights_tensor(w) for w in self.extra_draws]
        self.extra_draws = []
        return [self._observation(p, envs) for p in draws]

    def _observation(self, proxy: torch.Tensor, envs: torch.Tensor) -> Observation:
        return observation(proxy, envs, self.norm_full, self.cache, self.cfg.model())

    def propose(self, method: str, rng: np.random.Generator) -> Proposal:
        """The next environment: the best of N_cand candidates from M_devel under `method`."""
        candidates = M_DEVEL.sample(self.cfg.candidates, rng)
        scores = scores_for(method, self.belief, candidates, self.norm_full, self.cache, rng,
                            self.mode, self.history.envs, self.cfg.model(),
                            answers=self.history.envs.shape[0] + 1 if self.joint_draws else 1,
                            entropy_method=self.cfg.entropy, bins=self.cfg.entropy_bins)
        map_w = {n: float(v) for n, v in zip(self.space.names, self.belief.map())}
        if method == "difficulty" and self.cfg.difficulty_pool > 0:
            # rdb-cl: a random pick among the hardest environments of all of M_devel
            hard = M_DEVEL.hardest(self.cfg.difficulty_pool)
            return Proposal(hard[int(rng.integers(hard.shape[0]))], scores, candidates, map_w)
        best = int(torch.argmax(scores))
        return Proposal(candidates[best], scores, candidates, map_w)


def propose(history: History, method: str, cfg: DesignConfig, rng: np.random.Generator,
            cache: FeatureSumCache | None = None) -> Proposal:
    """One assisted-reward-design step: the belief from the history, then the next environment."""
    return DesignState.from_history(history, cfg, rng, cache).propose(method, rng)


def design_loop(designer: Designer, state: DesignState, method: str, rng: np.random.Generator,
                rounds: int, *, first_env: torch.Tensor | None = None,
                on_proposal: Callable[[Proposal], Path | None] | None = None,
                on_answer: Callable[[DesignState, float], None] | None = None) -> DesignState:
    """Query -> answer -> update -> propose, for at most `rounds` answers.

    Args:
        designer: answers each query with proxy weights, or None to stop.
        state: the belief so far; updated in place with every answer.
        method: acquisition function choosing each next environment.
        first_env: (8,) ask about this environment first instead of proposing one.
        on_proposal: called with each proposal before the designer sees it; may return a
            picture of it to show with the query.
        on_answer: called after each update with the state and the update's effective sample size.
    """
    env, suggestion, picture = first_env, None, None
    for _ in range(rounds):
        if env is None:
            prop = state.propose(method, rng)
            picture = on_proposal(prop) if on_proposal else None
            env, suggestion = prop.env, prop.map_weights
        answer = designer.respond(state.query(env, suggestion, picture))
        if isinstance(answer, list):  # several independent answers to one query (rdb-cl joint mode)
            answer, state.extra_draws = answer[0], answer[1:]
        if answer is None:
            break
        ess = state.observe(env, answer, rng)
        if on_answer:
            on_answer(state, ess)
        env, suggestion, picture = None, None, None
    return state
