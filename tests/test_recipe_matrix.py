"""Recipe templates: `foreach` / `matrix` expansion (DVC semantics), and the PALM recipes written
with it, whose expanded DAG is the one of the pasted recipes they replace (tests/data)."""

import json
import textwrap
from pathlib import Path

import pytest

from hrirobust.core.errors import UsageError
from hrirobust.core.recipes import (
    dep_paths,
    load_recipe,
    parse_recipe,
    read_lock,
    run_recipe,
    step_deps,
)

ROOT = Path(__file__).parents[1]

MATRIX = """
vars:
  out: runs
  seeds: {s0: 0, s1: 1}
steps:
  - name: train
    matrix:
      model: [palm, mlp]
      seed: "{seeds}"
    run: mkdir -p {out!q} && echo {item.model} {item.seed} > {out!q}/{key}.txt
    outs: ["{out}/{key}.txt"]
  - name: plot
    foreach: [palm, mlp]
    run: cat {out!q}/{item}-s0.txt {out!q}/{item}-s1.txt > {out!q}/{item}.png
    deps: ["train@{item}-s0", "train@{item}-s1"]
    outs: ["{out}/{item}.png"]
  - name: table
    run: cat {out!q}/palm.png {out!q}/mlp.png > {out!q}/table.md
    deps: [plot]
    outs: ["{out}/table.md"]
"""


def _parse(body, **overrides):
    return parse_recipe(textwrap.dedent(body), "r.yaml", overrides or None)


def _error(body, **overrides) -> str:
    with pytest.raises(UsageError) as e:
        _parse(body, **overrides)
    message = str(e.value)
    assert "\n" not in message and message.startswith("r.yaml"), message
    return message


def test_foreach_over_a_list_names_each_step_by_its_item(workdir):
    r = _parse("""
        steps:
          - name: say
            foreach: [a, 1, 2.5]
            run: echo {item} {key} {item!q}
    """)
    assert [(s.name, s.run, s.group) for s in r.steps] == [
        ("say@a", "echo a a a", "say"), ("say@1", "echo 1 1 1", "say"), ("say@2.5", "echo 2.5 2.5 2.5", "say")]
    assert r.groups == {"say": ("say@a", "say@1", "say@2.5")}
    # a list of mappings: the key is the index (as DVC names them), fields nest
    r = _parse("""
        steps:
          - name: fit
            foreach: [{lr: 0.1, dims: [2, 3]}, {lr: 0.2, dims: [4, 5]}]
            run: fit --lr {item.lr} --dims {item.dims.0}x{item.dims.1}
    """)
    assert [(s.name, s.run) for s in r.steps] == [("fit@0", "fit --lr 0.1 --dims 2x3"),
                                                  ("fit@1", "fit --lr 0.2 --dims 4x5")]


def test_foreach_over_a_mapping_gives_key_and_item_fields(workdir):
    r = _parse("""
        vars:
          out: runs
        steps:
          - name: build
            foreach:
              uk: {epochs: 3, path: "{out}/uk dir"}
              us: {epochs: 10, path: "{out}/us"}
            run: train {key} {item.epochs} {item.path!q}
            outs: ["{out}/model-{key}"]
    """)
    assert [(s.name, s.run, s.outs) for s in r.steps] == [
        ("build@uk", "train uk 3 'runs/uk dir'", ("runs/model-uk",)),
        ("build@us", "train us 10 runs/us", ("runs/model-us",))]
    # a mapping of scalars: {item} is each value
    r = _parse("""
        steps:
          - name: s
            foreach: {a: x, b: y}
            run: echo {key}={item}
    """)
    assert [s.run for s in r.steps] == ["echo a=x", "echo b=y"]


