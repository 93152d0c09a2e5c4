"""Parsing a recipe: its YAML, vars and `{var}` / `{var!q}` substitution, `foreach` / `matrix`
expansion of templates, and the bounds of outs, into a checked `Recipe`."""

from __future__ import annotations

import dataclasses
import itertools
import os
import re
import shlex
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from hrirobust.core.config import load_yaml_text
from hrirobust.core.errors import UsageError
from hrirobust.core.recipes.dag import Recipe, Step, topological_order
from hrirobust.core.recipes.quoting import _check_quoting, _Quoted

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


def substitute(text: str, variables: Mapping[str, Any], where: str = "", shell: bool = True) -> str:
    """Replace `{name}` by `variables[name]` and `{name!q}` by it quoted for the shell;
    `{{`/`}}` are literal braces. With `shell` False (paths: deps, outs) `!q` quotes nothing."""
    return _expand(text, variables, where, shell)[0]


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


def _resolve_vars(raw: Mapping[str, Any], where: str) -> tuple[dict[str, Any], dict[str, list[_Quoted]]]:
    """Vars may refer to other vars; resolve them in dependency order. Also returns, for each var
    whose value holds quoted values, where they start in it."""
    resolved: dict[str, Any] = {}
    inner: dict[str, list[_Quoted]] = {}
    pending = dict(raw)
    for _ in range(len(pending) + 1):
        progress = False
        for k, v in list(pending.items()):
            if isinstance(v, str) and _is_yaml_collection(v):
                resolved[k] = v  # YAML, as `--set` gives a list or mapping: its "}}" are not escapes
            elif isinstance(v, str):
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


def _is_yaml_collection(text: str) -> bool:
    """`text` is a YAML flow list or mapping that refers to no var (`--set 'datasets={a: {b: 1}}'`):
    it is kept as written, so its closing "}}" stays YAML instead of becoming a literal brace."""
    t = text.strip()
    if not t.startswith(("{", "[")) or _VAR.search(t):
        return False
    try:
        return isinstance(yaml.safe_load(t), (list, dict))
    except yaml.YAMLError:
        return False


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
