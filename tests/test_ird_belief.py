"""The particle belief: designer likelihood, SIR + MH updates, concentration on w*, new features."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from hrirobust.envs.driving import core
from hrirobust.ird.belief import Observation, ParticleBelief, WeightSpace, entropy
from hrirobust.ird.likelihood import DesignerModel

COMPACT = WeightSpace(log_max=1.5, unit="car")  # the former prior: a narrow box, car fixed at 1
RATIONAL = DesignerModel(beta_scale=1.0)


def _choice_world(rng, n_envs=20, n_options=40):
    """Each environment offers a finite set of trajectories (their feature sums); the
    'planner' of weights w picks the one w rates highest. Stands in for planning."""
    return [torch.tensor(rng.normal(0, 2.0, size=(n_options, 6)), dtype=torch.float32) for _ in range(n_envs)]


def _best(options: torch.Tensor, w_full: torch.Tensor) -> torch.Tensor:
    return options[torch.argmax(w_full @ options.T, dim=1)]  # (n, 6)


def test_likelihood_is_a_normalised_softmax_over_proxy_and_normaliser_at_the_designer_beta():
    w = torch.tensor([[1.0, 2.0, 0.5, 1.0, 1.0, 1.0]])
    proxy = torch.tensor([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    norm = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]])
    for beta_scale, n_envs, exponent in ((1.0, 1, 1.0), (0.1, 1, 1.0), (0.1, 4, 1.0), (0.1, 2, 2.0)):
        b = beta_scale / n_envs
        ll = DesignerModel(beta_scale, exponent).log_likelihood(w, proxy, norm, n_envs)[0, 0]
        expected = exponent * (b - math.log((math.exp(b) + math.exp(0.0) + math.exp(2.0 * b)) / 3))
        assert float(ll) == pytest.approx(expected, rel=1e-9)
    assert float(DesignerModel(1.0).log_likelihood(w, proxy, norm, 1)[0, 0]) <= math.log(3) + 1e-9


def test_inverse_likelihood_is_the_simulated_designers_distribution(rng):
    """With the designer's pool as the normaliser, exp(log-likelihood) over the pool is the
    distribution the designer samples from (up to the candidate's own extra term in Z)."""
    model = DesignerModel(0.1)
    pool_phi = torch.tensor(rng.normal(0, 20, size=(32, 6)))
    w = torch.tensor(rng.uniform(0.5, 3, size=(1, 6)))
    p_design = torch.softmax(model.choice_logits(w[0], pool_phi, 2), 0)
    ll = model.log_likelihood(w, pool_phi, pool_phi, 2)[0]  # every pool member as the proxy
    z = torch.logsumexp(0.05 * pool_phi @ w[0], 0)
    own = torch.logaddexp(0.05 * pool_phi @ w[0], z) - z  # the extra own term, known exactly
    assert torch.allclose(ll + own - math.log(33), torch.log(p_design), atol=1e-9)


def test_prior_is_log_uniform_over_15_with_no_unit_by_default(rng):
    space = WeightSpace()
    assert space.log_max == 15.0 and space.unit is None and len(space.free) == 6
    w = space.sample_prior(4000, rng)
    lw = torch.log(w)
    assert lw.abs().max() <= 15.0 and lw.mean().abs() < 0.5
    assert torch.isfinite(space.log_prior(w)).all()
    out = w[:1].clone()
    out[0, 0] = math.exp(15.1)
    assert space.log_prior(out)[0] == -math.inf


def test_compact_prior_with_car_as_unit(rng):
    w = COMPACT.sample_prior(4000, rng)
    assert torch.all(w[:, COMPACT.names.index("car")] == 1.0)
    assert torch.log(w[:, COMPACT.free]).abs().max() <= 1.5
    assert COMPACT.project(2 * core.true_weights()[None])[0, COMPACT.names.index("car")] == 1.0


def test_belief_concentrates_on_w_star_when_the_designer_is_rational(rng):
    space = COMPACT
    w_star = space.full(core.true_weights()[None].double())
    worlds = _choice_world(rng)
    norm = space.full(space.sample_prior(64, rng))
    belief = ParticleBelief.from_prior(space, 400, rng, step_size=0.15)
    prior_err = (torch.log(belief.particles[:, space.free]) - torch.log(w_star[0, space.free])).abs().mean()
    prior_std = torch.log(belief.particles[:, space.free]).std(0).mean()
    for options in worlds:  # the rational designer answers with w* itself
        belief.update(Observation(_best(options, w_star.float())[0], _best(options, norm.float()), 1, RATIONAL), rng)
    log_p = torch.log(belief.particles[:, space.free])
    err = (log_p.mean(0) - torch.log(w_star[0, space.free])).abs().mean()
    assert err < 0.5 * prior_err
    assert log_p.std(0).mean() < 0.6 * prior_std
    assert belief.summary()["unique_particles"] > 50  # MH moves keep the particles distinct
    # the true weights are more probable than the prior's centre
    centre = torch.ones(1, 6, dtype=torch.float64)
    assert belief.log_posterior(w_star) > belief.log_posterior(centre)
    assert belief.percentile(w_star[0]) > 0.1  # the belief has not left w* behind


def test_replacing_the_evidence_reweights_by_the_likelihood_ratio(rng):
    """Joint mode replaces the joint proxy: the belief then depends on the newest only."""
    space = COMPACT
    worlds = _choice_world(rng, n_envs=2)
    w_star = space.full(core.true_weights()[None]).float()
    norm = space.full(space.sample_prior(32, rng)).float()
    obs = [Observation(_best(o, w_star)[0], _best(o, norm), 1, RATIONAL) for o in worlds]
    belief = ParticleBelief.from_prior(space, 100, rng)
    belief.update(obs[0], rng)
    belief.set_evidence([obs[1]], rng)
    assert belief.observations == [obs[1]]
    probe = space.sample_prior(5, rng)
    assert torch.allclose(belief.log_likelihood(probe), obs[1].log_likelihood(space.full(probe)))


def test_adding_a_feature_reinfers_over_the_augmented_space(rng):
    small = WeightSpace(("speed", "control", "lane", "car", "fence"), log_max=1.5, unit="car")
    big = small.with_feature("obstacle")
    assert big.names == core.FEATURES and big.dim == 6
    w_star = big.full(big.project(core.true_weights()[None])).float()
    worlds = _choice_world(rng, n_envs=12)
    norm_small = small.full(small.sample_prior(48, rng)).float()
    belief = ParticleBelief.from_prior(small, 200, rng)
    for options in worlds[:6]:
        proxy = small.full(small.from_full(w_star))  # the designer ignores the obstacle feature
        belief.update(Observation(_best(options, proxy)[0], _best(options, norm_small)), rng)
    assert belief.particles.shape == (200, 5)
    norm_big = big.full(big.sample_prior(48, rng)).float()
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
    obs = Observation(torch.ones(6) * 10, torch.zeros(3, 6))
    a.update(obs, np.random.default_rng(2))
    b.update(obs, np.random.default_rng(2))
    assert torch.equal(a.particles, b.particles)
