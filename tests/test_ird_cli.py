"""ird-propose, ird-experiment, ird-render end to end on tiny budgets; the history format."""

from __future__ import annotations

import dataclasses
import io
import json

import pytest
import torch
import yaml
from helpers import TINY_IRD_ARGS, one_line_error

from hrirobust.core.artifacts import load_artifact
from hrirobust.core.errors import UsageError
from hrirobust.envs.driving import core
from hrirobust.ird.designer import Designer, DesignQuery, TerminalDesigner, parse_weights
from hrirobust.ird.history import history_to_yaml, load_history, parse_history

ENV = {"car0": [0.0, 0.75], "car1": [-0.13, 1.0], "cone0": [0.13, 0.5], "cone1": [-0.13, 1.5]}


@pytest.fixture(autouse=True)
def _eager(monkeypatch):
    monkeypatch.setenv("HRIROBUST_NO_COMPILE", "1")  # tiny plans: compiling would dominate


def _history(tmp_path, designs, mode="joint"):
    p = tmp_path / "design.yaml"
    p.write_text(yaml.safe_dump({"mode": mode, "designs": designs}))
    return p


def test_history_round_trips(tmp_path):
    p = _history(tmp_path, [{"env": ENV, "weights": dict(core.TRUE_WEIGHTS)}])
    h = load_history(p)
    assert len(h.designs) == 1 and h.designs[0].weights == core.TRUE_WEIGHTS
    again = parse_history(yaml.safe_load(history_to_yaml(h)), "x")
    assert again.designs[0].env.tolist() == h.designs[0].env.tolist()


@pytest.mark.parametrize("bad, needle", [
    ({"env": ENV}, "designs[1] must have 'env' and 'weights'"),
    ({"env": {**ENV, "car1": [0.1]}, "weights": {"car": 1.0}}, "designs[1]: env.car1"),
    ({"env": ENV, "weights": {"car": 1.0, "sped": 2.0}}, "designs[1]: unknown feature 'sped'"),
    ({"env": ENV, "weights": {"speed": -2.0}}, "designs[1]: weights.speed must be a positive"),
])
def test_malformed_history_exits_2_naming_the_entry(tmp_path, cli, bad, needle):
    p = _history(tmp_path, [{"env": ENV, "weights": {"car": 1.0}}, bad])
    code, out, err = cli("ird-propose", "--history", p, "--out", tmp_path / "o", *TINY_IRD_ARGS)
    one_line_error(code, err, needle)
    assert not (tmp_path / "o").exists()


def test_invalid_yaml_names_the_line(tmp_path, cli):
    p = tmp_path / "design.yaml"
    p.write_text("mode: joint\ndesigns: [\n")
    code, _, err = cli("ird-propose", "--history", p, "--out", tmp_path / "o")
    assert code == 2 and "line" in err


def test_propose_writes_the_proposal_picture_and_posterior(tmp_path, cli):
    p = _history(tmp_path, [{"env": ENV, "weights": dict(core.TRUE_WEIGHTS)}])
    code, out, err = cli("ird-propose", "--history", p, "--method", "infogain", "--out", tmp_path / "next",
                         "--format", "json", *TINY_IRD_ARGS)
    assert code == 0, err
    res = json.loads(out)
    assert res["designs"] == 1
    art = load_artifact(tmp_path / "next", kind="ird-proposal")
    proposal = yaml.safe_load(art.file("proposal.yaml").read_text())
    assert set(proposal[0]["env"]) == set(ENV) and set(proposal[0]["weights"]) == set(core.FEATURES)
    assert art.file("proposal.png").read_bytes()[:4] == b"\x89PNG"
    assert art.load_json("posterior.json")["n_observations"] == 1
    assert len(art.load_csv("scores.csv")) == 2
    # the proposal, once weighted, extends the history
    h = yaml.safe_load(p.read_text())
    h["designs"] += proposal
    p.write_text(yaml.safe_dump(h))
    code, _, err = cli("ird-propose", "--history", p, "--method", "difficulty", "--out", tmp_path / "next2", *TINY_IRD_ARGS)
    assert code == 0, err
    assert load_artifact(tmp_path / "next2").meta["designs"] == 2


