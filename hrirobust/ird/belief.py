"""A particle belief over the true reward weights w*, from proxy rewards (thesis §4.2).

Weights live on named features (a subset of the driving features; the rest weigh zero). As in
the original code, one feature (`car`) is the unit: its weight is fixed at 1, and the prior is
uniform on the logarithm of every other weight in [-log_max, log_max].

The designer model (eq. 4.1) makes a proxy w~ designed on environments M evidence about w*:

    P(w~ | w*, M) = exp(beta * w* . Phi(w~, M)) / Z(w*, M),    Phi(w, M) = sum_i sum_t phi(xi_{w, M_i})

with Z estimated from K normaliser weights w^_k drawn from the prior, planned on the same
environments; the candidate's own term is included in the sum (thesis §4.3, "we include the
candidate w ..."). Every observation is therefore two arrays of feature sums, and the
likelihood of any w is a pair of dot products: no planning per particle.

The belief is N_p particles; an update is sequential importance resampling followed by a few
Metropolis-Hastings moves on the full posterior (resample-move), which keeps the particles
distinct. Adding a feature re-infers the belief over the augmented space by MCMC on all the
evidence so far.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from hrirobust.envs.driving import core

UNIT_FEATURE = "car"


@dataclasses.dataclass(frozen=True)
class WeightSpace:
    """Weights over `names` (in core.FEATURES order), `car` fixed at 1."""

    names: tuple[str, ...] = core.FEATURES
    log_max: float = 1.5
    """Prior: log of each free weight uniform in [-log_max, log_max]."""

    def __post_init__(self):
        unknown = [n for n in self.names if n not in core.FEATURES]
        if unknown:
            raise ValueError(f"unknown features {unknown}; known: {', '.join(core.FEATURES)}")
        if UNIT_FEATURE not in self.names:
            raise ValueError(f"the weight space needs the unit feature {UNIT_FEATURE!r}")
        object.__setattr__(self, "names", tuple(n for n in core.FEATURES if n in self.names))

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def free(self) -> list[int]:
        """Indices (in `names`) of the weights that are not the unit."""
        return [i for i, n in enumerate(self.names) if n != UNIT_FEATURE]

    def with_feature(self, name: str) -> WeightSpace:
        return dataclasses.replace(self, names=tuple(self.names) + (name,))

    def sample_prior(self, n: int, rng: np.random.Generator) -> torch.Tensor:
        """(n, dim) weights from the prior."""
        w = np.ones((n, self.dim))
        w[:, self.free] = np.exp(rng.uniform(-self.log_max, self.log_max, size=(n, len(self.free))))
        return torch.tensor(w, dtype=torch.float32)

    def log_prior(self, w: torch.Tensor) -> torch.Tensor:
        """(n,) 0 inside the prior's support, -inf outside."""
        lw = torch.log(w[:, self.free].clamp(min=1e-30))
        inside = (lw.abs() <= self.log_max + 1e-6).all(1)
        return torch.where(inside, 0.0, -math.inf)

    def full(self, w: torch.Tensor) -> torch.Tensor:
        """(n, 6) weights on every driving feature (zero on features outside the space)."""
        out = w.new_zeros(w.shape[0], len(core.FEATURES))
        out[:, [core.FEATURES.index(n) for n in self.names]] = w
        return out

    def from_full(self, w_full: torch.Tensor) -> torch.Tensor:
        return w_full[:, [core.FEATURES.index(n) for n in self.names]]

    def project(self, w_full: torch.Tensor) -> torch.Tensor:
        """(n, dim) weights of this space from (n, 6) full weights, scaled so car weighs 1."""
        w = self.from_full(w_full)
        return w / w[:, self.names.index(UNIT_FEATURE)].unsqueeze(1)


@dataclasses.dataclass(frozen=True)
class Observation:
    """One proxy reward as evidence: feature sums of its trajectories and of the normaliser's."""

    proxy_phi: torch.Tensor
    """(6,) Phi(w~, M): feature sums of the proxy's trajectories over its environments."""
    norm_phi: torch.Tensor
    """(K, 6) Phi(w^_k, M) for the normaliser weights on the same environments."""
    beta: float = 1.0

    def __post_init__(self):
        if self.proxy_phi.shape != (len(core.FEATURES),) or self.norm_phi.ndim != 2 \
                or self.norm_phi.shape[1] != len(core.FEATURES):
            raise ValueError("proxy_phi must be (6,) and norm_phi (K, 6)")

    def log_likelihood(self, w_full: torch.Tensor) -> torch.Tensor:
        """(n,) log P(w~ | w, M) for candidate true weights w_full (n, 6)."""
        return designer_log_likelihood(w_full, self.proxy_phi[None], self.norm_phi, self.beta)[:, 0]


