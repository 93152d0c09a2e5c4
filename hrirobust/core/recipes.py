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
the calling thread, otherwise it runs several at once (threads, or Ray tasks).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import hashlib
import itertools
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from hrirobust.core.artifacts import MANIFEST, atomic_file, sha256_file
from hrirobust.core.config import load_yaml_text
from hrirobust.core.errors import UsageError
from hrirobust.core.locks import held_elsewhere

_VARNAME = r"(item(?:\.[A-Za-z0-9_]+)+|[A-Za-z_][A-Za-z0-9_]*)"
"""A var's name, or a field of a template's item (`item.seed`, `item.model.lr`)."""
_VAR = re.compile(r"(?<!\$)\{" + _VARNAME + r"(!q)?\}")
# `{var}` at the start of a YAML value would parse as a flow mapping; protect it before parsing
_VAR_RAW = re.compile(r"(?<![$\{])\{" + _VARNAME + r"(!q)?\}(?!\})")
_TOKEN = re.compile(r"HRIVAR(Q?)\.([A-Za-z0-9_.]+?)\.HRIVAR")
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
_KEY = re.compile(r"^[A-Za-z0-9_.-]+$")
"""What may follow `@` in the name of an expanded step."""
_WHOLE_VAR = re.compile(r"^\{([A-Za-z_][A-Za-z0-9_]*)\}$")
LOCK_VERSION = 2
"""2: artifacts are identified by their manifest less its creation time."""
LOCK_KIND = "hrirobust-recipe-lock"
"""The mark of a lock file, so that a run writes only over a lock of its own."""
GRACE_S = 10.0
"""How long a forwarded SIGINT/SIGTERM may take to end a step before its group gets SIGKILL."""


@dataclasses.dataclass(frozen=True)
class Step:
    """One recipe step after variable substitution."""

    name: str
    run: str
    deps: tuple[str, ...] = ()
    outs: tuple[str, ...] = ()
    line: int = 0
    """Line of the step in its recipe file (1-based; 0 when unknown)."""
    group: str = ""
    """The template (`foreach`/`matrix`) this step was expanded from ("": a plain step)."""