def test_a_design_adding_a_feature_reinfers_the_belief(tmp_path, cli):
    w5 = {k: v for k, v in core.TRUE_WEIGHTS.items() if k != "obstacle"}
    envs = [ENV, {**ENV, "car0": [0.13, 0.25]}]
    p = _history(tmp_path, [{"env": envs[0], "weights": w5}, {"env": envs[1], "weights": dict(core.TRUE_WEIGHTS)}],
                 mode="independent")
    code, _, err = cli("ird-propose", "--history", p, "--method", "random", "--out", tmp_path / "o", *TINY_IRD_ARGS)
    assert code == 0, err
    post = load_artifact(tmp_path / "o").load_json("posterior.json")
    assert post["features"] == list(core.FEATURES) and post["n_observations"] == 2


def test_interactive_loop_reads_weights_from_stdin(tmp_path, cli, monkeypatch):
    p = _history(tmp_path, [])
    answers = "speed=2 control=1 lane=1 car=1 obstacle=1 fence=2\nspeed=3\nspeed=-1 keep\n\nq\n"
    monkeypatch.setattr("sys.stdin", io.StringIO(answers))
    code, out, err = cli("ird-propose", "--history", p, "--interactive", "--out", tmp_path / "s",
                         "--method", "random", *TINY_IRD_ARGS)
    assert code == 0, err
    assert "Weights for speed, control, lane, car, obstacle, fence" in out
    assert "Using: speed=2, control=1, lane=1, car=1, obstacle=1, fence=2" in out  # echoed in full
    assert "no weight given for control" in out  # a partial answer without 'keep' is refused
    assert "weights must be positive" in out  # what the history loader would reject, refused
    assert "Stopping the design loop" in out
    h = load_history(tmp_path / "s.history.yaml")
    assert len(h.designs) == 2  # the typed weights, then the accepted estimate; q stops
    assert h.designs[0].weights["fence"] == 2.0
    rounds = sorted(p.name for p in (tmp_path / "s.rounds").iterdir())
    assert rounds == ["round001", "round002", "round003"]  # each proposal kept (the third declined)
    assert (tmp_path / "s.rounds" / "round001" / "proposal.png").exists()


def test_terminal_and_simulated_designers_share_the_interface():
    import numpy as np
    import torch

    from hrirobust.ird.belief import WeightSpace
    from hrirobust.ird.designer import SimulatedDesigner
    from hrirobust.ird.planner import FeatureSumCache, PlannerConfig

    query = DesignQuery(torch.tensor([list(sum(ENV.values(), []))]), core.FEATURES)
    out = io.StringIO()
    w = TerminalDesigner(io.StringIO("oops\nbad\nworse\n1 2 3 1 5 6\n"), out).respond(query)
    assert w == {"speed": 1.0, "control": 2.0, "lane": 3.0, "car": 1.0, "obstacle": 5.0, "fence": 6.0}
    assert "expected 6 numbers" in out.getvalue()  # bad lines are explained and asked again
    assert TerminalDesigner(io.StringIO("oops\n"), io.StringIO()).respond(query) is None  # EOF stops
    unit_q = DesignQuery(query.envs, core.FEATURES, unit="car")
    out = io.StringIO()
    w = TerminalDesigner(io.StringIO("1 2 3 4 5 6\n1 2 3 1 5 6\n"), out).respond(unit_q)
    assert "car is the unit weight" in out.getvalue() and w["car"] == 1.0
    assert parse_weights("speed=3 keep", ("speed", "car"), default={"speed": 1.0, "car": 1.0}) == \
        {"speed": 3.0, "car": 1.0}
    cache = FeatureSumCache(PlannerConfig(iterations=3, compile="off"))
    sim = SimulatedDesigner(core.TRUE_WEIGHTS, WeightSpace(), cache, np.random.default_rng(0), pool_size=5)
    assert isinstance(sim, Designer) and isinstance(TerminalDesigner(), Designer)
    w = sim.respond(query)
    assert set(w) == set(core.FEATURES) and all(v > 0 for v in w.values())
    with pytest.raises(ValueError, match="missing weights"):
        parse_weights("speed=1", core.FEATURES)


