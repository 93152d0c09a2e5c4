"""The one design loop both ird verbs run, its state, and the ird configs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hrirobust.core.config import resolve_config
from hrirobust.core.errors import UsageError
from hrirobust.envs.driving import core
from hrirobust.ird.designer import Designer, DesignQuery
from hrirobust.ird.experiment import ExperimentConfig
from hrirobust.ird.history import Design, History
from hrirobust.ird.loop import DesignConfig, DesignState, design_loop, propose
from hrirobust.ird.planner import FeatureSumCache

TINY = DesignConfig(particles=6, candidates=3, normalizers=3, mcmc_steps=2, plan_iterations=3)
ENV = torch.tensor([0.0, 0.75, -0.13, 1.0, 0.13, 0.5, -0.13, 1.5])


@pytest.fixture(autouse=True)
def _eager(monkeypatch):
    monkeypatch.setenv("HRIROBUST_NO_COMPILE", "1")  # tiny plans: compiling would dominate


class Scripted:
    """Answers the true weights `n` times, then stops; records what it was asked."""

    def __init__(self, n: int):
        self.n, self.queries = n, []

    def respond(self, query: DesignQuery) -> dict[str, float] | None:
        self.queries.append(query)
        return dict(core.TRUE_WEIGHTS) if len(self.queries) <= self.n else None


def _cache():
    return FeatureSumCache(TINY.planner())


@pytest.mark.parametrize("mode", ["joint", "independent"])
def test_the_loop_asks_updates_and_proposes_until_the_designer_stops(mode):
    designer = Scripted(2)
    assert isinstance(designer, Designer)
    state = DesignState.start(TINY, np.random.default_rng(0), _cache(), mode)
    proposals, answers = [], []
    pictures = iter(["a.png", "b.png", "c.png"])
    design_loop(designer, state, "random", np.random.default_rng(1), rounds=5,
                on_proposal=lambda p: (proposals.append(p), next(pictures))[1],
                on_answer=lambda s, ess: answers.append((len(s.history.designs), ess)))
    # two answers, then a third proposal the designer declines
    assert len(designer.queries) == 3 and len(proposals) == 3
    assert [n for n, _ in answers] == [1, 2] and all(0 < ess <= TINY.particles + 1e-9 for _, ess in answers)
    assert [str(q.picture) for q in designer.queries] == ["a.png", "b.png", "c.png"]
    for k, (q, p) in enumerate(zip(designer.queries, proposals)):
        assert torch.equal(q.envs[-1], p.env) and q.suggestion == p.map_weights
        assert q.envs.shape[0] == (k + 1 if mode == "joint" else 1)
    # joint mode: the newest joint proxy replaces the earlier ones (rdb-cl); independent: all count
    assert len(state.history.designs) == 2 and len(state.belief.observations) == (1 if mode == "joint" else 2)
    if mode == "joint":
        assert state.belief.observations[0].n_envs == 2
    assert state.history.mode == mode


def test_a_first_environment_is_asked_about_before_any_proposal():
    designer = Scripted(1)
    state = DesignState.start(TINY, np.random.default_rng(0), _cache())
    proposed = []
    design_loop(designer, state, "difficulty", np.random.default_rng(1), rounds=1, first_env=ENV,
                on_proposal=proposed.append)
    assert not proposed and torch.equal(designer.queries[0].envs, ENV[None])
    assert designer.queries[0].suggestion is None
    assert torch.equal(state.history.designs[0].env, ENV)


def test_the_state_grows_as_from_history_rebuilds_it():
    """Observing designs one by one gives the belief `from_history` builds from them."""
    w5 = {k: v for k, v in core.TRUE_WEIGHTS.items() if k != "obstacle"}
    envs = [ENV, torch.tensor([0.13, 0.25, -0.13, 1.0, 0.13, 0.5, -0.13, 1.5])]
    hist = History("independent", (Design(envs[0], w5), Design(envs[1], dict(core.TRUE_WEIGHTS))))
    rebuilt = DesignState.from_history(hist, TINY, np.random.default_rng(5), _cache())
    rng = np.random.default_rng(5)
    grown = DesignState.start(TINY, rng, _cache(), "independent", tuple(w5))
    for d in hist.designs:
        grown.observe(d.env, d.weights, rng)
    assert grown.space.names == rebuilt.space.names == core.FEATURES  # the second design added obstacle
    assert torch.equal(grown.belief.particles, rebuilt.belief.particles)
    assert torch.equal(grown.norm_full, rebuilt.norm_full)
    p1 = rebuilt.propose("random", np.random.default_rng(9))
    p2 = propose(hist, "random", TINY, np.random.default_rng(5), _cache())
    assert p1.scores.shape == p2.scores.shape == (TINY.candidates,)


def test_experiment_config_has_a_nested_design_section(tmp_path):
    cfg = resolve_config(ExperimentConfig, None, ["design.particles=7", "seeds=2"], **{"design.candidates": 5})
    assert cfg.design == DesignConfig(particles=7, candidates=5) and cfg.seeds == 2
    f = tmp_path / "c.yaml"
    f.write_text("design:\n  normalizers: 9\nmethods: [random]\n")
    cfg = resolve_config(ExperimentConfig, f)
    assert cfg.design.normalizers == 9 and cfg.methods == ("random",)
    with pytest.raises(UsageError, match="unknown config key 'design.particels'"):
        resolve_config(ExperimentConfig, None, ["design.particels=3"])


@pytest.mark.parametrize("cls, kwargs, match", [
    (DesignConfig, {"particles": 1}, "'particles' = 1 must be at least 2"),
    (DesignConfig, {"candidates": 0}, "'candidates'"),
    (DesignConfig, {"mcmc_steps": -1}, "'mcmc_steps'"),
    (ExperimentConfig, {"methods": ("oracle",)}, "'oracle'; choose from infogain"),
    (ExperimentConfig, {"modes": ("both",)}, "'modes'"),
    (ExperimentConfig, {"seeds": 0}, "'seeds'"),
    (ExperimentConfig, {"iterations": -1}, "'iterations'"),
    (ExperimentConfig, {"designer": "psychic"}, "'designer'"),
    (DesignConfig, {"unit": "sped"}, "'unit'"),
    (DesignConfig, {"designer_beta": 0}, "'designer_beta'"),
])
def test_bad_ird_configs_are_usage_errors(cls, kwargs, match):
    with pytest.raises(UsageError, match=match):
        cls(**kwargs)


def test_a_unit_feature_the_weights_lack_is_a_usage_error():
    cfg = DesignConfig(particles=6, candidates=3, normalizers=3, unit="car")
    with pytest.raises(UsageError, match="unit feature 'car'"):
        DesignState.start(cfg, np.random.default_rng(0), _cache(), names=("speed", "lane"))


def _small_run(designer: str, designer_beta: float = 0.1, seeds: int = 1, iterations: int = 3):
    from hrirobust.ird.experiment import run_experiment

    cfg = ExperimentConfig(methods=("random",), modes=("independent",), iterations=iterations, seeds=seeds,
                           deploy=12, designer=designer, designer_beta=designer_beta, regret_samples=8,
                           ratio_particles=2, design=DesignConfig(particles=64, candidates=2, normalizers=32,
                                                                  mcmc_steps=10, plan_iterations=60))
    rows = run_experiment(cfg)
    return np.array([[r["regret_samples"] for r in rows if r["seed"] == s] for s in range(seeds)])


def test_an_oracle_designer_drives_regret_down_with_the_real_planner():
    """The sanity mode: when every answer is w*, regret of posterior samples must fall."""
    reg = _small_run("oracle")[0]
    assert reg[-1] < 0.6 * reg[0]
    assert reg[1:].mean() < reg[0]


@pytest.mark.slow
def test_an_informative_designer_makes_regret_fall_on_average():
    """beta = 2 / |M|: noisy but informative answers; averaged over seeds, the regret of
    posterior samples falls as designs accumulate (the first against the last iterations)."""
    reg = _small_run("simulated", designer_beta=2.0, seeds=3, iterations=4).mean(0)
    assert reg[-2:].mean() < reg[0]


def test_joint_mode_counts_every_independent_draw_of_the_latest_joint_designer():
    """rdb-cl's joint protocol: |M| independent draws from the designer on M_0..M_i replace the
    earlier evidence; the history records the first as the design."""
    from hrirobust.ird.designer import SimulatedDesigner

    state = DesignState.start(TINY, np.random.default_rng(0), _cache(), "joint")
    sim = SimulatedDesigner(core.TRUE_WEIGHTS, state.space, state.cache, np.random.default_rng(1),
                            pool=state.space.from_full(state.norm_full), draws_per_env=True)
    state.joint_draws = True
    design_loop(sim, state, "random", np.random.default_rng(2), rounds=3, first_env=ENV)
    assert len(state.history.designs) == 3
    assert len(state.belief.observations) == 3 and all(o.n_envs == 3 for o in state.belief.observations)
    assert state.extra_draws == []
