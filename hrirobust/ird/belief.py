"""A particle belief over the true reward weights w*, from proxy rewards (thesis §4.2).

Weights live on named features (a subset of the driving features; the rest weigh zero). The
prior is the authors' (rdb-cl `rdb/infer/prior.py` `LogUniformPrior`, with `max_val = 15` in
`rdb/infer/ird_oc.py`): the logarithm of every free weight uniform in [-log_max, log_max]. A
`unit` feature is fixed at 1, as rdb-cl's `normalized_key` is (`DesignConfig` fixes `car`);
without one every weight is free and the weights' scale sets how sharp the likelihood is.

Each proxy w~ designed on environments M is evidence through the designer model
(`hrirobust.ird.likelihood.DesignerModel`): an `Observation` holds the feature sums of the
proxy's trajectories and of the normaliser's on M, so the likelihood of any w is a pair of dot
products: no planning per particle.

The belief is N_p particles. Its evidence is a list of observations; changing it (adding one in
independent mode, replacing the joint proxy by the newest in joint mode) reweights the particles
by the ratio of new to old likelihood, resamples, and moves them with random-walk
Metropolis-Hastings on the full posterior (resample-move), which keeps the particles distinct.
`inference="mcmc"` instead runs rdb-cl's sampler afresh on all the evidence (`mcmc_sample`).
Adding a feature re-infers the belief over the augmented space from the prior.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from hrirobust.envs.driving import core
from hrirobust.ird.likelihood import DesignerModel


@dataclasses.dataclass(frozen=True)
class WeightSpace:
    """Weights over `names` (in core.FEATURES order); log-uniform prior on each free weight."""

    names: tuple[str, ...] = core.FEATURES
    log_max: float = 15.0
    """Prior: log of each free weight uniform in [-log_max, log_max] (rdb-cl: 15)."""
    unit: str | None = None
    """A feature whose weight is fixed at 1 (None: every weight is free, as in rdb-cl)."""

    def __post_init__(self):
        unknown = [n for n in self.names if n not in core.FEATURES]
        if unknown:
            raise ValueError(f"unknown features {unknown}; known: {', '.join(core.FEATURES)}")
        if self.unit is not None and self.unit not in self.names:
            raise ValueError(f"the weight space needs its unit feature {self.unit!r}")
        object.__setattr__(self, "names", tuple(n for n in core.FEATURES if n in self.names))

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def free(self) -> list[int]:
        """Indices (in `names`) of the weights that are not the unit."""
        return [i for i, n in enumerate(self.names) if n != self.unit]

    def with_feature(self, name: str) -> WeightSpace:
        return dataclasses.replace(self, names=tuple(self.names) + (name,))

    def sample_prior(self, n: int, rng: np.random.Generator) -> torch.Tensor:
        """(n, dim) weights from the prior (float64: they span many orders of magnitude)."""
        w = np.ones((n, self.dim))
        w[:, self.free] = np.exp(rng.uniform(-self.log_max, self.log_max, size=(n, len(self.free))))
        return torch.tensor(w, dtype=torch.float64)

    def log_prior(self, w: torch.Tensor) -> torch.Tensor:
        """(n,) 0 inside the prior's support, -inf outside (uniform on the log weights)."""
        lw = torch.log(w[:, self.free].double().clamp(min=1e-300))
        inside = (lw.abs() <= self.log_max + 1e-9).all(1)
        return torch.where(inside, 0.0, -math.inf).double()

    def full(self, w: torch.Tensor) -> torch.Tensor:
        """(n, 6) weights on every driving feature (zero on features outside the space)."""
        out = w.new_zeros(w.shape[0], len(core.FEATURES))
        out[:, [core.FEATURES.index(n) for n in self.names]] = w
        return out

    def from_full(self, w_full: torch.Tensor) -> torch.Tensor:
        return w_full[:, [core.FEATURES.index(n) for n in self.names]]

    def project(self, w_full: torch.Tensor) -> torch.Tensor:
        """(n, dim) weights of this space from (n, 6) full weights (scaled so the unit weighs 1)."""
        w = self.from_full(w_full)
        if self.unit is None:
            return w
        return w / w[:, self.names.index(self.unit)].unsqueeze(1)


