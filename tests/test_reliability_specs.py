"""Member names are checked where they are read, population specs checked
value by value before any training, a frontier's points.csv and the arrays of trajectories and
preferences checked before they are used. Each bad input is exit 2 with one line naming the
problem (file, member, key, row, column or arrays), nothing written."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from helpers import make_population, one_line_error, tiny_cooptimize_args

TINY_POP = tiny_cooptimize_args(16, 8, "--set", "ppo.minibatch_size=16")
RULE = "letters, digits, _ . -"


def _snapshot(d):
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


# ------------------------------------------------------------------ member names where read


@pytest.fixture(scope="module")
def population(tmp_path_factory):
    """A one-member reacher population (tiny budget) and the name of its member."""
    pop = make_population(tmp_path_factory.mktemp("spec-pop"), "env: hrirobust/AssistiveReacher-v0\nreacher: {train: 1}\n",
                          *TINY_POP)
    name = json.loads((pop / "members.jsonl").read_text().splitlines()[0])["name"]
    return pop, name


@pytest.fixture
def evil_population(population, tmp_path):
    """A copy of the population whose members.jsonl names its member `../evil`, with weights of
    that name waiting outside the artifact (what `pop#../evil` used to load)."""
    pop, name = population
    (tmp_path / "art").mkdir()
    dst = tmp_path / "art" / "pop"
    shutil.copytree(pop, dst)
    for agent in ("human", "robot"):
        shutil.copy(pop / f"{name}-{agent}.safetensors", tmp_path / "art" / f"evil-{agent}.safetensors")
    rows = [json.loads(line) for line in (dst / "members.jsonl").read_text().splitlines()]
    rows[0]["name"] = "../evil"
    (dst / "members.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return dst


def test_pair_rollout_refuses_a_member_named_dot_dot(evil_population, cli, tmp_path):
    spec = f"{evil_population}#../evil"
    code, _, err = cli("pair-rollout", "--robot", spec, "--human", spec, "--episodes", "1", "--steps", "2",
                       "--out", tmp_path / "roll")
    one_line_error(code, err, "'../evil'", RULE)
    assert not (tmp_path / "roll").exists()


def test_a_population_whose_rows_name_a_path_is_refused(evil_population, cli, tmp_path):
    """The name read from members.jsonl is checked too (any member of it would load that row)."""
    from hrirobust.core.errors import UsageError
    from hrirobust.humans.population import load_population

    with pytest.raises(UsageError, match=r"members.jsonl row 1: member name '\.\./evil'"):
        load_population(evil_population)
    code, _, err = cli("inspect", evil_population)
    one_line_error(code, err, "members.jsonl row 1", "'../evil'", RULE)


@pytest.mark.parametrize("member", ["../evil", "a/b", "..", "", "x" * 300, "bad name"])
def test_member_names_are_checked_where_read(population, cli, tmp_path, member):
    pop, _ = population
    spec = f"{pop}#{member}"
    for argv in (["pair-rollout", "--robot", spec, "--human", "static", "--episodes", "1", "--steps", "2",
                  "--out", tmp_path / "roll"],
                 ["pair-rollout", "--robot", "static", "--human", spec, "--episodes", "1", "--steps", "2",
                  "--env", "hrirobust/AssistiveReacher-v0", "--out", tmp_path / "roll"],
                 ["rigid-personalize", "--human", spec, "--out", tmp_path / "robot"]):
        code, _, err = cli(*argv)
        one_line_error(code, err, "member name", RULE)
    assert not (tmp_path / "roll").exists() and not (tmp_path / "robot").exists()


def test_parse_partner_is_the_one_parser():
    from hrirobust.core.errors import UsageError
    from hrirobust.humans.partners import parse_partner
    from hrirobust.rigid.frontier import spec_id

    assert parse_partner("runs/pop#q1-0") == ("runs/pop", "q1-0")
    assert parse_partner("runs/a#b/pop#m") == ("runs/a#b/pop", "m")  # the last '#' splits
    assert parse_partner("runs/policy") == ("runs/policy", None)
    for bad in ("pop#../evil", "pop#", "#m", "pop#" + "m" * 101):
        with pytest.raises(UsageError):
            parse_partner(bad, "--human")
    with pytest.raises(UsageError, match="member name"):
        spec_id("pop#../evil")


# ------------------------------------------------------------------ population specs


REACHER = "env: hrirobust/AssistiveReacher-v0\n"
BAD_SPECS = {
    "c_p abc": ("members:\n  - {name: a, c_p: abc}\n", ("members[0].c_p", "'a'")),
    "c_p list": ("members:\n  - {name: a, c_p: [1]}\n", ("members[0].c_p", "'a'")),
    "c_p nan": ("members:\n  - {name: a, c_p: .nan}\n", ("members[0].c_p", "'a'")),
    "c_p negative": ("members:\n  - {name: a, c_p: -1}\n", ("members[0].c_p", "'a'")),
    "seed x": ("members:\n  - {name: a, seed: x}\n", ("members[0].seed", "'a'")),
    "seed -1": ("members:\n  - {name: a, seed: -1}\n", ("members[0].seed", "'a'")),
    "seed 2**70 text": ("members:\n  - {name: a, seed: 2**70}\n", ("members[0].seed", "'a'")),
    "seed 2**70": (f"members:\n  - {{name: a, seed: {2**70}}}\n", ("members[0].seed", "'a'")),
    "params list": ("members:\n  - {name: a, params: [1, 2]}\n", ("members[0].params", "'a'")),
    "alpha_h x": ("members:\n  - {name: a, params: {alpha_h: x}}\n", ("members[0].params.alpha_h", "'a'")),
    "members 5": ("members: 5\n", ("members 5",)),
    "name 300": ("members:\n  - {name: " + "n" * 300 + "}\n", ("members[0].name", "300 characters")),
    "name path": ("members:\n  - {name: ../evil}\n", ("members[0].name", "'../evil'")),
    "seeds -1": ("reacher: {train: 1}\nseeds: [-1]\n", ("seeds", "-1")),
    "env_kwargs alpha_h x": ("env_kwargs: {alpha_h: x}\nmembers:\n  - {name: a}\n", ("member 'a'", "alpha_h")),
}


@pytest.mark.parametrize("case", list(BAD_SPECS))
def test_bad_population_specs_are_refused_before_training(case, cli, tmp_path):
    body, needles = BAD_SPECS[case]
    p = tmp_path / "pop.yaml"
    p.write_text(REACHER + body)
    before = _snapshot(tmp_path)
    code, _, err = cli("human-cooptimize", "--population", p, *TINY_POP, "--out", tmp_path / "out")
    one_line_error(code, err, "--population", *needles)
    assert _snapshot(tmp_path) == before


def test_a_good_explicit_spec_still_reads(tmp_path):
    from hrirobust.humans.spec import read_spec

    p = tmp_path / "pop.yaml"
    p.write_text(REACHER + "members:\n  - {name: a, params: {alpha_h: 0.5, k_h: 1}, c_p: 3, seed: 7}\n"
                 "  - {name: 12, c_p: 0, split: test}\n")
    spec = read_spec(p)
    a, b = spec["members"]
    assert a == {"name": "a", "params": {"alpha_h": 0.5, "k_h": 1}, "c_p": 3.0, "seed": 7, "split": "train",
                 "region": None}
    assert b["name"] == "12" and b["seed"] == 1 and spec["splits"] == {"train": ["a"], "test": ["12"]}


# ------------------------------------------------------------------ rigid-compare's points.csv

HEADER = "name,seed,round,index,lambda,naturalness,adversarialness,robot_return,success,cpu_s,history,point,pareto\n"
ROW = "s0-r0-{i}-abc,0,0,{i},0.1,{nat},0.5,-3.0,1.0,0.1,0,{i},True\n"


def _frontier(d, text: str | bytes, runs: int | None = 2):
    from hrirobust.core.artifacts import write_artifact

    with write_artifact(d, "rigid-frontier", 1, config={"robot": None}) as w:
        f = w.file("points.csv")
        f.write_bytes(text if isinstance(text, bytes) else text.encode())
        w.meta.update(robot_id="x", return_range=None)
        if runs is not None:
            w.metrics["runs"] = runs
    return d


def test_a_good_points_csv_compares(cli, tmp_path):
    fr = _frontier(tmp_path / "fr", HEADER + ROW.format(i=0, nat=0.2) + ROW.format(i=1, nat=0.7))
    code, _, err = cli("rigid-compare", "--frontier", f"vanilla={fr}", "--out", tmp_path / "t.md")
    assert code == 0, err
    assert "| vanilla |" in (tmp_path / "t.md").read_text()


BAD_POINTS = {
    "garbage text": ("this is not a table\nat all\n", ("points.csv", "no column")),
    "binary": (b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", ("points.csv",)),
    "header only": (HEADER, ("points.csv", "no rows")),
    "missing column": (HEADER.replace("naturalness,", "") + "s0-r0-0-abc,0,0,0,0.1,0.5,-3.0,1.0,0.1,0,0,True\n",
                       ("points.csv", "naturalness")),
    "text number": (HEADER + ROW.format(i=0, nat="abc") + ROW.format(i=1, nat=0.7),
                    ("points.csv", "row 1", "column naturalness")),
    "nan": (HEADER + ROW.format(i=0, nat=0.2) + ROW.format(i=1, nat="nan"), ("points.csv", "row 2", "naturalness")),
    "empty cell": (HEADER + ROW.format(i=0, nat="") + ROW.format(i=1, nat=0.7), ("row 1", "naturalness")),
    "bad pareto": (HEADER + ROW.format(i=0, nat=0.2).replace("True", "maybe") + ROW.format(i=1, nat=0.7),
                   ("row 1", "column pareto")),
    "run name path": (HEADER + ROW.format(i=0, nat=0.2).replace("s0-r0-0-abc", "../../x") + ROW.format(i=1, nat=0.7),
                      ("row 1", "column name")),
    "rows cut": (HEADER + ROW.format(i=0, nat=0.2), ("points.csv", "1 rows", "2 runs")),
}


@pytest.mark.parametrize("case", list(BAD_POINTS))
def test_a_damaged_points_csv_is_one_line(case, cli, tmp_path):
    text, needles = BAD_POINTS[case]
    fr = _frontier(tmp_path / "fr", text)
    code, _, err = cli("rigid-compare", "--frontier", f"vanilla={fr}", "--out", tmp_path / "t.md")
    one_line_error(code, err, *needles)
    assert not (tmp_path / "t.md").exists() and not (tmp_path / "t.png").exists()


# ------------------------------------------------------------------ arrays cut short


@pytest.fixture(scope="module")
def prefs(tmp_path_factory):
    from synthetic_prefs import synthetic_trajectories

    from hrirobust.prefs.dataset import build_dataset, save_dataset
    from hrirobust.prefs.teachers import Teacher

    d = tmp_path_factory.mktemp("spec-prefs")
    rng = np.random.default_rng(1)
    ds = build_dataset(synthetic_trajectories(12, 6, rng), n_val=3, n_test=3, teacher=Teacher(), rng=rng)
    save_dataset(d / "prefs", ds)
    return d / "prefs"


def _edited(src, dst, file: str, edit):
    shutil.copytree(src, dst)
    z = dict(np.load(dst / file))
    edit(z)
    np.savez(dst / file, **z)
    return dst


def _cut(key):
    def edit(z):
        z[key] = z[key][:-1]
    return edit


CUT = {  # array cut short -> the arrays the error names
    ("trajectories.npz", "success"): ("'success'", "'rewards'"),
    ("trajectories.npz", "epsilon"): ("'epsilon'", "'rewards'"),
    ("trajectories.npz", "obs"): ("'obs'", "'rewards'"),
    ("trajectories.npz", "lengths"): ("'lengths'",),
    ("trajectories.npz", "rewards"): ("'rewards'",),
    ("pairs.npz", "train_index"): ("'train_pairs'", "'train_index'"),
    ("pairs.npz", "test_index"): ("'test_pairs'", "'test_index'"),
    ("pairs.npz", "train_label"): ("'train_label'", "'train_pairs'"),
    ("pairs.npz", "val_oracle"): ("'val_oracle'", "'val_pairs'"),
}


@pytest.mark.parametrize("file,key", list(CUT))
def test_reward_fit_refuses_an_array_cut_short(prefs, cli, tmp_path, file, key):
    bad = _edited(prefs, tmp_path / "prefs", file, _cut(key))
    code, _, err = cli("reward-fit", "--prefs", bad, "--hidden", "4", "--max-epochs", "1", "--out", tmp_path / "r")
    one_line_error(code, err, file, *CUT[(file, key)])
    assert not (tmp_path / "r").exists()


def test_reward_fit_refuses_inconsistent_values(prefs, cli, tmp_path):
    def out_of_range(z):
        z["train_pairs"] = z["train_pairs"].copy()
        z["train_pairs"][0, 0] = 999

    def bad_lengths(z):
        z["lengths"] = z["lengths"].copy()
        z["lengths"][0] = 99

    def overlap(z):
        z["val_index"] = z["test_index"].copy()

    for i, (file, edit, needle) in enumerate((("pairs.npz", out_of_range, "'train_pairs'"),
                                              ("trajectories.npz", bad_lengths, "'lengths'"),
                                              ("pairs.npz", overlap, "'val_index'"))):
        bad = _edited(prefs, tmp_path / f"prefs{i}", file, edit)
        code, _, err = cli("reward-fit", "--prefs", bad, "--hidden", "4", "--max-epochs", "1",
                           "--out", tmp_path / "r")
        one_line_error(code, err, file, needle)
    assert not (tmp_path / "r").exists()


def test_a_good_preference_set_still_fits(prefs, cli, tmp_path):
    code, _, err = cli("reward-fit", "--prefs", prefs, "--hidden", "4", "--max-epochs", "1", "--out", tmp_path / "r")
    assert code == 0, err


def test_trajectories_and_pair_trajectories_are_checked(prefs, cli, tmp_path):
    from hrirobust.core.errors import UsageError
    from hrirobust.core.trajectories import (
        load_pair_trajectories,
        load_trajectories,
        save_pair_trajectories,
        save_trajectories,
    )
    from hrirobust.prefs.dataset import load_dataset
    from hrirobust.rl.pair_rollout import pair_rollout

    save_trajectories(tmp_path / "t", load_dataset(prefs).trajectories)
    bad = _edited(tmp_path / "t", tmp_path / "t-cut", "trajectories.npz", _cut("epsilon"))
    with pytest.raises(UsageError, match="'epsilon'"):
        load_trajectories(bad)
    code, _, err = cli("prefs-generate", "--source", "trajectories", "--trajectories", bad, "--size", "4",
                       "--val", "2", "--test", "2", "--out", tmp_path / "p")
    one_line_error(code, err, "trajectories.npz", "'epsilon'")
    pairs = pair_rollout("hrirobust/AssistiveReacher-v0", None, None, 3, np.random.default_rng(0), max_steps=4)
    save_pair_trajectories(tmp_path / "pt", pairs)
    load_pair_trajectories(tmp_path / "pt")

    def long_lengths(z):
        z["lengths"] = z["lengths"] + 10

    bad = _edited(tmp_path / "pt", tmp_path / "pt-bad", "trajectories.npz", long_lengths)
    with pytest.raises(UsageError, match="'lengths'"):
        load_pair_trajectories(bad, "--canonical")
    assert not (tmp_path / "p").exists()