@dataclasses.dataclass(frozen=True)
class Recipe:
    path: Path
    vars: dict[str, Any]
    steps: tuple[Step, ...]
    lock_path: Path
    workdir: Path = dataclasses.field(default_factory=Path.cwd)
    """Where the steps run; every out lies inside it."""
    groups: Mapping[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    """Each `foreach`/`matrix` template's name -> the names of its expanded steps."""

    def step(self, name: str) -> Step:
        for s in self.steps:
            if s.name == name:
                return s
        raise UsageError(
            f"--only {name!r}: no such step in {self.path}; steps: "
            + ", ".join(s.name for s in self.steps)
            + (f"; templates: {', '.join(self.groups)}" if self.groups else "")
        )

    def select(self, name: str) -> list[str]:
        """The steps `name` stands for: that step, or every expansion of the template `name`."""
        if name in self.groups and not any(s.name == name for s in self.steps):
            return list(self.groups[name])
        return [self.step(name).name]


def substitute(text: str, variables: Mapping[str, Any], where: str = "", shell: bool = True) -> str:
    """Replace `{name}` by `variables[name]` and `{name!q}` by it quoted for the shell;
    `{{`/`}}` are literal braces. With `shell` False (paths: deps, outs) `!q` quotes nothing."""
    return _expand(text, variables, where, shell)[0]


_Quoted = tuple[int, str, str]
"""Where a `{name!q}` value starts in a command, its var's name, and the var it came through ("")."""


def _expand(text: str, variables: Mapping[str, Any], where: str = "", shell: bool = True,
            inner: Mapping[str, list[_Quoted]] | None = None) -> tuple[str, list[_Quoted]]:
    """`substitute`, also returning where each quoted value starts in the result.

    Args:
        inner: for a var whose own value holds quoted values, where they start in that value,
            so that they are checked where the var is used.
    """
    placeholder_l, placeholder_r = "\x00L", "\x00R"
    protected = text.replace("{{", placeholder_l).replace("}}", placeholder_r)
    parts: list[str] = []
    quoted: list[_Quoted] = []
    size = last = 0
    for m in [*_VAR.finditer(protected), None]:
        literal = protected[last:m.start() if m else None]
        parts.append(literal.replace(placeholder_l, "{").replace(placeholder_r, "}"))
        size += len(parts[-1])
        if m is None:
            break
        key, last = m.group(1), m.end()
        if key not in variables:
            raise UsageError(f"{where}{_unknown(key, variables)}")
        value = str(variables[key])
        if m.group(2) and shell:
            quoted.append((size, key, ""))
            value = shlex.quote(value)
        elif shell:
            quoted += [(size + k, name, via or key) for k, name, via in (inner or {}).get(key, [])]
        parts.append(value)
        size += len(value)
    return "".join(parts), quoted


def _unknown(key: str, variables: Mapping[str, Any]) -> str:
    """Why `{key}` has no value: an item field the items lack, or a var that is not defined."""
    fields = sorted(k for k in variables if k == "item" or k.startswith("item."))
    if key == "key":
        return "{key} is the key of a template's expansion, but this step has no 'foreach' or 'matrix'"
    if key == "item" or key.startswith("item."):
        if not fields:
            return (f"{{{key}}} is an item of a template, but this step has no 'foreach' or "
                    "'matrix'")
        return f"unknown item field {{{key}}}; this step's items have: " + ", ".join(
            f"{{{k}}}" for k in fields)
    return f"unknown variable {{{key}}}; define it under 'vars' or pass --set {key}=..."


_UNSAFE = {
    "'": "inside single quotes", "$'": "inside $'...' quotes", '"': "inside double quotes",
    "((": "inside an arithmetic expression", "$[": "inside an arithmetic expression",
    "#": "in a comment", "<<": "in a here-document",
    "?": "after a 'case' inside a quoted $(...), which this check does not follow",
}
"""Frames of `shell_contexts` in which a quoted value is not one literal word."""
_INHERIT = ("(", "${", "[")
"""Frames that take their context from the frame that holds them (a subshell, `${...}`)."""
_BREAK = frozenset(" \t\n;&|()<>")
"""Characters after which a new shell word starts (where `#` begins a comment)."""


def shell_contexts(command: str, offsets: set[int]) -> dict[int, str]:
    """Where each offset of a bash command falls: "" in a bare word (outside any quotes, also
    inside `$(...)`), else what holds it ("inside double quotes", "in a comment", ...).

    A small lexer that follows quotes, backslashes, backquotes, `$(...)`, `${...}`, comments,
    arithmetic and here-documents, and no more grammar than that. Where it could be wrong it
    answers "not a bare word": all that follows a here-document counts as inside it.
    """
    found: dict[int, str] = {}
    stack = ["$("]  # open frames; "$(" (the command itself, $(...), <(...)) starts afresh

    def context() -> str:
        return next((_UNSAFE.get(f, "") for f in reversed(stack) if f not in _INHERIT), "")

    def word(w: str, i: int) -> bool:
        end = i + len(w)
        return command.startswith(w, i) and (end == len(command) or command[end] in _BREAK)

    heredoc = False  # a `<<` was read: its body starts at the next newline
    i, n = 0, len(command)
    while i < n:
        if i in offsets:
            found[i] = context()
        top, c, width = stack[-1], command[i], 1
        plain = context() == ""
        word_start = i == 0 or command[i - 1] in _BREAK
        if top in ("<<", "?"):
            pass  # to the end
        elif top == "'":
            if c == "'":
                stack.pop()
        elif top == "#":
            if c == "\n":
                stack.pop()
                if heredoc and context() == "":
                    stack.append("<<")
        elif c == "\\":
            width = 2  # the next character is literal (in $'...' too)
        elif top == "$'":
            if c == "'":
                stack.pop()
        elif c == "`":
            # bash ends backquotes at the next unescaped one and parses what is inside again
            j = i + 1
            while j < n and command[j] != "`":
                j += 2 if command[j] == "\\" else 1
            for k in range(i + 1, min(j + 1, n)):
                if k in offsets:
                    found[k] = "inside backquotes"
            width = j + 1 - i
        elif c == "$":
            for token in ("$((", "$(", "$[", "${", "$'"):
                if command.startswith(token, i) and (token != "$'" or top != '"'):
                    stack.append(token.replace("$((", "(("))
                    width = len(token)
                    break
        elif top == '"':
            if c == '"':
                stack.pop()
        elif c in "'\"":
            stack.append(c)
        elif c == "}" and top == "${":
            stack.pop()
        elif c in "<>" and command.startswith("(", i + 1) and plain:
            stack.append("$(")  # process substitution: a command of its own
            width = 2
        elif c == "<" and command.startswith("<<", i) and plain:
            width = 3 if command.startswith("<<<", i) else 2
            heredoc = heredoc or width == 2
        elif c == "(" and command.startswith("((", i) and word_start and plain:
            stack.append("((")
            width = 2
        elif c == "(":
            stack.append("(")
        elif c == ")" and top == "((" and command.startswith("))", i):
            stack.pop()
            width = 2
        elif c == ")" and top in ("(", "$(") and len(stack) > 1:
            stack.pop()
        elif c == "[" and top in ("$[", "["):
            stack.append("[")
        elif c == "]" and top in ("$[", "["):
            stack.pop()
        elif c == "#" and word_start and plain:
            stack.append("#")
        elif c == "\n" and heredoc and plain:
            stack.append("<<")
        elif plain and word_start and word("case", i) and any(f not in _INHERIT + ("$(",) for f in stack):
            # its patterns end in a bare `)`, which would look like the end of the $(...)
            stack.append("?")
        for j in range(i + 1, min(i + width, n)):  # a value glued to what was just read
            if j in offsets and not found.get(j):
                found[j] = "right after a backslash" if c == "\\" else f"right after {command[i:j]!r}"
        i += width
    for j in offsets:  # `$` glues a following value into a parameter name
        if j > 0 and command[j - 1] == "$" and not found.get(j):
            found[j] = "right after '$'"
    return found


def _check_quoting(command: str, quoted: list[_Quoted], where: str) -> None:
    """Refuse a `{name!q}` that is not a bare word of `command` (see the module's quoting rule)."""
    contexts = shell_contexts(command, {offset for offset, _, _ in quoted})
    for offset, name, via in quoted:
        context = contexts.get(offset, "")
        if context:
            through = f" (through var '{via}')" if via else ""
            word = f"{{{via}}}" if via else f"{{{name}!q}}"
            raise UsageError(
                f"{where}{{{name}!q}}{through} is {context} in its 'run' command, where its quotes "
                f"do not hold; {word} brings its own quotes, so write it as a bare word: "
                f"echo {word}, not echo \"{word}\""
            )


def _resolve_vars(raw: Mapping[str, Any], where: str) -> tuple[dict[str, Any], dict[str, list[_Quoted]]]:
    """Vars may refer to other vars; resolve them in dependency order. Also returns, for each var
    whose value holds quoted values, where they start in it."""
    resolved: dict[str, Any] = {}
    inner: dict[str, list[_Quoted]] = {}
    pending = dict(raw)
    for _ in range(len(pending) + 1):
        progress = False
        for k, v in list(pending.items()):
            if isinstance(v, str):
                refs = {m.group(1) for m in _VAR.finditer(v)}
                if refs - set(resolved) & set(pending):
                    continue
                resolved[k], quoted = _expand(v, {**raw, **resolved}, f"{where}var '{k}': ", inner=inner)
                if quoted:
                    inner[k] = quoted
            else:
                resolved[k] = v
            del pending[k]
            progress = True
        if not pending:
            return resolved, inner
        if not progress:
            break
    raise UsageError(f"{where}vars {', '.join(sorted(pending))} refer to each other in a cycle")


def _untoken(data: Any) -> Any:
    if isinstance(data, str):
        return _TOKEN.sub(lambda m: "{" + m.group(2) + ("!q" if m.group(1) else "") + "}", data)
    if isinstance(data, list):
        return [_untoken(v) for v in data]
    if isinstance(data, dict):
        return {_untoken(k): _untoken(v) for k, v in data.items()}
    return data


def _step_lines(text: str) -> list[int]:
    """1-based line of each entry of the top-level `steps` list (best effort)."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return []
    if not isinstance(root, yaml.MappingNode):
        return []
    for key, value in root.value:
        if getattr(key, "value", None) == "steps" and isinstance(value, yaml.SequenceNode):
            return [item.start_mark.line + 1 for item in value.value]
    return []


def _str_list(value: Any, where: str, field: str) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    if isinstance(value, list) and all(isinstance(v, (str, int, float)) for v in value):
        return [str(v) for v in value]
    raise UsageError(f"{where}'{field}' must be a list of paths, got {value!r}")


def _make_step(name: str, s: Mapping[str, Any], variables: Mapping[str, Any],
               inner: Mapping[str, list[_Quoted]], line: int, where: str, group: str = "") -> Step:
    """One step from its raw mapping `s` with `variables` substituted (an expansion's item
    fields among them); the quoting rule is checked on its command."""
    sw = f"{where}step '{name}': "
    command, quoted = _expand(s["run"].strip(), variables, sw, inner=inner)
    _check_quoting(command, quoted, sw)
    return Step(
        name=name,
        run=command,
        deps=tuple(substitute(d, variables, sw, shell=False)
                   for d in _str_list(s.get("deps"), sw, "deps")),
        outs=tuple(_norm(substitute(o, variables, sw, shell=False))
                   for o in _str_list(s.get("outs"), sw, "outs")),
        line=line,
        group=group,
    )


_SCALAR = (str, int, float, bool)


def _source(value: Any, variables: Mapping[str, Any], where: str, what: str) -> list | dict:
    """What a `foreach`, a `matrix` or one of its dimensions ranges over: a list or mapping
    written in place, or `{var}` naming a var that holds one (a var given as text, as `--set`
    gives it, is read as YAML: `--set 'seeds=[0, 1]'`)."""
    if isinstance(value, str) and (m := _WHOLE_VAR.match(value.strip())):
        if m.group(1) not in variables:
            raise UsageError(f"{where}{what}: {_unknown(m.group(1), variables)}")
        value = variables[m.group(1)]
        if isinstance(value, str):
            try:
                value = load_yaml_text(value, f"var '{m.group(1)}'")
            except yaml.YAMLError:
                pass
    if not isinstance(value, (list, dict)):
        raise UsageError(f"{where}{what} must be a list, a mapping, or {{var}} naming one; "
                         f"got {value!r}")
    if not value:
        raise UsageError(f"{where}{what} is empty, so the step would expand to nothing; give it "
                         "at least one item")
    return value


def _key_part(value: Any, fallback: str, where: str) -> str:
    """The part of an expanded step's name that an item gives: a scalar's text, else `fallback`
    (its index, as DVC names items that are mappings or lists)."""
    key = str(value) if isinstance(value, _SCALAR) else fallback
    if not _KEY.match(key):
        raise UsageError(f"{where}item {value!r} cannot name a step (letters, digits, '_', '-', "
                         "'.'); key it by a name that can: a mapping of name: item")
    return key


def _combinations(s: Mapping[str, Any], variables: Mapping[str, Any],
                  where: str) -> list[tuple[str, Any]]:
    """(key, item) of each expansion of a template: for `foreach` over a list the item is each
    element (key: its text, or its index when it is a mapping or list), over a mapping each
    value (key: its key); for `matrix` the item is a mapping of dimension -> value for each
    combination (key: the dimensions' parts joined by '-'; a mapping dimension's parts are its
    keys, a list dimension's its values, or NAME + index for values that are not scalars)."""
    if "foreach" in s and "matrix" in s:
        raise UsageError(f"{where}give 'foreach' or 'matrix', not both")
    if "foreach" in s:
        items = _source(s["foreach"], variables, where, "'foreach'")
        if isinstance(items, dict):
            return [(_key_part(str(k), "", where), v) for k, v in items.items()]
        return [(_key_part(v, str(i), where), v) for i, v in enumerate(items)]
    dims = _source(s["matrix"], variables, where, "'matrix'")
    if not isinstance(dims, dict):
        raise UsageError(f"{where}'matrix' must be a mapping of name: list of values")
    axes = []
    for dim, values in dims.items():
        if not isinstance(dim, str) or not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", dim):
            raise UsageError(f"{where}matrix dimension {dim!r} needs a name of letters, digits, '_'")
        values = _source(values, variables, where, f"matrix dimension '{dim}'")
        if isinstance(values, dict):
            axes.append([(dim, _key_part(str(k), "", where), v) for k, v in values.items()])
        else:
            axes.append([(dim, _key_part(v, f"{dim}{i}", where), v) for i, v in enumerate(values)])
    return [("-".join(part for _, part, _ in combo), {dim: v for dim, _, v in combo})
            for combo in itertools.product(*axes)]


def _item_vars(key: str, item: Any, variables: Mapping[str, Any], inner: Mapping[str, list[_Quoted]],
               where: str) -> tuple[dict[str, Any], dict[str, list[_Quoted]]]:
    """The vars an expansion adds: `key`, and `item` (a scalar) or `item.FIELD` (each field of a
    mapping, each index of a list, nested: `item.model.lr`). Text in an item may use the
    recipe's vars, substituted as in a var's value."""
    found: dict[str, Any] = {"key": key}
    quoted_in: dict[str, list[_Quoted]] = {}

    def walk(name: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{name}.{k}", v)
        elif isinstance(value, list):
            for k, v in enumerate(value):
                walk(f"{name}.{k}", v)
        elif isinstance(value, str):
            found[name], quoted = _expand(value, variables, f"{where}{{{name}}}: ", inner=inner)
            if quoted:
                quoted_in[name] = quoted
        elif isinstance(value, _SCALAR):
            found[name] = value
        else:
            raise UsageError(f"{where}{{{name}}} is {value!r}; an item holds text, numbers, "
                             "booleans, lists and mappings")

    walk("item", item)
    return found, quoted_in


def parse_recipe(text: str, path: str | os.PathLike = "<recipe>",
                 overrides: Mapping[str, Any] | None = None,
                 workdir: str | os.PathLike | None = None) -> Recipe:
    """Parse recipe YAML text into a validated `Recipe` (DAG checked, vars substituted, outs
    bounded to `workdir`, the current directory by default)."""
    path = Path(path)
    text = _VAR_RAW.sub(lambda m: f"HRIVAR{'Q' if m.group(2) else ''}.{m.group(1)}.HRIVAR", text)
    try:
        data = _untoken(load_yaml_text(text, str(path)))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise UsageError(f"{path}{where}: invalid YAML: {problem}") from e
    if not isinstance(data, dict):
        raise UsageError(f"{path}: a recipe is a mapping with 'vars' and 'steps'")
    unknown = set(data) - {"vars", "steps", "lock", "description"}
    if unknown:
        raise UsageError(
            f"{path}: unknown top-level key(s) {', '.join(sorted(map(str, unknown)))}; "
            "expected vars, steps, lock, description"
        )
    raw_vars = data.get("vars") or {}
    if not isinstance(raw_vars, dict):
        raise UsageError(f"{path}: 'vars' must be a mapping of name: value")
    for k in overrides or {}:
        if k not in raw_vars:
            raise UsageError(
                f"--set {k}=...: {path} has no var '{k}'; its vars: {', '.join(map(str, raw_vars)) or 'none'}"
            )
    variables, inner = _resolve_vars({**raw_vars, **(overrides or {})}, f"{path}: ")
    raw_steps = data.get("steps")
    if not isinstance(raw_steps, list) or not raw_steps:
        raise UsageError(f"{path}: 'steps' must be a non-empty list of steps")
    lines = _step_lines(text)
    steps: list[Step] = []
    groups: dict[str, tuple[str, ...]] = {}
    seen: set[str] = set()
    for i, s in enumerate(raw_steps):
        line = lines[i] if i < len(lines) else 0
        where = f"{path} line {line}: " if line else f"{path} step {i + 1}: "
        if not isinstance(s, dict):
            raise UsageError(f"{where}a step is a mapping with name, run, deps, outs")
        bad = set(s) - {"name", "run", "deps", "outs", "description", "foreach", "matrix"}
        if bad:
            raise UsageError(
                f"{where}unknown step key(s) {', '.join(sorted(map(str, bad)))}; "
                "expected name, run, deps, outs (and foreach or matrix for a template"
                + (", with run, deps and outs beside it: there is no 'do:')" if "do" in bad else ")")
            )
        name = s.get("name")
        if not isinstance(name, str) or not _NAME.match(name):
            raise UsageError(f"{where}step needs a 'name' of letters, digits, '_', '-', '.'")
        if name in seen or name in groups:
            raise UsageError(f"{where}duplicate step name '{name}'")
        run = s.get("run")
        if not isinstance(run, str) or not run.strip():
            raise UsageError(f"{where}step '{name}' needs a 'run' command")
        if "foreach" not in s and "matrix" not in s:
            seen.add(name)
            steps.append(_make_step(name, s, variables, inner, line, where))
            continue
        expanded = []
        for key, item in _combinations(s, variables, f"{where}step '{name}': "):
            full = f"{name}@{key}"
            if full in seen:
                raise UsageError(f"{where}step '{name}': two of its items expand to the same step "
                                 f"'{full}'; give each item a different value or key")
            seen.add(full)
            item_vars, item_inner = _item_vars(key, item, variables, inner, f"{where}step '{full}': ")
            steps.append(_make_step(full, s, {**variables, **item_vars}, {**inner, **item_inner},
                                    line, where, group=name))
            expanded.append(full)
        groups[name] = tuple(expanded)
    # a dep naming a template stands for all of its expanded steps
    steps = [dataclasses.replace(st, deps=tuple(dict.fromkeys(
        e for d in st.deps for e in (groups[d] if d in groups else (d,))))) for st in steps]
    lock = data.get("lock")
    lock_path = Path(substitute(str(lock), variables, shell=False)) if lock else _default_lock(path, steps)
    root = Path(os.path.realpath(workdir if workdir is not None else os.getcwd()))
    for s, line in ((s, s.line) for s in steps):
        where = f"{path} line {line}: " if line else f"{path}: "
        for o in s.outs:
            problem = out_problem(o, root, path, lock_path)
            if problem:
                raise UsageError(f"{where}step '{s.name}': out '{o}' {problem}; a failed or "
                                 "interrupted step removes its outs, so they must be its own files")
    recipe = Recipe(path, variables, tuple(steps), lock_path, root, groups)
    topological_order(recipe)
    return recipe


def _inside(child: str, parent: str) -> bool:
    return child == parent or child.startswith(parent.rstrip(os.sep) + os.sep)


def out_problem(out: str, root: str | os.PathLike, recipe_path: str | os.PathLike | None = None,
                lock_path: str | os.PathLike | None = None) -> str | None:
    """Why `out` may not be a step's out (None: it may): it must resolve (symlinks followed)
    strictly inside `root` and must not be or contain the recipe file or the lock file."""
    root = os.path.realpath(root)
    real = os.path.realpath(os.path.join(root, out))
    if real == root:
        return f"is the working directory {root} itself"
    if not _inside(real, root):
        return f"resolves to {real}, outside the working directory {root}"
    for what, p in (("the recipe file", recipe_path), ("the lock file", lock_path)):
        if p is not None and str(p) and not str(p).startswith("<"):
            rp = os.path.realpath(os.path.join(root, p))
            if _inside(rp, real):
                return f"is or contains {what} {p}"
    return None


def _norm(p: str) -> str:
    return os.path.normpath(p)


def _default_lock(path: Path, steps: list[Step]) -> Path:
    outs = [os.path.abspath(o) for s in steps for o in s.outs]
    base = Path(os.path.commonpath(outs)) if outs else Path.cwd()
    if any(os.path.abspath(o) == str(base) for o in outs):
        base = base.parent
    return base / f".{path.stem}.recipe.lock"


def load_recipe(path: str | os.PathLike, overrides: Mapping[str, Any] | None = None) -> Recipe:
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"recipe {p} does not exist; give the path of a recipe YAML file")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise UsageError(f"recipe {p} is not UTF-8 text (byte {e.start}); save it as UTF-8") from e
    return parse_recipe(text, p, overrides)


def step_deps(recipe: Recipe) -> dict[str, list[str]]:
    """For each step, the names of the steps it depends on (checks that every dep is known)."""
    producer: dict[str, str] = {}
    for s in recipe.steps:
        for o in s.outs:
            if o in producer:
                raise UsageError(f"{recipe.path}: '{o}' is an out of both '{producer[o]}' and '{s.name}'")
            producer[o] = s.name
    names = {s.name for s in recipe.steps}
    edges: dict[str, list[str]] = {}
    for s in recipe.steps:
        ups: list[str] = []
        for d in s.deps:
            nd = _norm(d)
            if d in names:
                up = d
            elif nd in producer:
                up = producer[nd]
            else:
                # a dep inside another step's out (e.g. out/model/weights.safetensors)
                up = next((producer[o] for o in producer if nd.startswith(o + os.sep)), None)
                if up is None:
                    if not os.path.exists(d):
                        raise UsageError(
                            f"{recipe.path} line {s.line}: step '{s.name}' depends on '{d}', which "
                            "is neither a step, another step's out, nor an existing path"
                        )
                    continue
            if up == s.name:
                raise UsageError(f"{recipe.path}: step '{s.name}' depends on its own out '{d}' (a cycle)")
            if up not in ups:
                ups.append(up)
        edges[s.name] = ups
    return edges


def topological_order(recipe: Recipe) -> list[str]:
    """Step names in an order that respects deps; a cycle is a UsageError naming it."""
    edges = step_deps(recipe)
    order: list[str] = []
    state: dict[str, int] = {}  # 1 visiting, 2 done

    def visit(n: str, stack: list[str]) -> None:
        if state.get(n) == 2:
            return
        if state.get(n) == 1:
            cycle = stack[stack.index(n):] + [n]
            raise UsageError(f"{recipe.path}: steps form a cycle: {' -> '.join(cycle)}")
        state[n] = 1
        for up in edges[n]:
            visit(up, stack + [n])
        state[n] = 2
        order.append(n)

    for s in recipe.steps:
        visit(s.name, [])
    return order


# ---------------------------------------------------------------- hashing and the lock


def path_hash(p: str | os.PathLike) -> str | None:
    """A content hash of a file or directory (None when missing).

    An artifact directory is identified by its manifest less its creation time (the manifest
    lists its files and the inputs' identities, so the same content gives the same hash);
    other directories by the hashes of all their files.
    """
    p = Path(p)
    if p.is_file():
        return "file:" + sha256_file(p)
    if p.is_dir():
        if (p / MANIFEST).is_file():
            return "artifact:" + artifact_identity(p)
        h = hashlib.sha256()
        for f in sorted(x for x in p.rglob("*") if x.is_file()):
            h.update(str(f.relative_to(p)).encode())
            h.update(sha256_file(f).encode())
        return "dir:" + h.hexdigest()
    return None


def artifact_identity(path: str | os.PathLike) -> str:
    """sha256 of an artifact's manifest without its `created` time, with each listed data file's
    sha256 (a manifest that does not parse is hashed as bytes)."""
    p = Path(path)
    try:
        manifest = json.loads((p / MANIFEST).read_text(encoding="utf-8"))
    except (ValueError, OSError, RecursionError):
        return sha256_file(p / MANIFEST)
    if not isinstance(manifest, dict):
        return sha256_file(p / MANIFEST)
    manifest.pop("created", None)
    files = manifest.get("files")
    if isinstance(files, list):
        manifest["files"] = {str(f): (sha256_file(p / str(f)) if (p / str(f)).is_file() else None)
                             for f in files}
    return hashlib.sha256(json.dumps(manifest, sort_keys=True).encode()).hexdigest()


def command_hash(step: Step) -> str:
    return hashlib.sha256(step.run.encode()).hexdigest()


def _parse_lock(path: Path) -> dict[str, Any] | None:
    """The content of the lock file at `path` (None: there is none).

    Raises:
        UsageError: the path holds something that is not a lock of ours (a directory, a symlink,
            a user's file), which a run must never write over.
    """
    if not os.path.lexists(path):
        above = path.parent
        while not os.path.lexists(above) and above != above.parent:
            above = above.parent
        if not above.is_dir():  # the lock could never be written there
            raise UsageError(f"lock {path}: {above} is not a directory; name another file with 'lock:'")
        return None
    kind = "a symlink" if path.is_symlink() else "a directory" if path.is_dir() else (
        "" if path.is_file() else "not a regular file")
    if kind:
        raise UsageError(f"lock {path} is {kind}; a recipe's lock is a file it writes: name another "
                         "file with 'lock:'")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        data = None
    if not _is_lock(data):
        raise UsageError(f"lock {path} exists and is not a hrirobust recipe lock, so a run would write "
                         "over it; move it away, or name another file with 'lock:'")
    return data


def _is_lock(data: Any) -> bool:
    """Whether parsed JSON is a lock of ours: marked with `LOCK_KIND`, or the unmarked
    `{"version", "steps"}` that runs wrote before the mark."""
    if not isinstance(data, dict) or not isinstance(data.get("steps"), dict):
        return False
    if not all(isinstance(e, dict) for e in data["steps"].values()):
        return False
    if data.get("kind") == LOCK_KIND:
        return isinstance(data.get("claimed", []), list)
    return set(data) == {"version", "steps"} and isinstance(data["version"], int)


def read_lock(path: Path) -> dict[str, Any]:
    """The step entries of the lock at `path`: {} when there is none, it is of another version
    (its steps re-run) or it is not a lock of ours."""
    try:
        data = _parse_lock(Path(path))
    except UsageError:
        return {}
    if data is None or data.get("version") != LOCK_VERSION:
        return {}
    return data["steps"]


def write_lock(path: Path, steps: Mapping[str, Any], claimed: Iterable[str] = ()) -> None:
    """Write a lock: the entries of `steps` and the outs `claimed` by steps that started."""
    data: dict[str, Any] = {"kind": LOCK_KIND, "version": LOCK_VERSION, "steps": dict(steps)}
    if claimed:
        data["claimed"] = sorted(claimed)
    with atomic_file(path) as f:
        json.dump(data, f, indent=2, sort_keys=True)
        f.write("\n")


def _entry_outs(entry: Mapping[str, Any]) -> list[str]:
    """The outs a lock entry lists."""
    outs = entry.get("outs")
    return [str(o) for o in outs] if isinstance(outs, dict) else []


@dataclasses.dataclass
class _Lock:
    """A run's lock: the entries of the steps that succeeded and the outs claimed by steps
    that started and have not ended (what a killed run left is still the recipe's)."""

    path: Path
    root: str
    steps: dict[str, Any]
    claimed: set[str]

    @classmethod
    def load(cls, recipe: Recipe) -> _Lock:
        """The recipe's lock (empty when there is none); a UsageError when its path holds
        anything but a lock of ours."""
        data = _parse_lock(recipe.lock_path) or {}
        steps = dict(data.get("steps", {}))
        claimed = {str(c) for c in data.get("claimed", [])}
        if data and data.get("version") != LOCK_VERSION:
            # entries of another version are stale (their steps re-run), but their outs are ours
            claimed |= {o for e in steps.values() for o in _entry_outs(e)}
            steps = {}
        return cls(recipe.lock_path, str(recipe.workdir), steps, claimed)

    def owns(self, out: str) -> bool:
        """Whether `out` is, or lies inside, an out the recipe wrote."""
        mine = self.claimed.union(*(_entry_outs(e) for e in self.steps.values()))
        path = os.path.normpath(os.path.join(self.root, out))
        return any(_inside(path, os.path.normpath(os.path.join(self.root, m))) for m in mine)

    def save(self, create: bool = True) -> None:
        """Write the lock (an empty one is removed). With `create` False it is written only
        where its folder exists: a claim must not make the folder a step is about to make."""
        if not self.steps and not self.claimed:
            if os.path.lexists(self.path):
                self.path.unlink()  # ours: `load` checked it
        elif create or self.path.parent.is_dir():
            write_lock(self.path, self.steps, self.claimed)


def dep_paths(recipe: Recipe, step: Step) -> list[str]:
    """The paths a step's deps stand for: a step name stands for that step's outs."""
    by_name = {s.name: s for s in recipe.steps}
    out: list[str] = []
    for d in step.deps:
        for p in (by_name[d].outs if d in by_name else (d,)):
            if p not in out:
                out.append(p)
    return out


def step_status(recipe: Recipe, step: Step, lock: Mapping[str, Any]) -> tuple[bool, str]:
    """(up_to_date, reason) of a step against its lock entry and the files now on disk."""
    entry = lock.get(step.name) or _renamed_entry(step, lock)
    if entry is None:
        return False, "never ran"
    if entry.get("cmd") != command_hash(step):
        return False, "command changed"
    deps = {d: path_hash(d) for d in dep_paths(recipe, step) if os.path.exists(d)}
    if deps != entry.get("deps", {}):
        return False, "deps changed"
    for o in step.outs:
        h = path_hash(o)
        if h is None:
            return False, f"out {o} missing"
        if entry.get("outs", {}).get(o) != h:
            return False, f"out {o} changed"
    return True, "up to date"


def _renamed_entry(step: Step, lock: Mapping[str, Any]) -> Mapping[str, Any] | None:
    """The lock entry of `step` under another name: one with its command and exactly its outs
    (no two steps share an out, so it is this step renamed, e.g. pasted steps rewritten as a
    template, whose expansions need not run again)."""
    cmd, outs = command_hash(step), set(step.outs)
    return next((e for e in lock.values()
                 if isinstance(e, dict) and e.get("cmd") == cmd and set(_entry_outs(e)) == outs), None)


def _lock_entry(recipe: Recipe, step: Step) -> dict[str, Any]:
    return {
        "cmd": command_hash(step),
        "deps": {d: path_hash(d) for d in dep_paths(recipe, step) if os.path.exists(d)},
        "outs": {o: path_hash(o) for o in step.outs},
    }


# ---------------------------------------------------------------- running


def step_env() -> dict[str, str]:
    """The environment steps run in: ours, with this interpreter's bin directory first on PATH
    so `hrirobust` in a step is the installation running the recipe."""
    import sys

    env = dict(os.environ)
    bindir = os.path.dirname(sys.executable)
    env["PATH"] = bindir + os.pathsep + env.get("PATH", "")
    return env


_running: set[subprocess.Popen] = set()
"""Step processes of this runner that have not ended (each leads its own process group)."""
_running_guard = threading.Lock()


def run_command(cmd: str, cwd: str, env: Mapping[str, str] | None, capture: bool) -> tuple[int, str]:
    """Run a shell command in a session of its own; returns (exit code, captured output or "").

    The step leads its own process group, so a terminal's Ctrl-C reaches only the runner, which
    forwards it (`forward_signal`) and cleans up; a signal never lands half-way in a step."""
    with _running_guard:
        proc = subprocess.Popen(
            cmd, shell=True, cwd=cwd, env=dict(env) if env is not None else None,
            stdout=subprocess.PIPE if capture else None,
            stderr=subprocess.STDOUT if capture else None,
            text=True, executable="/bin/bash", start_new_session=True,
        )
        _running.add(proc)
    try:
        out, _ = proc.communicate()
    finally:
        with _running_guard:
            _running.discard(proc)
    return proc.returncode, out or ""


def forward_signal(signum: int) -> None:
    """Send `signum` to the process group of every running step."""
    with _running_guard:
        procs = list(_running)
    for proc in procs:
        try:
            os.killpg(proc.pid, signum)
        except (ProcessLookupError, PermissionError):
            pass


class Interrupted(KeyboardInterrupt):
    """The run was stopped by SIGINT or SIGTERM (after its steps ended and were cleaned up)."""

    def __init__(self, signum: int):
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = signum


class _Signals:
    """While a run is in progress (in the main thread): SIGINT/SIGTERM set `signum`, are
    forwarded to the steps' process groups, and after `GRACE_S` the groups still alive get
    SIGKILL. Elsewhere (another thread) nothing is installed."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}
        self._timer: threading.Timer | None = None

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        first = self.signum is None
        self.signum = signum if first else self.signum
        forward_signal(signum)
        if first:
            self._timer = threading.Timer(GRACE_S, forward_signal, (signal.SIGKILL,))
            self._timer.daemon = True
            self._timer.start()

    def __exit__(self, *exc: object) -> None:
        if self._timer is not None:  # every step has ended: nothing is left to kill
            self._timer.cancel()
        for sig, old in self._old.items():
            signal.signal(sig, old)


@dataclasses.dataclass
class StepResult:
    name: str
    status: str
    """'ran', 'up to date', 'failed', 'blocked' (a dep failed), 'would run' (dry run)."""
    seconds: float = 0.0
    detail: str = ""


_BROKEN = ("failed", "blocked")


@dataclasses.dataclass
class _Started:
    """A step handed to the executor."""

    step: Step
    t0: float
    before: dict[str, str | None]
    """Hash of each out before the step ran (None: missing), to tell which outs it wrote."""
    claimed: set[str] = dataclasses.field(default_factory=set)
    """The outs this start claimed in the lock (withdrawn if the step fails)."""
    aside: dict[str, Path] = dataclasses.field(default_factory=dict)
    """Adopted outs moved aside before the step: out -> where the original waits."""


def run_recipe(
    recipe: Recipe,
    force: bool = False,
    dry_run: bool = False,
    only: str | None = None,
    jobs: int = 1,
    executor: str = "local",
    address: str | None = None,
    on_event: Callable[[str, Step, StepResult | None], None] | None = None,
    adopt: bool = False,
) -> list[StepResult]:
    """Run the recipe's stale steps in dependency order.

    Args:
        force: run every selected step even when up to date.
        dry_run: report what would run, run nothing.
        only: run just this step.
        jobs: how many independent steps run at once (1: one after another, in this thread).
        executor: "local" (threads launching subprocesses) or "ray" (steps as Ray tasks).
        address: the Ray cluster's address (None: start a local Ray).
        on_event: called with ("start" | "done", step, result) for display.
        adopt: let steps replace outs that exist but the recipe did not write (each is moved
            aside before its step and put back if the step fails); without it they are refused.

    Returns:
        One result per selected step, in dependency order.

    Raises:
        UsageError: before any step runs, when the lock's path holds anything but a lock of ours,
            or (without `adopt`) an out of a selected step exists that the recipe did not write.
    """
    from hrirobust.core.executors import make_executor

    if jobs < 1:
        raise UsageError(f"--jobs {jobs} must be at least 1")
    selected = _plan(recipe, only)
    lock = _Lock.load(recipe)
    foreign = _foreign_outs(recipe, selected, lock)
    if foreign and not adopt:
        (name, out), more = foreign[0], len(foreign) - 1
        raise UsageError(
            f"{recipe.path}: step '{name}' would replace '{out}', which exists but was not written "
            f"by this recipe (its lock {recipe.lock_path} does not list it)"
            + (f", nor {more} more of its outs" if more else "")
            + "; move it away, or pass --adopt to let the recipe replace it"
        )
    if dry_run:
        return _would_run(recipe, selected, lock.steps, force)
    # Concurrent steps would interleave their output on the terminal, and Ray's is remote.
    capture = jobs > 1 or executor == "ray"
    running: dict[cf.Future, _Started] = {}
    with _Signals() as sigs:
        try:
            with make_executor(executor, jobs, address, kind="thread") as ex:
                try:
                    results = _schedule(recipe, selected, lock, force, ex, jobs, capture,
                                        on_event or (lambda *a: None), running, sigs,
                                        {out for _, out in foreign})
                except BaseException:
                    forward_signal(signal.SIGTERM)  # stop the steps before the executor waits for them
                    raise
        except BaseException:
            # Interrupted another way (an exception, a signal in a thread without handlers): the
            # steps still marked running did not finish, so what they wrote is partial.
            for started in running.values():
                _undo(recipe, started, lock)
            with contextlib.suppress(OSError, UsageError):  # keep the error that stopped the run
                lock.save(create=False)
            raise
    if sigs.signum is not None:
        raise Interrupted(sigs.signum)
    return [results[n] for n in selected]


def _plan(recipe: Recipe, only: str | None) -> list[str]:
    """The names of the steps a run covers, in dependency order: all, or just `only` (a step,
    or a template: all of its expanded steps)."""
    if only is None:
        return topological_order(recipe)
    chosen = set(recipe.select(only))  # a UsageError listing the steps when there is no such step
    return [n for n in topological_order(recipe) if n in chosen]


def _foreign_outs(recipe: Recipe, selected: list[str], lock: _Lock) -> list[tuple[str, str]]:
    """(step, out) for each out of the selected steps that exists but the recipe did not write.
    An out that a live writer holds is left to its step, which will not start."""
    by_name = {s.name: s for s in recipe.steps}
    return [(n, o) for n in selected for o in by_name[n].outs
            if os.path.lexists(p := Path(recipe.workdir) / o) and not lock.owns(o)
            and not held_elsewhere(p)]


def _would_run(recipe: Recipe, selected: list[str], lock: Mapping[str, Any],
               force: bool) -> list[StepResult]:
    """The dry run: which selected steps are stale, or downstream of a stale one, and why."""
    edges = step_deps(recipe)
    by_name = {s.name: s for s in recipe.steps}
    stale: set[str] = set()
    results = []
    for n in selected:
        ok, why = step_status(recipe, by_name[n], lock)
        if force or not ok or any(u in stale for u in edges[n]):
            stale.add(n)
            reason = "forced" if force else (why if not ok else "a dep will re-run")
            results.append(StepResult(n, "would run", detail=reason))
        else:
            results.append(StepResult(n, "up to date"))
    return results


def _schedule(recipe: Recipe, selected: list[str], lock: _Lock, force: bool, ex: Any,
              slots: int, capture: bool, notify: Callable, running: dict[cf.Future, _Started],
              sigs: _Signals | None = None, adopted: set[str] = frozenset()) -> dict[str, StepResult]:
    """Start each selected step once the selected steps it depends on are done, at most
    `slots` at a time, until every one has a result. `running` is kept up to date for the
    caller (what to clean up if this is interrupted). Once `sigs` has caught a signal no step
    starts; the running ones end (the signal was forwarded) and are settled as failed.
    `adopted` are the outs, not the recipe's, that the caller let the steps replace."""
    edges = step_deps(recipe)
    by_name = {s.name: s for s in recipe.steps}
    results: dict[str, StepResult] = {}
    cwd, env = str(recipe.workdir), step_env()
    owners = {o: s.name for s in recipe.steps for o in s.outs}

    def settle(name: str, result: StepResult) -> None:
        results[name] = result
        notify("done", by_name[name], result)

    # `selected` is in dependency order and a step waits only for earlier selected steps, so
    # whenever nothing is running the first pending step can be settled or started.
    pending = list(selected)
    while pending or running:
        for n in list(pending):
            ups = [results.get(u) for u in edges[n] if u in selected]
            if any(r is not None and r.status in _BROKEN for r in ups):
                pending.remove(n)
                settle(n, StepResult(n, "blocked", detail="a dependency failed"))
                continue
            if None in ups:
                continue
            if sigs is not None and sigs.signum is not None:
                pending.remove(n)
                settle(n, StepResult(n, "blocked", detail="the run was interrupted"))
                continue
            if len(running) >= slots:
                break
            pending.remove(n)
            step = by_name[n]
            ok, why = step_status(recipe, step, lock.steps)
            if ok and not force:
                settle(n, StepResult(n, "up to date"))
                continue
            busy = next((f"{o} is being written by {h}" for o in step.outs
                         if (h := held_elsewhere(Path(recipe.workdir) / o))), None)
            if busy:  # e.g. the orphan of a killed run: leave it and its outs alone
                settle(n, StepResult(n, "failed", detail=f"not started: {busy}"))
                continue
            started = _start(recipe, step, lock, adopted, owners)
            notify("start", step, StepResult(n, "running", detail=why))
            # With one local job, `submit` runs the step here and returns a finished future.
            running[ex.submit(run_command, step.run, cwd, env, capture)] = started
        if not running:
            continue
        done, _ = cf.wait(list(running), return_when=cf.FIRST_COMPLETED)
        for fut in done:
            started = running[fut]
            settle(started.step.name, _finish(recipe, started, fut, lock))
            del running[fut]
    return results


def _start(recipe: Recipe, step: Step, lock: _Lock, adopted: set[str],
           owners: Mapping[str, str]) -> _Started:
    """Ready a stale step to run: claim in the lock the outs it is about to write (before it
    writes anything), move its adopted outs aside and clear the others."""
    started = _Started(step, time.perf_counter(), {o: path_hash(o) for o in step.outs})
    try:
        started.claimed = {o for o in step.outs if not lock.owns(o)}
        if started.claimed:
            lock.claimed |= started.claimed
            lock.save(create=False)
        for o in step.outs:
            p = Path(recipe.workdir) / o
            if o in adopted and os.path.lexists(p):
                aside = p.parent / f".{p.name}.recipe-aside-{uuid.uuid4().hex[:8]}"
                os.rename(p, aside)  # a symlink moves as itself, a folder whole
                started.aside[o] = aside
        _clear_outs(recipe, step, owners)
    except BaseException:  # e.g. an unwritable folder: the step never runs, so nothing is its
        _undo(recipe, started, lock)
        raise
    return started


def _finish(recipe: Recipe, started: _Started, fut: cf.Future, lock: _Lock) -> StepResult:
    """The result of a finished step: on success its lock entry is written (and the originals
    of its adopted outs are dropped), on failure (a forwarded signal included) it is undone
    (`_undo`; its lock entry stays as it was)."""
    step = started.step
    try:
        code, output = fut.result()
    except Exception as e:  # the executor itself failed (e.g. a Ray worker died)
        code, output = 1, f"{type(e).__name__}: {e}"
    secs = time.perf_counter() - started.t0
    if code == 0:
        missing = [o for o in step.outs if not os.path.exists(o)]
        if missing:
            code = 1
            output += f"\nstep '{step.name}' exited 0 but did not create {', '.join(missing)}"
    if code != 0:
        notes = _undo(recipe, started, lock)
        if started.claimed:
            lock.save(create=False)
        detail = "\n".join(x for x in (f"exit code {code}", output.rstrip(), *notes) if x)
        return StepResult(step.name, "failed", secs, detail)
    _record(recipe, step, lock)
    for aside in started.aside.values():  # adopted: the recipe's out replaces the original
        _drop(aside)
    return StepResult(step.name, "ran", secs, output)


def _record(recipe: Recipe, step: Step, lock: _Lock) -> None:
    """Write `step`'s lock entry now, so that a later failure or interruption keeps it."""
    lock.steps[step.name] = _lock_entry(recipe, step)
    names = {s.name for s in recipe.steps}
    for gone in [n for n, e in lock.steps.items()  # the entry of this step under an old name
                 if n not in names and set(_entry_outs(e)) <= set(step.outs) and _entry_outs(e)]:
        del lock.steps[gone]
    lock.claimed -= set(step.outs)  # the entry lists them now
    lock.save()


def _undo(recipe: Recipe, started: _Started, lock: _Lock) -> list[str]:
    """Undo a step that failed or was interrupted: remove the outs it created or changed, put
    back the originals of its adopted outs and withdraw its claims (the caller saves the lock).
    Returns a line for each original that could not be put back."""
    notes = []
    for o in started.step.outs:
        p = Path(recipe.workdir) / o
        if o in started.aside:
            aside = started.aside.pop(o)  # once: a second undo must not remove the original
            _remove(recipe, o)
            try:
                if os.path.lexists(p):  # _remove refused: leave the original where it waits
                    raise FileExistsError(p)
                os.rename(aside, p)
            except OSError:
                notes.append(f"the original of {o} is kept at {aside}")
        elif path_hash(o) != started.before.get(o):
            _remove(recipe, o)
    lock.claimed -= started.claimed
    return notes


def _drop(path: Path) -> None:
    """Remove a file, symlink or folder (an original an adopted out replaced)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _remove(recipe: Recipe, out: str) -> None:
    """Remove one out, checking its bounds again now (a step may have made a path component a
    symlink since the recipe was parsed)."""
    p = Path(recipe.workdir) / out
    if out_problem(out, recipe.workdir, recipe.path, recipe.lock_path) or held_elsewhere(p):
        return
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    elif p.exists() or p.is_symlink():
        p.unlink()


def _clear_outs(recipe: Recipe, step: Step, owners: Mapping[str, str]) -> None:
    """Before a stale step runs, remove its outs left from an earlier run (as DVC does), so an
    append-style step starts from nothing; an out that holds another step's out is kept."""
    for o in step.outs:
        if any(n != step.name and _inside(other, o) for other, n in owners.items()):
            continue
        _remove(recipe, o)
