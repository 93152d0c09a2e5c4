"""The rigid verbs: a tiny run of each, and their bad inputs (canonical of the wrong
env or kind, a negative lambda, a frontier of another robot): exit 2, one line, nothing written."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import one_line_error
from rigid_fixtures import make_pair

TINY = ["--set", "ppo.total_steps=1600", "--set", "eval_episodes=2", "--set", "disc_warmup=1",
        "--set", "return_range=-10,-60"]  # a tiny pair: the robot may not matter yet
TINY_FR = ["--steps", "1600", "--set", "adversary.eval_episodes=2", "--set", "adversary.disc_warmup=1",
           "--set", "adversary.return_range=-10,-60",
           "--rounds", "1", "--per-round", "2", "--seeds", "1", "--no-videos"]


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    return make_pair(tmp_path_factory.mktemp("rigid-cli-pair"), steps=8_000)


def _snapshot(d):
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


def test_adversary_frontier_and_compare_run(pair, cli, tmp_path):
    p, c = str(pair["pair"]), str(pair["canonical"])
    code, out, err = cli("rigid-adversary", "--robot", p, "--human", p, "--canonical", c, "--lambda", "0",
                         "--out", tmp_path / "adv", "--format", "json", *TINY)
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    assert 0 <= row["naturalness"] <= 1 and 0 <= row["adversarialness"] <= 1 and row["lambda"] == 0
    # the adversary is a human policy: pair-rollout takes it
    code, _, err = cli("pair-rollout", "--robot", p, "--human", tmp_path / "adv", "--env", pair["trajs"].env_id,
                       "--episodes", "2", "--out", tmp_path / "roll")
    assert code == 0, err
    code, out, err = cli("rigid-frontier", "--robot", p, "--human", p, "--canonical", c, "--out", tmp_path / "fr",
                         "--format", "json", *TINY_FR)
    assert code == 0, err
    assert json.loads(out.strip().splitlines()[-1])["runs"] == 2
    code, out, err = cli("rigid-compare", "--frontier", f"vanilla={tmp_path / 'fr'}", "--out", tmp_path / "t.md",
                         "--format", "json")
    assert code == 0, err
    table = (tmp_path / "t.md").read_text()
    assert (tmp_path / "t.png").is_file() and "0.63" in table
    assert "| PALM | not computed" in table  # the thesis' PALM row is named, not silently dropped
    res = json.loads(out.strip().splitlines()[-1])
    assert res["lowest_auc_common"] == "vanilla" and 0 <= res["common_naturalness"] <= 1
    assert res["auc_common_vanilla"] <= res["auc_vanilla"] + 1e-9 and "max naturalness" in table
    code, out, err = cli("rigid-robustify", "--robot", p, "--frontier", tmp_path / "fr", "--human", p, "--band", "0,1",
                         "--count", "1", "--out", tmp_path / "rgt", "--format", "json", "--set", "ppo.total_steps=1600",
                         "--set", "eval_episodes=2")
    assert code == 0, err
    assert json.loads(out.strip().splitlines()[-1])["adversaries"] == 1


def test_a_negative_lambda_is_refused(pair, cli, tmp_path):
    p, c = str(pair["pair"]), str(pair["canonical"])
    for lam in ("-0.1", "nan"):
        code, _, err = cli("rigid-adversary", "--robot", p, "--human", p, "--canonical", c, "--lambda", lam,
                           "--out", tmp_path / "adv")
        one_line_error(code, err, "--lambda")
    code, _, err = cli("rigid-frontier", "--robot", p, "--human", p, "--canonical", c, "--out", tmp_path / "fr",
                       "--set", "lam_min=0")
    one_line_error(code, err, "lam_min")
    assert not (tmp_path / "adv").exists() and not (tmp_path / "fr").exists()


def test_a_canonical_of_the_wrong_kind_or_env_is_refused(pair, cli, tmp_path):
    from hrirobust.core.trajectories import save_pair_trajectories
    from hrirobust.rl.pair_rollout import pair_rollout

    p = str(pair["pair"])
    code, _, err = cli("rigid-adversary", "--robot", p, "--human", p, "--canonical", p, "--out", tmp_path / "a")
    one_line_error(code, err, "'policy' artifact")
    itch = pair_rollout("hrirobust/ItchScratching-v0", None, None, 1, np.random.default_rng(0), max_steps=2, num_envs=1)
    save_pair_trajectories(tmp_path / "itch-canon", itch)
    before = _snapshot(tmp_path)
    for verb in ("rigid-adversary", "rigid-frontier"):
        code, _, err = cli(verb, "--robot", p, "--human", p, "--canonical", tmp_path / "itch-canon",
                           "--out", tmp_path / "b")
        one_line_error(code, err, "--")
    assert _snapshot(tmp_path) == before


def test_a_frontier_of_another_robot_is_refused(pair, cli, tmp_path):
    from hrirobust.rl.policies import save_policy

    p, c = str(pair["pair"]), str(pair["canonical"])
    code, _, err = cli("rigid-frontier", "--robot", p, "--human", p, "--canonical", c, "--out", tmp_path / "fr", *TINY_FR)
    assert code == 0, err
    other = tmp_path / "other"
    save_policy(other, {"agent": pair["robot"]}, pair["trajs"].env_id, config={"another": 1})
    before = _snapshot(tmp_path)
    code, _, err = cli("rigid-frontier", "--robot", other, "--human", p, "--canonical", c, "--out", tmp_path / "fr",
                       *TINY_FR)
    one_line_error(code, err, "another robot")
    code, _, err = cli("rigid-robustify", "--robot", other, "--frontier", tmp_path / "fr", "--human", p,
                       "--out", tmp_path / "rgt")
    one_line_error(code, err, "another robot")
    assert _snapshot(tmp_path) == before


def test_text_inputs_of_personalize_and_compare_are_checked(pair, cli, tmp_path):
    p = str(pair["pair"])
    before = _snapshot(tmp_path)
    code, _, err = cli("rigid-personalize", "--human", p, "--out", tmp_path / "r")
    one_line_error(code, err, "POPULATION#member")
    code, _, err = cli("rigid-personalize", "--human", str(tmp_path / "nope") + "#m", "--out", tmp_path / "r")
    one_line_error(code, err, "does not exist")
    for spec, needle in (("vanilla", "NAME=FRONTIER_DIR"), (f"vanilla={p}", "'policy' artifact"),
                         (f"vanilla={tmp_path / 'nope'}", "does not exist")):
        code, _, err = cli("rigid-compare", "--frontier", spec, "--out", tmp_path / "t.md")
        one_line_error(code, err, needle)
    assert _snapshot(tmp_path) == before


def test_the_recipe_parses_into_the_comparison_chain():
    from pathlib import Path

    from hrirobust.core.recipes import load_recipe

    for file in ("rigid.yaml", "rigid-reacher.yaml"):
        recipe = load_recipe(Path(__file__).parents[1] / "recipes" / file, {"out": "runs/rigid-test"})
        names = [s.name for s in recipe.steps]
        assert names[0] == "pop@r0" and names[-1] == "table"
        assert {"vanilla@r0", "gleave@r0", "canonical@r0", "frontier-vanilla@r0", "robust-gt@r0",
                "frontier-robust-gt@r0", "frontier-palm@r0"} <= set(names)
        # replicates: the chain once per replicate, each in its own folder, the table after all
        recipe = load_recipe(Path(__file__).parents[1] / "recipes" / file,
                             {"out": "runs/rigid-test", "replicates": "{r0: 0, r1: 7}"})
        by = {s.name: s for s in recipe.steps}
        assert len(by) == 2 * (len(names) - 1) + 1
        assert "--seed 7" in by["vanilla@r1"].run and "runs/rigid-test/r1/vanilla" in by["vanilla@r1"].run
        assert {"frontier-vanilla@r0", "frontier-vanilla@r1", "frontier-palm@r1"} <= set(by["table"].deps)
        assert "'/*/frontier-vanilla'" in by["table"].run


def test_compare_reads_the_success_of_a_population_members_robot(tmp_path):
    """rigid-compare's success column for a robot given as POPULATION#member: the member's success
    from members.jsonl (sampled actions where recorded, else mean actions), not '-'."""
    from hrirobust.core.artifacts import write_artifact
    from hrirobust.rigid.compare import compare, robot_success

    pop = tmp_path / "pop"
    with write_artifact(pop, "human-population") as w:
        w.save_jsonl([{"name": "s0", "metrics": {"eval_success": 0.5, "eval_success_stochastic": 0.75}},
                      {"name": "s1", "metrics": {"eval_success": 0.25}}, {"name": "s2", "metrics": {}}],
                     "members.jsonl")
    assert robot_success(f"{pop}#s0") == 0.75 and robot_success(f"{pop}#s1") == 0.25
    assert robot_success(f"{pop}#s2") is None and robot_success(f"{pop}#nobody") is None
    assert robot_success(f"{tmp_path / 'nope'}#s0") is None
    robot = tmp_path / "robot"
    with write_artifact(robot, "policy") as w:
        w.metrics["success"] = 0.9
    assert robot_success(str(robot)) == 0.9 and robot_success(f"{robot}#s0") is None  # not a population
    header = "name,seed,round,index,lambda,naturalness,adversarialness,robot_return,success,cpu_s,history,point,pareto\n"
    frontiers = {}
    for name, spec in (("vanilla", f"{pop}#s0"), ("gleave", str(robot))):
        fr = tmp_path / f"fr-{name}"
        with write_artifact(fr, "rigid-frontier", 1, config={"robot": spec}) as w:
            w.file("points.csv").write_text(header + "lam0.1-s0-abc,0,0,0,0.1,0.4,0.5,-3.0,1.0,0.1,0,0,True\n")
            w.meta.update(robot_id="x", return_range=None)
            w.metrics["runs"] = 1
        frontiers[name] = fr
    res = compare(frontiers, tmp_path / "t.md")
    assert res["success_vanilla"] == 0.75 and res["success_gleave"] == 0.9
    table = (tmp_path / "t.md").read_text()
    assert "| vanilla | 0.200 ± 0.000 | 0.75 |" in table  # one point: every resample is that point
    assert res["p_vanilla<gleave"] == 0.0  # equal AUCs: never strictly lower
    assert "not shown" in table


def test_compare_bootstraps_the_auc_and_names_the_orderings_that_hold(tmp_path):
    """The AUC's std over resamples of a frontier's points, and per pair of frontiers the share of
    resamples in which the lower AUC stays lower (hand-made frontiers: one clearly below the other)."""
    import numpy as np

    from hrirobust.core.artifacts import write_artifact
    from hrirobust.rigid.compare import bootstrap_aucs, compare

    header = "name,seed,round,index,lambda,naturalness,adversarialness,robot_return,success,cpu_s,history,point,pareto\n"
    frontiers = {}
    for name, adv in (("robust", 0.1), ("vanilla", 0.8)):
        fr = tmp_path / f"fr-{name}"
        rows = [f"lam{i}-s0-abc{i},0,0,{i},{i + 1},{0.1 * (i + 1):.1f},{adv + 0.01 * i:.2f},-3.0,1.0,0.1,0,{i},True\n"
                for i in range(8)]
        with write_artifact(fr, "rigid-frontier", 1, config={"robot": None}) as w:
            w.file("points.csv").write_text(header + "".join(rows))
            w.meta.update(robot_id=name, return_range=[0.0, -1.0])
            w.metrics["runs"] = 8
        frontiers[name] = fr
    res = compare(frontiers, tmp_path / "t.md")
    assert res["p_robust<vanilla"] == 1.0 and "robust < vanilla: P = 1.000 (holds)" in (tmp_path / "t.md").read_text()
    assert 0 < res["auc_std_vanilla"] < 0.3
    b = bootstrap_aucs(np.array([0.5, 1.0]), np.array([0.4, 0.2]), n=200)
    assert set(np.round(b, 6)) == {0.2, 0.3}  # both points 0.3; either one alone 0.2