def test_a_nested_mapping_given_as_text_keeps_its_closing_braces(workdir):
    """`--set 'data={a: {x: 1}}'` is YAML: its "}}" is two closing braces, not an escaped one."""
    body = """
        vars:
          data: {a: {x: 0}}
          tag: v
        steps:
          - name: s
            foreach: "{data}"
            run: echo {key} {item.x} {{literal}} {tag}
    """
    r = _parse(body, data="{a: {x: 1}, b: {x: 2}}")
    assert [s.run for s in r.steps] == ["echo a 1 {literal} v", "echo b 2 {literal} v"]
    r = _parse(body, data="[{x: 3}]")
    assert [s.run for s in r.steps] == ["echo 0 3 {literal} v"]
    # text that refers to a var is still a template
    r = _parse(body, data='[{x: "{tag}4"}]', tag="k")
    assert [s.run for s in r.steps] == ["echo 0 k4 {literal} k"]


def test_matrix_is_the_cross_product_named_by_its_values(workdir):
    r = _parse(MATRIX)
    train = [s for s in r.steps if s.group == "train"]
    assert [(s.name, s.run.split("&& ")[1], s.outs) for s in train] == [
        ("train@palm-s0", "echo palm 0 > runs/palm-s0.txt", ("runs/palm-s0.txt",)),
        ("train@palm-s1", "echo palm 1 > runs/palm-s1.txt", ("runs/palm-s1.txt",)),
        ("train@mlp-s0", "echo mlp 0 > runs/mlp-s0.txt", ("runs/mlp-s0.txt",)),
        ("train@mlp-s1", "echo mlp 1 > runs/mlp-s1.txt", ("runs/mlp-s1.txt",))]
    # a dimension of mappings is named NAME + index; the vars may hold the lists (--set as YAML)
    r = _parse("""
        vars:
          models: [cnn, xgb]
        steps:
          - name: t
            matrix:
              model: "{models}"
              cfg: [{a: 1}, {a: 2}]
            run: t {item.model} {item.cfg.a}
    """, models="[cnn, rf, gbm]")
    assert [s.name for s in r.steps] == [f"t@{m}-cfg{i}" for m in ("cnn", "rf", "gbm") for i in (0, 1)]
    assert r.steps[-1].run == "t gbm 2"


def test_deps_name_a_template_or_one_expansion(workdir):
    r = _parse(MATRIX)
    edges = step_deps(r)
    assert edges["plot@palm"] == ["train@palm-s0", "train@palm-s1"]
    assert edges["table"] == ["plot@palm", "plot@mlp"]
    by = {s.name: s for s in r.steps}
    assert dep_paths(r, by["table"]) == ["runs/palm.png", "runs/mlp.png"]


def test_each_expansion_is_cached_on_its_own_and_only_selects_a_template(workdir):
    recipe = _parse(MATRIX)
    assert {r.status for r in run_recipe(recipe)} == {"ran"}
    lock = read_lock(recipe.lock_path)
    assert {"train@palm-s0", "train@mlp-s1", "plot@mlp", "table"} <= set(lock)
    assert lock["train@palm-s0"]["outs"] != lock["train@mlp-s0"]["outs"]
    # one item changes (a seed's value): only its step and what depends on it re-run
    changed = _parse(MATRIX.replace("seeds: {s0: 0, s1: 1}", "seeds: {s0: 0, s1: 7}"))
    ran = {r.name for r in run_recipe(changed) if r.status == "ran"}
    assert ran == {"train@palm-s1", "train@mlp-s1", "plot@palm", "plot@mlp", "table"}
    assert {r.status for r in run_recipe(changed)} == {"up to date"}
    # --only TEMPLATE: all of its expansions (in dependency order), --only T@KEY one
    assert [r.name for r in run_recipe(changed, only="train", force=True)] == [
        "train@palm-s0", "train@palm-s1", "train@mlp-s0", "train@mlp-s1"]
    assert [r.name for r in run_recipe(changed, only="plot@mlp", dry_run=True, force=True)] == ["plot@mlp"]
    with pytest.raises(UsageError, match="templates: train, plot"):
        run_recipe(changed, only="nope")
    # --jobs sees the expanded steps
    results = run_recipe(changed, force=True, jobs=2)
    assert [r.status for r in results] == ["ran"] * 7