def test_render_plans_and_draws(tmp_path, cli):
    env = tmp_path / "env.yaml"
    env.write_text(yaml.safe_dump({"env": ENV}))
    code, out, err = cli("ird-render", "--env", env, "--weights", "true;speed=1,car=1,lane=3",
                         "--out", tmp_path / "e.png", "--format", "json")
    assert code == 0, err
    assert (tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"
    assert "true_reward[true w*]" in json.loads(out)
    code, _, err = cli("ird-render", "--env", env, "--weights", "speed=abc", "--out", tmp_path / "f.png")
    assert code == 2 and "--weights" in err


def test_experiment_end_to_end(tmp_path, cli):
    code, out, err = cli("ird-experiment", "--methods", "infogain,random", "--mode", "joint", "--iterations", "1",
                         "--seeds", "2", "--deploy", "3", "--particles", "4", "--candidates", "2",
                         "--set", "design.plan_iterations=3", "--set", "design.normalizers=3",
                         "--set", "designer_pool=4", "--set", "ratio_particles=2", "--set", "ratio_deploy=2",
                         "--out", tmp_path / "exp", "--format", "json")
    assert code == 0, err
    art = load_artifact(tmp_path / "exp", kind="ird-experiment")
    rows = art.load_csv("results.csv")
    assert len(rows) == 2 * 2 * 2  # methods x seeds x (initial + 1 proposal)
    assert {r["method"] for r in rows} == {"infogain", "random"}
    assert art.file("regret.png").exists() and art.load_csv("tests.csv")
    assert not (tmp_path / ".exp.partial").exists()
    code, _, err = cli("ird-experiment", "--methods", "oracle", "--out", tmp_path / "x")
    assert code == 2 and "oracle" in err


def test_parse_history_rejects_unknown_keys():
    with pytest.raises(UsageError, match="unknown key"):
        parse_history({"mode": "joint", "designz": []}, "h")



def test_experiment_resumes_finished_seeds_after_a_kill(tmp_path, cli, monkeypatch):
    from hrirobust.ird import experiment

    def args(out):
        return ["ird-experiment", "--methods", "infogain,random", "--mode", "joint", "--iterations", "1",
                "--seeds", "2", "--deploy", "3", "--particles", "4", "--candidates", "2",
                "--set", "design.plan_iterations=3", "--set", "design.normalizers=3", "--set", "designer_pool=4",
                "--set", "ratio_particles=2", "--set", "ratio_deploy=2", "--out", out, "--format", "json"]

    code, _, err = cli(*args(tmp_path / "whole"))
    assert code == 0, err
    real, ran = experiment.run_seed, []

    def killed_at_seed_1(a):
        ran.append(a[1])
        if a[1] == 1:
            raise KeyboardInterrupt  # the run dies after seed 0 finished
        return real(a)

    monkeypatch.setattr(experiment, "run_seed", killed_at_seed_1)
    with pytest.raises(KeyboardInterrupt):
        experiment.write_experiment(tmp_path / "exp", _cfg_from_cli(cli, tmp_path))
    partial = tmp_path / ".exp.partial"
    assert (partial / "seed0.jsonl").exists() and not (tmp_path / "exp").exists()
    (partial / "seed1.jsonl").write_text('{"mode": "joint"', encoding="utf-8")  # cut off mid-line
    ran.clear()
    monkeypatch.setattr(experiment, "run_seed", lambda a: ran.append(a[1]) or real(a))
    code, _, err = cli(*args(tmp_path / "exp"))
    assert code == 0, err
    assert ran == [1]  # seed 0 kept, seed 1 (unfinished) run again
    art = load_artifact(tmp_path / "exp", kind="ird-experiment")
    assert art.manifest["metrics"]["resumed_seeds"] == [0] and not partial.exists()
    drop = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    whole = load_artifact(tmp_path / "whole", kind="ird-experiment").load_csv("results.csv")
    assert drop(art.load_csv("results.csv")) == drop(whole)  # same rows as the run never killed
    # another config does not reuse them
    partial.mkdir()
    (partial / "config.json").write_text("{}", encoding="utf-8")
    (partial / "seed0.jsonl").write_text((tmp_path / "whole" / "results.csv").read_text(), encoding="utf-8")
    assert experiment.resume_partial(partial, _cfg_from_cli(cli, tmp_path)) == {}
    assert not (partial / "seed0.jsonl").exists()


def _cfg_from_cli(cli, tmp_path):
    """The ExperimentConfig the CLI builds for the small run above."""
    from hrirobust.core.config import resolve_config
    from hrirobust.ird.experiment import ExperimentConfig

    return resolve_config(ExperimentConfig, None, ["design.plan_iterations=3", "design.normalizers=3", "designer_pool=4",
                                                   "ratio_particles=2", "ratio_deploy=2"],
                          methods=("infogain", "random"), modes=("joint",), iterations=1, seeds=2, deploy=3,
                          seed=None, **{"design.particles": 4, "design.candidates": 2})


def test_a_design_session_started_again_never_writes_over_earlier_rounds(tmp_path):
    """The terminal and the page keep rounds the same way (`ird.proposal.Rounds`): roundNNN,
    numbered on after what the folder holds."""
    from hrirobust.ird.proposal import Rounds

    out = tmp_path / "s"
    (tmp_path / "s.rounds" / "round002").mkdir(parents=True)
    (tmp_path / "s.rounds" / "notes").mkdir()
    r = Rounds(out)
    assert (r.dir, r.number) == (tmp_path / "s.rounds", 2)
    assert Rounds(tmp_path / "new").number == 0


def test_experiment_tables_are_whole_in_an_80_column_log(tmp_path, cli, monkeypatch):
    """Issue 31 item 5: stdout no terminal (a log) and 80 columns: no cell is cut to an
    ellipsis, the method and mode names appear whole, and no table is wider than 80 (a
    title naming a long --out path may be)."""
    monkeypatch.setenv("COLUMNS", "80")
    code, out, err = cli("ird-experiment", "--methods", "infogain,random,difficulty", "--mode", "both",
                         "--iterations", "1", "--seeds", "1", "--deploy", "3", "--particles", "4",
                         "--candidates", "2", "--set", "design.plan_iterations=3", "--set", "design.normalizers=3",
                         "--set", "designer_pool=4", "--set", "ratio_particles=2", "--set", "ratio_deploy=2",
                         "--out", tmp_path / "exp")
    assert code == 0, err
    assert "…" not in out
    assert max(len(line) for line in out.splitlines() if line[:1] in "┏┃┡│└") <= 80
    for name in ("infogain", "random", "difficulty", "joint", "independent", "regret_samples",
                 "w_star_percentile", "final relative regret"):
        assert name in out, name


def test_rows_wider_than_any_split_print_as_blocks(capsys, monkeypatch):
    from hrirobust.cli.output import emit_rows

    monkeypatch.setenv("COLUMNS", "40")
    emit_rows([{"name": "x" * 60, "value": 1.5}], title="wide")
    out = capsys.readouterr().out
    assert "…" not in out and "x" * 60 in out and "1.5" in out
    emit_rows([{"a": 1, "b": "y"}])
    assert "┃ a ┃ b ┃" in capsys.readouterr().out  # what fits stays one table


def test_experiment_crosses_initial_environments_with_seeds_and_resumes(tmp_path, cli, monkeypatch):
    """--initial-envs 2 --seeds 2: 4 repetitions (e, k), each initial environment drawn once from
    its own stream and shared by every seed and method; a run killed in one repetition keeps the
    others and runs only that one again, and the rows are those of a run never killed; the tests
    pair the 4 repetitions."""
    from hrirobust.core.rng import spawn_seeds
    from hrirobust.ird import experiment

    def args(out, envs=2):
        return ["ird-experiment", "--methods", "infogain,random", "--mode", "joint", "--iterations", "1",
                "--seeds", "2", "--initial-envs", str(envs), "--deploy", "3", "--particles", "4",
                "--candidates", "2", "--set", "design.plan_iterations=3", "--set", "design.normalizers=3",
                "--set", "designer_pool=4", "--set", "ratio_particles=2", "--set", "ratio_deploy=2",
                "--out", out, "--format", "json"]

    code, _, err = cli(*args(tmp_path / "whole"))
    assert code == 0, err
    whole = load_artifact(tmp_path / "whole", kind="ird-experiment")
    rows = whole.load_csv("results.csv")
    assert len(rows) == 2 * 4 * 2  # methods x repetitions x (initial + 1 proposal)
    assert {(int(r["initial_env"]), int(r["seed"])) for r in rows} == {(0, 0), (0, 1), (1, 0), (1, 1)}
    tests = whole.load_csv("tests.csv")
    assert {t["comparison"] for t in tests} == {"infogain < random", "infogain < proxy"}
    assert all(int(t["n_pairs"]) == 4 and int(t["n_envs"]) == 2 for t in tests)
    stats = json.loads(whole.file("stats.json").read_text())
    assert stats["protocol"]["initial_envs"] == 2 and len(stats["tests"]) == len(tests)
    # the streams: environment e is the same for any root's seeds, repetitions never share one
    cfg = _cfg_from_cli(cli, tmp_path)
    assert torch.equal(experiment.initial_env(0, 1), experiment.initial_env(0, 1))
    assert not torch.equal(experiment.initial_env(0, 0), experiment.initial_env(0, 1))
    crossed = dataclasses.replace(cfg, initial_envs=2)
    assert len({experiment.repetition_seed(crossed, e, k) for e in range(2) for k in range(2)}) == 4
    assert [experiment.repetition_seed(cfg, 0, k) for k in range(2)] == spawn_seeds(cfg.seed, 2)

    real, ran = experiment.run_seed, []

    def killed_in_0_1(a):
        ran.append(a[1])
        if a[1] == (0, 1):
            raise KeyboardInterrupt
        return real(a)

    monkeypatch.setattr(experiment, "run_seed", killed_in_0_1)
    with pytest.raises(KeyboardInterrupt):
        experiment.write_experiment(tmp_path / "exp", crossed)
    partial = tmp_path / ".exp.partial"
    kept = ["env0-seed0.jsonl", "env1-seed0.jsonl", "env1-seed1.jsonl"]
    assert sorted(p.name for p in partial.glob("*.jsonl")) == kept
    # a config with one initial environment (each seed its own) does not reuse them
    assert experiment.resume_partial(partial, cfg) == {} and not list(partial.glob("*.jsonl"))
    ran.clear()
    with pytest.raises(KeyboardInterrupt):
        experiment.write_experiment(tmp_path / "exp", crossed)
    ran.clear()
    monkeypatch.setattr(experiment, "run_seed", lambda a: ran.append(a[1]) or real(a))
    code, _, err = cli(*args(tmp_path / "exp"))
    assert code == 0, err
    assert ran == [(0, 1)]  # the others kept
    art = load_artifact(tmp_path / "exp", kind="ird-experiment")
    assert art.manifest["metrics"]["resumed_seeds"] == [[0, 0], [1, 0], [1, 1]]
    drop = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    assert drop(art.load_csv("results.csv")) == drop(rows)
    # more initial environments extend a run cut short: the finished repetitions are kept
    (partial := tmp_path / ".more.partial").mkdir()
    experiment.resume_partial(partial, crossed)
    for r in rows:
        with open(partial / experiment.partial_name(int(r["initial_env"]), int(r["seed"]), crossed), "a") as f:
            f.write(json.dumps({**r, "seed": int(r["seed"]), "initial_env": int(r["initial_env"])}) + "\n")
    assert len(experiment.resume_partial(partial, dataclasses.replace(crossed, initial_envs=3))) == 4