def designer_log_likelihood(w_full: torch.Tensor, proxy_phi: torch.Tensor, norm_phi: torch.Tensor,
                            beta: float) -> torch.Tensor:
    """(n, m) log P(w~_j | w_i, M) for n candidates w (n, 6) and m proxies' sums (m, 6),
    sharing the normaliser sums (K, 6); the candidate's own term is inside Z."""
    a = beta * w_full @ proxy_phi.T  # (n, m)
    b = beta * w_full @ norm_phi.T  # (n, K)
    k = norm_phi.shape[0]
    lz = torch.logaddexp(a, torch.logsumexp(b, dim=1, keepdim=True)) - math.log(k + 1)
    return a - lz


def entropy(logw: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Entropy of the normalised distribution exp(logw) along `dim`."""
    logp = logw - torch.logsumexp(logw, dim=dim, keepdim=True)
    return -(logp.exp() * logp).sum(dim)


@dataclasses.dataclass
class ParticleBelief:
    """N particles over w* with the evidence that produced them."""

    space: WeightSpace
    particles: torch.Tensor
    """(N, dim) equally weighted particles."""
    observations: list[Observation] = dataclasses.field(default_factory=list)
    mcmc_steps: int = 20
    """Metropolis-Hastings moves after each resampling."""
    step_size: float = 0.15
    """Random-walk step on the log weights."""

    @classmethod
    def from_prior(cls, space: WeightSpace, n: int, rng: np.random.Generator, **kw) -> ParticleBelief:
        return cls(space, space.sample_prior(n, rng), **kw)

    @property
    def n(self) -> int:
        return self.particles.shape[0]

    def log_posterior(self, w: torch.Tensor) -> torch.Tensor:
        """(n,) unnormalised log posterior of weights w (n, dim)."""
        lp = self.space.log_prior(w)
        full = self.space.full(w)
        for obs in self.observations:
            lp = lp + obs.log_likelihood(full)
        return lp

    def update(self, obs: Observation, rng: np.random.Generator) -> float:
        """Add one observation: importance weights, resampling, MH moves. Returns the
        effective sample size of the importance weights."""
        logw = obs.log_likelihood(self.space.full(self.particles))
        self.observations.append(obs)
        p = torch.softmax(logw.double(), 0).numpy()
        ess = float(1.0 / (p ** 2).sum())
        idx = rng.choice(self.n, size=self.n, p=p / p.sum())
        self.particles = self.particles[idx]
        self._move(rng, self.mcmc_steps)
        return ess

    def _move(self, rng: np.random.Generator, steps: int) -> float:
        """Random-walk MH on the free log weights; returns the acceptance rate."""
        free = self.space.free
        cur = self.particles.clone()
        lp = self.log_posterior(cur)
        accepted = 0
        for _ in range(steps):
            prop = cur.clone()
            noise = torch.tensor(rng.normal(0, self.step_size, size=(self.n, len(free))), dtype=cur.dtype)
            prop[:, free] = cur[:, free] * torch.exp(noise)
            lq = self.log_posterior(prop)
            # uniform prior on log w: the random walk is symmetric in log space
            take = torch.tensor(np.log(rng.uniform(size=self.n)), dtype=lq.dtype) < (lq - lp)
            cur[take] = prop[take]
            lp = torch.where(take, lq, lp)
            accepted += int(take.sum())
        self.particles = cur
        return accepted / max(1, steps * self.n)

    def reinfer(self, space: WeightSpace, observations: list[Observation],
                rng: np.random.Generator, steps: int = 200) -> float:
        """Replace the belief by one over `space` (e.g. with a new feature) given all the
        evidence `observations` (recomputed in that space): particles from the prior, tempered
        in one observation at a time by SIR, then `steps` MH moves. Returns the acceptance rate."""
        self.space = space
        self.particles = space.sample_prior(self.n, rng)
        self.observations = []
        for obs in observations:
            self.update(obs, rng)
        return self._move(rng, steps)

    def mean(self) -> torch.Tensor:
        """(dim,) posterior mean of the weights."""
        return self.particles.mean(0)

    def map(self) -> torch.Tensor:
        """(dim,) the particle of highest posterior density."""
        return self.particles[int(torch.argmax(self.log_posterior(self.particles)))]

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