@dataclasses.dataclass(frozen=True)
class Observation:
    """One proxy reward as evidence: feature sums of its trajectories and of the normaliser's."""

    proxy_phi: torch.Tensor
    """(6,) Phi(w~, M): feature sums of the proxy's trajectories over its environments."""
    norm_phi: torch.Tensor
    """(K, 6) Phi(w^_k, M) for the normaliser weights on the same environments."""
    n_envs: int = 1
    """|M|, which sets the designer's beta."""
    model: DesignerModel = DesignerModel()

    def __post_init__(self):
        if self.proxy_phi.shape != (len(core.FEATURES),) or self.norm_phi.ndim != 2 \
                or self.norm_phi.shape[1] != len(core.FEATURES):
            raise ValueError("proxy_phi must be (6,) and norm_phi (K, 6)")

    def log_likelihood(self, w_full: torch.Tensor) -> torch.Tensor:
        """(n,) inverse log P(w~ | w, M) for candidate true weights w_full (n, 6)."""
        return self.model.log_likelihood(w_full, self.proxy_phi[None], self.norm_phi, self.n_envs)[:, 0]


def entropy(logw: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Entropy of the normalised distribution exp(logw) along `dim`."""
    logp = logw - torch.logsumexp(logw, dim=dim, keepdim=True)
    return -(logp.exp() * logp).sum(dim)


INFERENCES = ("resample-move", "mcmc")
ENTROPIES = ("exact", "histogram")
MCMC_INITS = ("origin", "prior")


def histogram_entropy(logw: torch.Tensor, log_values: torch.Tensor, bins: int, log_max: float) -> torch.Tensor:
    """rdb-cl's histogram estimate of a weighted particle set's entropy (rdb-cl
    `rdb/exps/active.py` `ActiveInfoGain`, `rdb/infer/particles.py` `digitize` / `entropy`):
    each free log weight is binned into `bins` equal bins over [-log_max, log_max], and the
    differential entropies of the per-feature histograms (density p_b / delta, delta =
    2 log_max / bins) are summed: -sum_f sum_b p_fb log(p_fb / delta).

    Args:
        logw: (N,) or (N, M) unnormalised log weights of the N particles (M distributions,
            each normalised along dim 0).
        log_values: (N, F) the particles' free log weights.
    Returns:
        () or (M,) entropies.
    """
    squeeze = logw.ndim == 1
    lw = logw[:, None] if squeeze else logw
    p = torch.softmax(lw.double(), 0)  # (N, M)
    delta = 2.0 * log_max / bins
    idx = torch.floor((log_values.double() + log_max) / delta).long().clamp(0, bins - 1)  # (N, F)
    out = torch.zeros(p.shape[1], dtype=torch.float64)
    for f in range(idx.shape[1]):
        hist = torch.zeros(bins, p.shape[1], dtype=torch.float64).index_add_(0, idx[:, f], p)
        out = out - torch.xlogy(hist, hist).sum(0) + math.log(delta)
    return out[0] if squeeze else out


def mcmc_sample(log_post, space: WeightSpace, n: int, rng: np.random.Generator, *, chains: int = 1,
                warmup: int = 25, proposal_var: float = 2.0, thin: int = 1,
                init: str = "origin") -> tuple[torch.Tensor, float]:
    """n weights from `log_post` by random-walk Metropolis-Hastings run from scratch, rdb-cl's
    sampler (`rdb/infer/mcmc.py` `MH`, `rdb/infer/proposal.py`, `rdb/infer/ird_oc.py` `sample`):
    every chain starts at log w = 0 on the free weights (the unit stays 1), proposes a Gaussian
    step of variance `proposal_var` on every free log weight, discards `warmup` steps and then
    keeps one state every `thin` steps, ceil(n / chains) per chain. The chains run as one batch
    (a loop over steps, none over chains). Unlike rdb-cl's kernel, which re-proposes until a
    move is accepted (and so samples the density times its acceptance rate), a rejected
    proposal keeps the state: the chain's stationary law is `log_post`.

    Args:
        log_post: (c, dim) weights -> (c,) unnormalised log posterior (-inf outside the prior).
        init: "origin" (rdb-cl: log w = 0, i.e. every weight 1) or "prior" (each chain starts
            at a prior draw; the origin sits near the driving w*, whose log weights lie in [0, 1]).
    Returns:
        (n, dim) float64 samples and the acceptance rate.
    """
    if init not in MCMC_INITS:
        raise ValueError(f"init must be one of {', '.join(MCMC_INITS)}, not {init!r}")
    free = space.free
    chains = max(1, min(int(chains), n))
    per_chain = -(-n // chains)
    cur = torch.ones(chains, space.dim, dtype=torch.float64) if init == "origin" \
        else space.sample_prior(chains, rng)
    lp = log_post(cur)
    std = math.sqrt(proposal_var)
    kept, accepted, steps = [], 0, warmup + per_chain * thin
    for t in range(steps):
        if free:
            prop = cur.clone()
            noise = torch.tensor(rng.normal(0.0, std, size=(chains, len(free))), dtype=torch.float64)
            prop[:, free] = cur[:, free] * torch.exp(noise)
            lq = log_post(prop)
            take = torch.tensor(np.log(rng.uniform(size=chains)), dtype=torch.float64) < (lq - lp)
            cur = torch.where(take[:, None], prop, cur)
            lp = torch.where(take, lq, lp)
            accepted += int(take.sum())
        if t >= warmup and (t - warmup + 1) % thin == 0:
            kept.append(cur.clone())
    samples = torch.stack(kept).reshape(-1, space.dim)[:n]  # step-major: truncation keeps every chain
    return samples, accepted / max(1, steps * chains)


@dataclasses.dataclass
class ParticleBelief:
    """N particles over w* with the evidence that produced them."""

    space: WeightSpace
    particles: torch.Tensor
    """(N, dim) equally weighted particles (float64)."""
    observations: list[Observation] = dataclasses.field(default_factory=list)
    mcmc_steps: int = 20
    """Metropolis-Hastings moves after each resampling."""
    step_size: float | None = None
    """Random-walk step on the log weights (None: adapted to the particles, 2.38 / sqrt(d) times
    each log weight's spread, as is usual for resample-move samplers)."""
    inference: str = "resample-move"
    """How a change of evidence is absorbed: "resample-move" (reweight the particles, resample,
    `mcmc_steps` MH moves) or "mcmc" (rdb-cl: fresh MH chains on all the evidence, `mcmc_sample`)."""
    mcmc_chains: int = 1
    """mcmc: chains run together (rdb-cl `num_chains` 1); each gives ceil(N / chains) samples."""
    mcmc_warmup: int = 25
    """mcmc: steps discarded per chain (rdb-cl `num_warmup` 25)."""
    mcmc_proposal_var: float = 2.0
    """mcmc: variance of the Gaussian step on each free log weight (rdb-cl `proposal_var` 2) ..."""
    mcmc_decay: float = 0.7
    """... times mcmc_decay ** (number of environments designed - 1) (rdb-cl `proposal_decay` 0.7)."""
    mcmc_thin: int = 1
    """mcmc: steps between kept states (rdb-cl keeps every one)."""
    mcmc_init: str = "origin"
    """mcmc: where the chains start: "origin" (rdb-cl: log w = 0) or "prior" (a prior draw each)."""

    def __post_init__(self):
        if self.inference not in INFERENCES:
            raise ValueError(f"inference must be one of {', '.join(INFERENCES)}, not {self.inference!r}")

    @classmethod
    def from_prior(cls, space: WeightSpace, n: int, rng: np.random.Generator, **kw) -> ParticleBelief:
        return cls(space, space.sample_prior(n, rng), **kw)

    @property
    def n(self) -> int:
        return self.particles.shape[0]

    def _steps(self) -> torch.Tensor:
        """(free,) random-walk step of each free log weight."""
        free = self.space.free
        if self.step_size is not None:
            return torch.full((len(free),), float(self.step_size), dtype=torch.float64)
        spread = torch.log(self.particles[:, free].double()).std(0)
        return (2.38 / math.sqrt(max(1, len(free))) * spread).clamp(min=0.05, max=self.space.log_max)

    def log_likelihood(self, w: torch.Tensor, observations: list[Observation] | None = None) -> torch.Tensor:
        """(n,) log-likelihood of weights w (n, dim) under `observations` (default: the belief's)."""
        full = self.space.full(w.double())
        out = torch.zeros(w.shape[0], dtype=torch.float64)
        for obs in self.observations if observations is None else observations:
            out = out + obs.log_likelihood(full)
        return out

    def log_posterior(self, w: torch.Tensor) -> torch.Tensor:
        """(n,) unnormalised log posterior of weights w (n, dim)."""
        return self.space.log_prior(w) + self.log_likelihood(w)

    def set_evidence(self, observations: list[Observation], rng: np.random.Generator) -> float:
        """Make `observations` the belief's evidence: importance weights new / old likelihood,
        resampling, MH moves. Returns the effective sample size of the importance weights."""
        observations = list(observations)
        logw = self.log_likelihood(self.particles, observations) - self.log_likelihood(self.particles)
        self.observations = observations
        p = torch.softmax(logw, 0).numpy()
        ess = float(1.0 / (p ** 2).sum())
        if self.inference == "mcmc":
            self.rerun_mcmc(rng)
            return ess
        scale = self._steps()  # from the spread before resampling, which may collapse it
        idx = rng.choice(self.n, size=self.n, p=p / p.sum())
        self.particles = self.particles[idx]
        self._move(rng, self.mcmc_steps, scale)
        return ess

    def update(self, obs: Observation, rng: np.random.Generator) -> float:
        """Add one observation (independent evidence); returns the update's ESS."""
        return self.set_evidence(self.observations + [obs], rng)

    def _move(self, rng: np.random.Generator, steps: int, scale: torch.Tensor | None = None) -> float:
        """Random-walk MH on the free log weights; returns the acceptance rate."""
        free = self.space.free
        cur = self.particles.clone()
        lp = self.log_posterior(cur)
        scale = self._steps() if scale is None else scale
        accepted = 0
        for _ in range(steps):
            prop = cur.clone()
            noise = torch.tensor(rng.normal(0, 1, size=(self.n, len(free))), dtype=cur.dtype) * scale
            prop[:, free] = cur[:, free] * torch.exp(noise)
            lq = self.log_posterior(prop)
            # uniform prior on log w: the random walk is symmetric in log space
            take = torch.tensor(np.log(rng.uniform(size=self.n)), dtype=lq.dtype) < (lq - lp)
            cur[take] = prop[take]
            lp = torch.where(take, lq, lp)
            accepted += int(take.sum())
        self.particles = cur
        return accepted / max(1, steps * self.n)

    def rerun_mcmc(self, rng: np.random.Generator) -> float:
        """Replace the particles by fresh MH chains on all the evidence (rdb-cl's inference);
        returns the acceptance rate. The step variance decays with the environments designed."""
        n_envs = max([len(self.observations)] + [o.n_envs for o in self.observations])
        var = self.mcmc_proposal_var * self.mcmc_decay ** max(0, n_envs - 1)
        self.particles, rate = mcmc_sample(self.log_posterior, self.space, self.n, rng,
                                           chains=self.mcmc_chains, warmup=self.mcmc_warmup,
                                           proposal_var=var, thin=self.mcmc_thin, init=self.mcmc_init)
        return rate

    def entropy(self, method: str = "exact", bins: int = 200) -> float:
        """Entropy of the (equally weighted) particles: exact (log N of the particle set) or
        rdb-cl's per-feature histogram estimate (`histogram_entropy`)."""
        logw = torch.zeros(self.n, dtype=torch.float64)
        if method == "histogram":
            return float(histogram_entropy(logw, torch.log(self.particles[:, self.space.free]), bins,
                                           self.space.log_max))
        return float(entropy(logw))

    def reinfer(self, space: WeightSpace, observations: list[Observation],
                rng: np.random.Generator, steps: int = 200) -> float:
        """Replace the belief by one over `space` (e.g. with a new feature) given all the
        evidence `observations` (recomputed in that space): particles from the prior, tempered
        in one observation at a time by SIR, then `steps` MH moves. Returns the acceptance rate."""
        self.space = space
        if self.inference == "mcmc":
            self.observations = list(observations)
            return self.rerun_mcmc(rng)
        self.particles = space.sample_prior(self.n, rng)
        self.observations = []
        for i in range(len(observations)):
            self.set_evidence(observations[:i + 1], rng)
        return self._move(rng, steps)

    def mean(self) -> torch.Tensor:
        """(dim,) posterior mean of the weights."""
        return self.particles.mean(0)

    def map(self) -> torch.Tensor:
        """(dim,) the particle of highest posterior density."""
        return self.particles[int(torch.argmax(self.log_posterior(self.particles)))]

    def percentile(self, w: torch.Tensor) -> float:
        """Fraction of particles whose posterior density is below that of weights w (dim,):
        near 1 when w sits where the belief is densest, near 0 when the belief has left it.

        Plans depend on the direction of w only, and with no unit feature the likelihood also
        on its scale; w is therefore scored at its best scale c * w over the prior's range.
        """
        lp = self.log_posterior(self.particles)
        w = w.double()[None]
        if self.space.unit is None:
            c = torch.exp(torch.linspace(-self.space.log_max, self.space.log_max, 121, dtype=torch.float64))
            w = c[:, None] * w
        return float((lp < self.log_posterior(w).max()).double().mean())

    def summary(self) -> dict:
        lp = self.log_posterior(self.particles)
        mean, std = self.particles.mean(0), self.particles.std(0)
        return {
            "features": list(self.space.names),
            "n_particles": self.n,
            "n_observations": len(self.observations),
            "mean": {n: float(v) for n, v in zip(self.space.names, mean)},
            "std": {n: float(v) for n, v in zip(self.space.names, std)},
            "map": {n: float(v) for n, v in zip(self.space.names, self.map())},
            "log_posterior_max": float(lp.max()),
            "unique_particles": int(torch.unique(self.particles, dim=0).shape[0]),
        }
