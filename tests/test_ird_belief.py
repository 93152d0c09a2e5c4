"""The particle belief: designer likelihood, SIR + MH updates, concentration on w*, new features."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from hrirobust.envs.driving import core
from hrirobust.ird.belief import (
    Observation,
    ParticleBelief,
    WeightSpace,
    designer_log_likelihood,
    entropy,
)


def _choice_world(rng, n_envs=20, n_options=40):
    """Each environment offers a finite set of trajectories (their feature sums); the
    'planner' of weights w picks the one w rates highest. Stands in for planning."""
    return [torch.tensor(rng.normal(0, 2.0, size=(n_options, 6)), dtype=torch.float32) for _ in range(n_envs)]


def _best(options: torch.Tensor, w_full: torch.Tensor) -> torch.Tensor:
    return options[torch.argmax(w_full @ options.T, dim=1)]  # (n, 6)


def test_likelihood_is_a_normalised_softmax_over_proxy_and_normaliser():
    w = torch.tensor([[1.0, 2.0, 0.5, 1.0, 1.0, 1.0]])
    proxy = torch.tensor([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    norm = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]])
    ll = designer_log_likelihood(w, proxy, norm, beta=1.0)[0, 0]
    expected = 1.0 - math.log((math.exp(1.0) + math.exp(0.0) + math.exp(2.0)) / 3)
    assert float(ll) == pytest.approx(expected, rel=1e-5)
    assert float(ll) <= math.log(3) + 1e-6


def test_prior_is_uniform_on_log_weights_with_car_as_unit(rng):
    space = WeightSpace()
    w = space.sample_prior(4000, rng)
    assert torch.all(w[:, space.names.index("car")] == 1.0)
    lw = torch.log(w[:, space.free])
    assert lw.abs().max() <= space.log_max
    assert lw.mean().abs() < 0.05
    assert torch.isfinite(space.log_prior(w)).all()
    out = w[:1].clone()
    out[0, 0] = math.exp(space.log_max + 0.1)
    assert space.log_prior(out)[0] == -math.inf


def test_belief_concentrates_on_w_star_when_the_designer_is_rational(rng):
    space = WeightSpace()
    w_star = space.full(core.true_weights()[None])
    worlds = _choice_world(rng)
    norm = space.full(space.sample_prior(64, rng))
    belief = ParticleBelief.from_prior(space, 400, rng)
    prior_err = (torch.log(belief.particles[:, space.free]) - torch.log(w_star[0, space.free])).abs().mean()
    prior_std = torch.log(belief.particles[:, space.free]).std(0).mean()
    for options in worlds:  # the rational designer answers with w* itself
        belief.update(Observation(_best(options, w_star)[0], _best(options, norm), beta=1.0), rng)
    log_p = torch.log(belief.particles[:, space.free])
    err = (log_p.mean(0) - torch.log(w_star[0, space.free])).abs().mean()
    assert err < 0.5 * prior_err
    assert log_p.std(0).mean() < 0.6 * prior_std
    assert belief.summary()["unique_particles"] > 50  # MH moves keep the particles distinct
    # the true weights are more probable than the prior's centre
    centre = torch.ones(1, 6)
    assert belief.log_posterior(w_star) > belief.log_posterior(centre)


def test_adding_a_feature_reinfers_over_the_augmented_space(rng):
    small = WeightSpace(("speed", "control", "lane", "car", "fence"))
    big = small.with_feature("obstacle")
    assert big.names == core.FEATURES and big.dim == 6
    w_star = big.full(big.project(core.true_weights()[None]))
    worlds = _choice_world(rng, n_envs=12)
    norm_small = small.full(small.sample_prior(48, rng))
    belief = ParticleBelief.from_prior(small, 200, rng)
    for options in worlds[:6]:
        proxy = small.full(small.from_full(w_star))  # the designer ignores the obstacle feature
        belief.update(Observation(_best(options, proxy)[0], _best(options, norm_small)), rng)
    assert belief.particles.shape == (200, 5)
    norm_big = big.full(big.sample_prior(48, rng))
    obs = [Observation(_best(o, w_star)[0], _best(o, norm_big)) for o in worlds]
    acc = belief.reinfer(big, obs, rng, steps=50)
    assert belief.particles.shape == (200, 6) and 0 < acc < 1
    assert len(belief.observations) == len(worlds)
    assert torch.isfinite(belief.log_posterior(belief.particles)).all()


def test_entropy_of_uniform_and_peaked():
    assert float(entropy(torch.zeros(8))) == pytest.approx(math.log(8))
    assert float(entropy(torch.tensor([0.0, -1e9, -1e9]))) == pytest.approx(0.0, abs=1e-6)


def test_update_is_reproducible():
    a, b = (ParticleBelief.from_prior(WeightSpace(), 50, np.random.default_rng(1)) for _ in range(2))
    obs = Observation(torch.ones(6), torch.zeros(3, 6))
    a.update(obs, np.random.default_rng(2))
    b.update(obs, np.random.default_rng(2))
    assert torch.equal(a.particles, b.particles)
