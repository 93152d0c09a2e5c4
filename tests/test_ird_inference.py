"""rdb-cl's inference as options (issue 31 item 2): fresh MH chains over the belief beside
resample-move, and histogram entropy beside the exact particle entropy."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from helpers import TINY_IRD_ARGS, one_line_error

from hrirobust.core.artifacts import load_artifact
from hrirobust.core.errors import UsageError
from hrirobust.envs.driving import core
from hrirobust.ird.belief import (
    Observation,
    ParticleBelief,
    WeightSpace,
    entropy,
    histogram_entropy,
    mcmc_sample,
)
from hrirobust.ird.loop import DesignConfig, DesignState

ENV = {"car0": [0.0, 0.75], "car1": [-0.13, 1.0], "cone0": [0.13, 0.5], "cone1": [-0.13, 1.5]}


@pytest.fixture(autouse=True)
def _eager(monkeypatch):
    monkeypatch.setenv("HRIROBUST_NO_COMPILE", "1")


def _gaussian(space: WeightSpace, means, stds):
    """log posterior: the prior times a Gaussian on each free log weight."""
    free = space.free
    mu, sd = torch.tensor(means, dtype=torch.float64), torch.tensor(stds, dtype=torch.float64)

    def log_post(w):
        z = (torch.log(w[:, free]) - mu) / sd
        return space.log_prior(w) - 0.5 * (z ** 2).sum(1)
    return log_post


def test_mcmc_many_chains_sample_a_known_2d_gaussian_posterior():
    space = WeightSpace(("car", "speed", "lane"), unit="car")
    rng = np.random.default_rng(0)
    w, rate = mcmc_sample(_gaussian(space, [1.0, -2.0], [0.5, 1.0]), space, 4000, rng,
                          chains=4000, warmup=150, proposal_var=0.5)
    assert w.shape == (4000, 3) and w.dtype == torch.float64 and 0.2 < rate < 0.9
    assert torch.all(w[:, space.names.index("car")] == 1.0)  # the unit never moves
    lw = torch.log(w[:, space.free])
    assert lw.mean(0).tolist() == pytest.approx([1.0, -2.0], abs=0.06)
    assert lw.var(0).tolist() == pytest.approx([0.25, 1.0], rel=0.1)


def test_mcmc_one_chain_with_rdb_cl_schedule_samples_a_1d_gaussian():
    space = WeightSpace(("car", "speed"), unit="car")
    # rdb-cl: one chain, proposal variance 2, warmup 25; thinned here to tame autocorrelation
    w, _ = mcmc_sample(_gaussian(space, [2.0], [1.0]), space, 3000, np.random.default_rng(1),
                       chains=1, warmup=25, proposal_var=2.0, thin=4)
    lw = torch.log(w[:, space.free[0]])
    assert float(lw.mean()) == pytest.approx(2.0, abs=0.15)
    assert float(lw.var()) == pytest.approx(1.0, rel=0.2)


def test_mcmc_respects_the_prior_box():
    """With a flat likelihood the samples are the prior: log w uniform on [-L, L]."""
    space = WeightSpace(("car", "speed"), log_max=1.5, unit="car")
    w, _ = mcmc_sample(space.log_prior, space, 4000, np.random.default_rng(2), chains=4000,
                       warmup=200, proposal_var=1.0)
    lw = torch.log(w[:, space.free[0]])
    assert float(lw.abs().max()) <= 1.5 + 1e-9
    assert float(lw.mean()) == pytest.approx(0.0, abs=0.05)
    assert float(lw.var()) == pytest.approx(1.5 ** 2 / 3, rel=0.08)


def test_mcmc_starts_at_the_origin_or_at_prior_draws():
    space = WeightSpace(("car", "speed", "lane"), unit="car")
    flat = space.log_prior
    at0, _ = mcmc_sample(flat, space, 20, np.random.default_rng(0), chains=20, warmup=0, proposal_var=1e-12)
    assert torch.allclose(at0, torch.ones_like(at0), atol=1e-4)  # rdb-cl: log w = 0
    drawn, _ = mcmc_sample(flat, space, 20, np.random.default_rng(0), chains=20, warmup=0,
                           proposal_var=1e-12, init="prior")
    assert float(torch.log(drawn[:, space.free]).abs().mean()) > 3.0
    with pytest.raises(UsageError, match="mcmc_init"):
        DesignConfig(mcmc_init="map")


def _obs(rng):
    norm = torch.tensor(rng.normal(0, 1, size=(8, 6)), dtype=torch.float64)
    return Observation(norm[0].clone(), norm, 1)


def test_belief_with_mcmc_reruns_chains_on_all_the_evidence_reproducibly():
    space = WeightSpace(unit="car")
    b = [ParticleBelief.from_prior(space, 50, np.random.default_rng(3), inference="mcmc", mcmc_chains=5)
         for _ in range(2)]
    obs = [_obs(np.random.default_rng(4)), _obs(np.random.default_rng(5))]
    for x in b:
        x.set_evidence(obs, np.random.default_rng(6))
    assert torch.equal(b[0].particles, b[1].particles) and b[0].particles.shape == (50, 6)
    assert torch.isfinite(b[0].log_posterior(b[0].particles)).all()
    assert len(b[0].observations) == 2
    with pytest.raises(ValueError, match="inference"):
        ParticleBelief.from_prior(space, 5, np.random.default_rng(0), inference="gibbs")


def test_histogram_entropy_of_a_uniform_prior_sample():
    space = WeightSpace(("car", "speed", "lane"), log_max=15.0, unit="car")
    w = space.sample_prior(40000, np.random.default_rng(7))
    h = histogram_entropy(torch.zeros(w.shape[0]), torch.log(w[:, space.free]), 200, 15.0)
    assert float(h) == pytest.approx(2 * math.log(30.0), abs=0.02)  # two uniforms on [-15, 15]


def test_histogram_entropy_of_two_point_distributions():
    delta = 30.0 / 200
    vals = torch.tensor([[-5.0]] * 10 + [[5.0]] * 30, dtype=torch.float64)
    equal = histogram_entropy(torch.zeros(40), vals, 200, 15.0)
    assert float(equal) == pytest.approx(-(0.25 * math.log(0.25) + 0.75 * math.log(0.75)) + math.log(delta))
    # reweighted to one half each (columns are distributions, as information gain uses them)
    logw = torch.stack([torch.zeros(40), torch.tensor([math.log(3.0)] * 10 + [0.0] * 30)], 1)
    both = histogram_entropy(logw, vals, 200, 15.0)
    assert both.shape == (2,) and float(both[0]) == pytest.approx(float(equal))
    assert float(both[1]) == pytest.approx(math.log(2) + math.log(delta))
    # exact entropy of the same particle set ignores where the particles are
    assert float(entropy(torch.zeros(40))) == pytest.approx(math.log(40))


def test_belief_entropy_methods():
    b = ParticleBelief.from_prior(WeightSpace(unit="car"), 64, np.random.default_rng(8))
    assert b.entropy() == pytest.approx(math.log(64))
    assert b.entropy("histogram", 10) < 5 * math.log(30.0) + 1e-9


@pytest.mark.parametrize("key, value, needle", [
    ("inference", "gibbs", "'inference'"), ("entropy", "kde", "'entropy'"),
    ("mcmc_chains", 0, "'mcmc_chains'"), ("entropy_bins", 0, "'entropy_bins'"),
])
def test_design_config_refuses_bad_inference_settings(key, value, needle):
    with pytest.raises(UsageError, match=needle):
        DesignConfig(**{key: value})


def test_design_state_carries_the_options_to_the_belief():
    cfg = DesignConfig(particles=6, candidates=2, normalizers=3, plan_iterations=3, inference="mcmc",
                       mcmc_chains=3, entropy="histogram", entropy_bins=20)
    state = DesignState.start(cfg, np.random.default_rng(0))
    assert state.belief.inference == "mcmc" and state.belief.mcmc_chains == 3
    prop = state.propose("infogain", np.random.default_rng(1))
    assert prop.scores.shape == (2,) and torch.isfinite(prop.scores).all()


def test_propose_end_to_end_with_mcmc_and_histogram(tmp_path, cli):
    import yaml
    p = tmp_path / "design.yaml"
    p.write_text(yaml.safe_dump({"mode": "joint", "designs": [{"env": ENV, "weights": dict(core.TRUE_WEIGHTS)}]}))
    code, _, err = cli("ird-propose", "--history", p, "--method", "infogain", "--out", tmp_path / "next",
                       "--format", "json", *TINY_IRD_ARGS, "--set", "inference=mcmc",
                       "--set", "entropy=histogram", "--set", "mcmc_chains=2")
    assert code == 0, err
    assert load_artifact(tmp_path / "next", kind="ird-proposal").load_json("posterior.json")["n_observations"] == 1
    code, _, err = cli("ird-propose", "--history", p, "--out", tmp_path / "bad", *TINY_IRD_ARGS,
                       "--set", "inference=gibbs")
    one_line_error(code, err, "inference")


def test_experiment_end_to_end_with_mcmc_and_histogram(tmp_path, cli):
    code, _, err = cli("ird-experiment", "--methods", "infogain", "--mode", "both", "--iterations", "1",
                       "--seeds", "1", "--deploy", "3", "--particles", "4", "--candidates", "2",
                       "--set", "design.plan_iterations=3", "--set", "design.normalizers=3",
                       "--set", "designer_pool=4", "--set", "ratio_particles=2", "--set", "ratio_deploy=2",
                       "--set", "design.inference=mcmc", "--set", "design.entropy=histogram",
                       "--set", "design.entropy_bins=50", "--out", tmp_path / "exp", "--format", "json")
    assert code == 0, err
    art = load_artifact(tmp_path / "exp", kind="ird-experiment")
    assert len(art.load_csv("results.csv")) == 2 * 2  # modes x (initial + 1 proposal)


def test_resume_record_is_unchanged_at_the_default_options():
    """Runs cut short before these options existed still resume; a non-default one is recorded."""
    import dataclasses

    from hrirobust.ird.experiment import ExperimentConfig, _fingerprint

    cfg = ExperimentConfig()
    assert "inference" not in _fingerprint(cfg) and "entropy_bins" not in _fingerprint(cfg)
    other = dataclasses.replace(cfg, design=DesignConfig(inference="mcmc"))
    assert '"inference": "mcmc"' in _fingerprint(other)
