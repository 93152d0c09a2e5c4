"""Recipes: YAML pipelines of shell steps that form a DAG, re-run only what changed.

A recipe file::

    vars:
      out: runs/demo
      seed: 0
    steps:
      - name: expert
        run: hrirobust policy-train --env hrirobust/Reacher-v0 --seed {seed} --out {out}/expert
        outs: [{out}/expert]
      - name: prefs
        run: hrirobust prefs-generate --policy {out}/expert --out {out}/prefs
        deps: [{out}/expert]
        outs: [{out}/prefs]

`{var}` is replaced by the value of `var` and `{var!q}` by the value quoted for the shell
(`shlex.quote`: paths with spaces or quotes stay one word); `{{` and `}}` give literal braces and
`${VAR}` is left for the shell. Values are substituted into shell text, so a recipe and its vars
are trusted like a Makefile: use `{var!q}` for anything that is not a plain word. A dep is a step
name, another step's out, or an existing path; edges of the DAG come from deps. Steps run in the
working directory (the current one when the recipe is loaded).

Quoting rule: `{var!q}` brings its own quotes, so it is one literal word only where a bare word
goes: `echo {msg!q}`, `--out {out!q}/model`, `--name={name!q}`, `"$(cat {f!q})"`. Written inside
quotes (`"{msg!q}"`, `'{msg!q}'`, `$'...'`), backquotes, a comment, a here-document, an
arithmetic expression or right after a backslash, it would not be; the recipe is refused when
parsed, naming the step (a var whose value holds `{x!q}` carries that rule to where the var is
used). In a bare word the value is never run, whatever it holds (`$(...)`, backquotes, quotes,
newlines); a command that runs its arguments as code (`eval`, `sh -c`, `ssh`) still does. In
deps and outs `{var!q}` is the plain value.

A step with `foreach` or `matrix` is a template (DVC's `foreach:` and `matrix:` stages; `run`,
`deps` and `outs` sit beside it, there is no `do:`): it expands to one step per item or
combination, named `TEMPLATE@KEY`, each an ordinary step (its own lock entry, skipped on its
own; the vars, quoting and out rules above hold for each)::

    vars:
      seeds: {s0: 0, s1: 1}
    steps:
      - name: train                  # train@palm-s0, train@palm-s1, train@mlp-s0, train@mlp-s1
        matrix: {model: [palm, mlp], seed: "{seeds}"}
        run: hrirobust palm-train --method {item.model} --seed {item.seed} --out runs/{key}
        outs: ["runs/{key}"]
      - name: plot                   # plot@palm, plot@mlp
        foreach: [palm, mlp]
        run: hrirobust palm-plot --eval runs/{item}-s0 --out runs/{item}.png
        deps: ["train@{item}-s0"]
        outs: ["runs/{item}.png"]

`foreach` ranges over a list (`{item}` is each element, or `{item.FIELD}` of a mapping element;
the key is the element's text, or its index when it is not a scalar) or a mapping (the key is
each key; `{item}` or `{item.FIELD}` its value). `matrix` maps names to lists (or mappings)
and ranges over their cross product: `{item.NAME}` is each name's value, and the key joins the
values' texts (a mapping's keys; NAME + index for a value that is not a scalar) with '-'.
`{key}` is the key in both, fields nest (`{item.model.lr}`, `{item.lst.0}`), text in an item
may use vars, and either may be `{var}`, a var that holds the list or mapping (given with
`--set` as YAML: `--set 'seeds=[0, 1]'`). A dep may name a template, standing for all of its
steps, or one expansion; `--only TEMPLATE` runs all of its steps (as `dvc repro TEMPLATE`
does), `--only TEMPLATE@KEY` one. An empty list, an unknown `{item.FIELD}` and two items that
give the same name are refused when the recipe is parsed.

Outs must lie inside the working directory and must not be it, contain the recipe or contain the
lock file; anything else is refused when the recipe is parsed, since outs are what a run removes.

A lock file beside the outputs records, for each step that succeeded, the hash of its command,
of each dep and of each out (an artifact by its manifest less its creation time, so an identical
rerun is not a change); a step whose command, deps and outs are unchanged is skipped. A step
with no entry of its own uses the entry of a step of another name with its command and exactly
its outs (a renamed step, e.g. pasted steps rewritten as a template), and takes it over when it
next runs. Before a stale step runs its outs are cleared (as DVC does). A failed step stops its
dependents, removes the outs it created or changed, and leaves its lock entry untouched; so does a
step that was running when the run was interrupted: SIGINT and SIGTERM are forwarded to each
running step's process group (each step runs in its own session), the runner waits for the steps
to end, removes their partial outs and leaves their lock entries as they were.

A recipe owns only what it wrote: the outs its lock lists (those of steps that succeeded, and
those a step claimed just before it started, so that what a killed run left is still the
recipe's once the lock's folder exists) and whatever lies inside them. Before any step runs, an
out of a selected step that exists but is not owned (a user's file, folder or symlink) is
refused; `adopt` (`--adopt`) lets the step replace it: the original is moved aside before the
step and put back if the step fails. The lock file itself is only ever written over a lock of
ours; a `lock:` that names a directory or any other file is refused before any step runs.

Every run goes through one executor (`core.executors`): with one local job it runs each step in
the calling thread, otherwise it runs several at once (threads, or Ray tasks). On a Ray cluster a
step runs on whichever node has a CPU free, so the working directory must be on a filesystem
every node sees; a step whose node lacks it, or whose outs its node has and this machine does
not, stops the run with one line. SIGINT and SIGTERM cancel the Ray tasks (`ray.cancel`), and
each stops its step's process group on its node (docs/scale.md).

Modules, one concern each, lowest first; each imports only modules named before it:

    dag       Step, Recipe, the DAG of their deps, topological order
    quoting   where a `{var!q}` falls in a bash command (the quoting rule)
    parse     YAML, vars, substitution, foreach/matrix expansion, outs bounds -> Recipe
    lock      content hashes, the lock file, up-to-date checks, ownership and claims
    process   a step's command in its own process group, SIGINT/SIGTERM forwarding
    schedule  run_recipe: stale steps through one executor, outs cleared, adopted, undone
"""

from hrirobust.core.recipes.dag import Recipe, Step, dep_paths, step_deps, topological_order
from hrirobust.core.recipes.lock import (
    LOCK_KIND,
    LOCK_VERSION,
    artifact_identity,
    command_hash,
    path_hash,
    read_lock,
    step_status,
    write_lock,
)
from hrirobust.core.recipes.parse import load_recipe, out_problem, parse_recipe, substitute
from hrirobust.core.recipes.process import (
    GRACE_S,
    Interrupted,
    forward_signal,
    run_command,
    step_env,
)
from hrirobust.core.recipes.quoting import shell_contexts
from hrirobust.core.recipes.schedule import StepResult, run_recipe

__all__ = [
    "GRACE_S", "LOCK_KIND", "LOCK_VERSION", "Interrupted", "Recipe", "Step", "StepResult",
    "artifact_identity", "command_hash", "dep_paths", "forward_signal", "load_recipe",
    "out_problem", "parse_recipe", "path_hash", "read_lock", "run_command", "run_recipe",
    "shell_contexts", "step_deps", "step_env", "step_status", "substitute", "topological_order",
    "write_lock",
]