def test_pasted_steps_rewritten_as_a_template_do_not_run_again(workdir):
    """A lock written by the pasted recipe names the old steps; an expansion with the same
    command and outs is up to date, and takes the old entry over when it next runs."""
    pasted = "steps:\n" + "".join(
        f"  - name: train-{m}\n    run: echo {m} > {m}.txt\n    outs: [{m}.txt]\n" for m in ("a", "b"))
    run_recipe(_parse(pasted))
    template = _parse("""
        steps:
          - name: train
            foreach: [a, b]
            run: echo {item} > {item}.txt
            outs: ["{item}.txt"]
    """)
    assert template.lock_path == _parse(pasted).lock_path
    assert [r.status for r in run_recipe(template)] == ["up to date", "up to date"]
    run_recipe(template, only="train@a", force=True)
    assert set(read_lock(template.lock_path)) == {"train@a", "train-b"}


def test_recipe_show_and_dry_run_list_the_expanded_steps(workdir, cli):
    (workdir / "r.yaml").write_text(textwrap.dedent(MATRIX))
    code, out, err = cli("recipe", "show", "r.yaml", "--format", "json")
    assert code == 0, err
    rows = json.loads(out)
    assert [row["step"] for row in rows] == ["train@palm-s0", "train@palm-s1", "train@mlp-s0",
                                             "train@mlp-s1", "plot@palm", "plot@mlp", "table"]
    assert rows[-1]["after"] == "plot@palm, plot@mlp"
    code, out, err = cli("recipe", "run", "r.yaml", "--only", "plot", "--dry-run", "--format", "json")
    assert code == 0, err
    assert "plot@palm" in out and "plot@mlp" in out and "train@" not in out


@pytest.mark.parametrize("body, needle", [
    ("""
        steps:
          - name: t
            foreach: [{a: 1}]
            run: echo {item.b}
     """, "unknown item field {item.b}; this step's items have: {item.a}"),
    ("""
        steps:
          - name: t
            foreach: [a]
            run: echo {item.a}
     """, "unknown item field {item.a}; this step's items have: {item}"),
    ("""
        steps:
          - name: t
            run: echo {item}
     """, "this step has no 'foreach' or 'matrix'"),
    ("""
        steps:
          - name: t
            run: echo {key}
     """, "{key} is the key of a template's expansion"),
    ("""
        steps:
          - name: t
            matrix: {x: [a-b, a], y: [c, b-c]}
            run: echo {item.x} {item.y}
     """, "two of its items expand to the same step 't@a-b-c'"),
    ("""
        steps:
          - name: t
            foreach: [a, a]
            run: echo {item}
     """, "same step 't@a'"),
    ("""
        steps:
          - name: t
            foreach: []
            run: echo {item}
     """, "'foreach' is empty"),
    ("""
        steps:
          - name: t
            matrix: {x: [a], y: []}
            run: echo {item.x}
     """, "matrix dimension 'y' is empty"),
    ("""
        vars:
          seeds: []
        steps:
          - name: t
            foreach: "{seeds}"
            run: echo {item}
     """, "'foreach' is empty"),
    ("""
        steps:
          - name: t
            foreach: "{nope}"
            run: echo {item}
     """, "unknown variable {nope}"),
    ("""
        steps:
          - name: t
            foreach: a b
            run: echo {item}
     """, "'foreach' must be a list, a mapping, or {var}"),
    ("""
        steps:
          - name: t
            foreach: [a]
            matrix: {x: [b]}
            run: echo {item}
     """, "'foreach' or 'matrix', not both"),
    ("""
        steps:
          - name: t
            foreach: [a]
            do: {run: echo}
     """, "there is no 'do:'"),
    ("""
        steps:
          - name: t
            foreach: ["a b"]
            run: echo {item}
     """, "cannot name a step"),
    ("""
        steps:
          - name: t
            foreach: [a]
            run: echo {item}
          - name: t
            run: echo
     """, "duplicate step name 't'"),
    ("""
        steps:
          - name: t
            foreach: [a, b]
            run: echo "{item!q}"
     """, "step 't@a': {item!q} is inside double quotes"),
    ("""
        steps:
          - name: t
            foreach: ["..", b]
            run: echo {item}
            outs: ["{item}"]
     """, "step 't@..': out '..'"),
    ("""
        steps:
          - name: t
            foreach: [a, b]
            run: echo {item}
            outs: [same]
     """, "'same' is an out of both 't@a' and 't@b'"),
])
def test_template_errors_are_one_line(workdir, body, needle):
    assert needle in _error(body)


def _dag(steps):
    """A recipe's DAG independent of its step names: each step's command -> (its outs, the
    commands of the steps it depends on, the paths its deps stand for)."""
    by = {s["name"]: s for s in steps}
    producer = {o: s["name"] for s in steps for o in s["outs"]}
    dag = {}
    for s in steps:
        ups, paths = set(), set()
        for d in s["deps"]:
            if d in by:
                ups.add(by[d]["run"])
                paths |= set(by[d]["outs"])
            else:
                up = producer.get(d)
                ups |= {by[up]["run"]} if up else set()
                paths.add(d)
        dag[s["run"]] = (frozenset(s["outs"]), frozenset(ups), frozenset(paths))
    assert len(dag) == len(steps), "two steps share a command"
    return dag


@pytest.mark.parametrize("name", ["palm-reacher", "palm-itch", "causal-confusion"])
def test_rewritten_recipe_expands_to_the_dag_of_the_pasted_one(name, workdir):
    """tests/data/NAME.expanded.json is the pasted recipe parsed at its default vars; the
    template version gives the same commands, outs and deps: only the step names differ."""
    before = json.loads((ROOT / "tests" / "data" / f"{name}.expanded.json").read_text())["steps"]
    recipe = load_recipe(ROOT / "recipes" / f"{name}.yaml")
    by = {s.name: s for s in recipe.steps}
    after = [{"name": s.name, "run": s.run, "deps": list(s.deps), "outs": list(s.outs)} for s in recipe.steps]
    assert _dag(after) == _dag(before)
    # the same edges as the runner sees them, and the same paths hashed for each step
    edges = step_deps(recipe)
    assert {by[n].run: {by[u].run for u in ups} for n, ups in edges.items()} == {
        run: ups for run, (_, ups, _) in _dag(before).items()}
    assert {s.run: set(dep_paths(recipe, s)) for s in recipe.steps} == {
        run: set(paths) for run, (_, _, paths) in _dag(before).items()}


@pytest.mark.parametrize("name", ["palm-reacher", "palm-itch"])
def test_rewritten_palm_recipes_are_short(name):
    assert len((ROOT / "recipes" / f"{name}.yaml").read_text().splitlines()) <= 120


def test_every_recipe_parses_and_dry_runs(tmp_path, monkeypatch, cli):
    monkeypatch.chdir(ROOT)  # recipes depend on files of the checkout; a dry run writes nothing
    out = f"runs/dry-run-{tmp_path.name}"
    for path in sorted((ROOT / "recipes").glob("*.yaml")):
        recipe = load_recipe(path, {"out": out})
        code, out_, err = cli("recipe", "run", str(path), "--set", f"out={out}", "--dry-run",
                              "--format", "json")
        assert code == 0, (path, err)
        assert all(s.name in out_ for s in recipe.steps), path
    assert not (ROOT / out).exists()


def test_a_template_error_is_one_line_on_the_command_line(workdir, cli):
    (workdir / "r.yaml").write_text("steps:\n  - name: t\n    foreach: []\n    run: echo {item}\n")
    code, out, err = cli("recipe", "show", "r.yaml")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("hrirobust: error: ") and "'foreach' is empty" in lines[0]
