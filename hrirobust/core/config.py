"""Verb configs: a frozen dataclass per verb, resolved as defaults < presets < YAML < --set < flags.

A field whose type is itself a dataclass is a nested section: YAML gives it as a mapping
(`kl: {lr: 1e-3}`), `--set` and flags with a dotted key (`--set kl.lr=1e-3`). Unknown keys and
values of the wrong type are `UsageError`s that name the (dotted) key, so a typo in a YAML file or
a `--set` never silently falls back to a default. Numbers must be finite. Range checks belong in
each dataclass's `__post_init__`, raising `UsageError` (see `check_positive`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from hrirobust.core.errors import UsageError

T = TypeVar("T")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _coerce(key: str, value: Any, tp: Any) -> Any:
    """Check and convert `value` to the annotated type `tp`; raise a UsageError naming `key`."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(key, value, a)
            except UsageError:
                pass
        raise UsageError(f"config key '{key}': {value!r} is not a {_type_name(tp)}")
    if origin is typing.Literal:
        if value in args:
            return value
        raise UsageError(
            f"config key '{key}': {value!r} is not one of {', '.join(repr(a) for a in args)}"
        )
    if origin in (tuple, list):
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()] if value.strip() else []
        if not isinstance(value, (list, tuple)):
            value = [value]
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(key, v, args[0]) for v in value)
        if origin is tuple and args:
            if len(value) != len(args):
                raise UsageError(f"config key '{key}': expected {len(args)} values, got {len(value)}")
            return tuple(_coerce(key, v, a) for v, a in zip(value, args))
        inner = args[0] if args else Any
        out = [_coerce(key, v, inner) for v in value]
        return tuple(out) if origin is tuple else out
    if origin in (dict, Mapping) or tp is dict:
        if not isinstance(value, Mapping):
            raise UsageError(f"config key '{key}': expected a mapping, got {value!r}")
        return dict(value)
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "yes", "1", "on", "false", "no", "0", "off"):
            return value.lower() in ("true", "yes", "1", "on")
        raise UsageError(f"config key '{key}': expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, bool):
            raise UsageError(f"config key '{key}': expected an integer, got {value!r}")
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, str):
            try:
                f = float(value)
                return int(f) if math.isfinite(f) and f.is_integer() else int(value)
            except ValueError:
                pass
        raise UsageError(f"config key '{key}': expected an integer, got {value!r}")
    if tp is float:
        if isinstance(value, bool):
            raise UsageError(f"config key '{key}': expected a number, got {value!r}")
        out = None
        if isinstance(value, (int, float)):
            out = float(value)
        elif isinstance(value, str):
            try:
                out = float(value)
            except ValueError:
                pass
        if out is None:
            raise UsageError(f"config key '{key}': expected a number, got {value!r}")
        if not math.isfinite(out):
            raise UsageError(f"config key '{key}': {value!r} is not a finite number")
        return out
    if tp is str:
        if isinstance(value, (str, int, float)) and not isinstance(value, bool):
            return str(value)
        raise UsageError(f"config key '{key}': expected a string, got {value!r}")
    if tp is Path:
        if isinstance(value, (str, os.PathLike)):
            return Path(value)
        raise UsageError(f"config key '{key}': expected a path, got {value!r}")
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise UsageError(f"config key '{key}': {value!r} is not a {_type_name(tp)}")


def parse_sets(sets: Iterable[str], raw: bool = False) -> dict[str, Any]:
    """`--set key=value` pairs; values are parsed as YAML scalars (`3`, `1e-3`, `true`, `[1,2]`),
    or kept as strings with `raw` (recipe vars, which are substituted into shell text)."""
    out: dict[str, Any] = {}
    for item in sets or ():
        if "=" not in item:
            raise UsageError(f"--set {item!r} is not of the form key=value")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise UsageError(f"--set {item!r} has an empty key")
        if raw:
            out[key] = value
            continue
        try:
            out[key] = yaml.safe_load(value) if value.strip() else ""
        except yaml.YAMLError:
            out[key] = value
    return out


ALIAS_LIMIT = 10_000
"""A YAML document may expand (through anchors and aliases) to at most this many nodes, or ten
times its own node count where that is more; an "alias bomb" beyond it is refused at parse."""


class _StrictLoader(yaml.SafeLoader):
    """`yaml.SafeLoader` that refuses duplicate mapping keys and documents whose aliases expand
    far beyond their size (a few KB naming thousands of designs)."""

    def construct_mapping(self, node, deep=False):  # noqa: D102
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, Any] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:  # unhashable key: SafeLoader reports it below
                    continue
                if first is not None:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} (first on line {first.line + 1})",
                        key_node.start_mark)
                seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep=deep)


def _expanded_size(node: Any, own: set[int], memo: dict[int, int]) -> int:
    """Nodes of `node` counted as if every alias were copied out (memoised per node)."""
    stack = [(node, False)]
    while stack:
        n, done = stack.pop()
        if id(n) in memo:
            continue
        own.add(id(n))
        kids = ([c for pair in n.value for c in pair] if isinstance(n, yaml.MappingNode)
                else list(n.value) if isinstance(n, yaml.SequenceNode) else [])
        if done:
            memo[id(n)] = 1 + sum(memo[id(c)] for c in kids)
        else:
            stack.append((n, True))
            stack.extend((c, False) for c in kids if id(c) not in memo)
    return memo[id(node)]


def load_yaml_text(text: str, where: str = "<yaml>") -> Any:
    """The one YAML document of `text`, parsed safely: duplicate keys and alias bombs are
    `yaml.YAMLError`s (callers turn them into one-line errors naming the file and line)."""
    loader = _StrictLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        own: set[int] = set()
        expanded = _expanded_size(node, own, {})
        if expanded > max(ALIAS_LIMIT, 10 * len(own)):
            raise yaml.YAMLError(f"{where}: its anchors and aliases expand {len(own)} nodes to {expanded}; "
                                 f"write the values out (at most {ALIAS_LIMIT} after expansion)")
        return loader.construct_document(node)
    finally:
        loader.dispose()


def read_yaml(path: str | os.PathLike, what: str, hint: str = "") -> Any:
    """The YAML document of a user's file; a missing file, non-UTF-8 text or invalid YAML is a
    UsageError naming `what` (the flag) and the line. `hint` is added to the missing-file error."""
    p = Path(path)
    if not str(path) or not p.is_file():
        raise UsageError(f"{what} {p} does not exist" + (f"; {hint}" if hint else ""))
    try:
        return load_yaml_text(p.read_text(encoding="utf-8"), f"{what} {p}")
    except UnicodeDecodeError as e:
        raise UsageError(f"{what} {p} is not UTF-8 text (byte {e.start}); save it as UTF-8") from e
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise UsageError(f"{what} {p}{where}: invalid YAML ({problem})") from e


def read_yaml_config(path: str | os.PathLike) -> dict[str, Any]:
    p = Path(path)
    data = read_yaml(p, "--config")
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UsageError(f"--config {p} must be a mapping of config keys, got {type(data).__name__}")
    return data


def _is_section(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _merge(into: dict[str, Any], cls: type, layer: Mapping[str, Any], source: str, prefix: str = "") -> None:
    """Fold one layer (possibly nested, possibly with dotted keys) into the raw values `into`,
    checking every key against `cls`'s fields (and its sections' fields)."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key, value in layer.items():
        if not isinstance(key, str):
            raise UsageError(f"config key {prefix}{key!r} (from {source}) is not a string")
        head, _, rest = key.partition(".")
        norm = head.strip().replace("-", "_")
        if norm not in names:
            known = ", ".join(prefix + n for n in sorted(names))
            raise UsageError(f"unknown config key '{prefix}{key}' (from {source}); known keys: {known}")
        tp = hints[norm]
        if _is_section(tp):
            sub = into.setdefault(norm, {})
            if not isinstance(sub, dict):  # a section given whole (a dataclass) earlier
                sub = into[norm] = dataclasses.asdict(sub)
            if rest:
                _merge(sub, tp, {rest: value}, source, f"{prefix}{norm}.")
            elif dataclasses.is_dataclass(value) and not isinstance(value, type):
                into[norm] = value
            elif isinstance(value, Mapping):
                _merge(sub, tp, value, source, f"{prefix}{norm}.")
            else:
                raise UsageError(f"config key '{prefix}{norm}' is a section: give a mapping or "
                                 f"'{prefix}{norm}.KEY=VALUE', not {value!r}")
        elif rest:
            raise UsageError(f"config key '{prefix}{key}' (from {source}): '{prefix}{norm}' has no sub-keys")
        else:
            into[norm] = value


def _field_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _build(cls: type[T], raw: Mapping[str, Any], prefix: str = "", base: Any = None) -> T:
    """`cls` from raw values; a section starts from its field's default (e.g. a parent's own
    PPO defaults), so setting one key of it keeps the rest."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for name, value in raw.items():
        tp = hints[name]
        if _is_section(tp):
            default = getattr(base, name) if base is not None else _field_default(fields[name])
            kwargs[name] = value if isinstance(value, tp) else _build(tp, value, f"{prefix}{name}.", default)
        else:
            kwargs[name] = _coerce(prefix + name, value, tp)
            if name == "seed" or name.endswith("_seed"):
                check_seed(kwargs[name], prefix + name)
            check_bounds(name, kwargs[name], f"config key '{prefix}{name}' =")
    try:
        return dataclasses.replace(base, **kwargs) if base is not None else cls(**kwargs)
    except TypeError as e:
        raise UsageError(f"config: {e}") from e


def config_from_dict(cls: type[T], data: Mapping[str, Any], source: str = "config") -> T:
    """Rebuild a config from `dataclasses.asdict` output (a manifest, a job for a worker),
    with the same key and type checks as `resolve_config`."""
    raw: dict[str, Any] = {}
    _merge(raw, cls, data, source)
    return _build(cls, raw)


def resolve_config(
    cls: type[T],
    config_file: str | os.PathLike | None = None,
    sets: Iterable[str] = (),
    *,
    presets: Mapping[str, Any] | None = None,
    aliases: Mapping[str, str] | None = None,
    **flags: Any,
) -> T:
    """Build `cls` from its defaults, presets, a YAML file, `--set` pairs and flags (in that order).

    Args:
        cls: a (frozen) dataclass; fields typed with a dataclass are nested sections.
        config_file: a YAML mapping of keys (nested mappings for sections).
        sets: `key=value` strings; `section.key=value` reaches into a section.
        presets: a mapping applied above the defaults and below the file (e.g. per-env
            hyperparameters).
        aliases: deprecated keys and the (dotted) keys they stand for now, e.g. `{"lr": "ppo.lr"}`:
            a file or `--set` key that is one is read as its new key, with a `FutureWarning`
            naming both (flags are the caller's and are not aliased).
        flags: CLI flags; None means "not given". A key may be dotted via `**{"kl.lr": x}`.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls} is not a dataclass")
    layers: list[tuple[str, Mapping[str, Any]]] = []
    if presets:
        layers.append(("presets", presets))
    if config_file is not None:
        layers.append((f"--config {config_file}", read_yaml_config(config_file)))
    layers.append(("--set", parse_sets(sets)))
    layers.append(("flags", {k: v for k, v in flags.items() if v is not None}))
    raw: dict[str, Any] = {}
    for source, layer in layers:
        if aliases and source != "flags":
            layer = _unalias(layer, aliases, source)
        _merge(raw, cls, layer, source)
    return _build(cls, raw)


def _unalias(layer: Mapping[str, Any], aliases: Mapping[str, str], source: str) -> dict[str, Any]:
    """`layer` with its deprecated top-level keys (see `resolve_config`) renamed, nesting a
    dotted new key (`ppo.lr`) into its section."""
    out: dict[str, Any] = {}
    for key, value in layer.items():
        head, dot, rest = str(key).partition(".")
        new = aliases.get(head.strip().replace("-", "_"))
        if new is None:
            out[key] = value
            continue
        warnings.warn(f"config key '{head}' (from {source}) is deprecated: use '{new}'", FutureWarning, stacklevel=3)
        out[new + dot + rest] = value
    return out


SEED_LIMIT = 2**32

COUNT_LIMITS: dict[str, int] = {
    "steps": 10**10, "total_steps": 10**10, "expert_steps": 10**10, "num_envs": 16384, "n_steps": 10**6,
    "episodes": 10**6, "eval_episodes": 10**6, "max_steps": 10**6, "size": 10**7, "candidates": 100_000,
    "particles": 10**6, "width": 8192, "height": 8192, "rounds": 10_000, "seeds": 10_000, "per_round": 10_000,
    "iterations": 10**6, "max_epochs": 10**6, "epochs": 10**5, "max_new_tokens": 100_000,
    "batch_rows": 10**6, "jobs": 1024, "batch_members": 100_000, "new": 10**6, "deploy": 10_000, "minibatch_size": 10**8,
}
"""The largest value a count or size of this name may take, flag or config key alike: far above
any real run (the thesis' largest budgets are ~4M steps, 500 particles, 64 candidates), low
enough that an absurd value (`--episodes 2**70`, `--width 65536`) is refused up front instead of
hanging or running out of memory."""
LR_LIMIT = 10.0
"""Learning rates (`lr`, `*_lr`) are at most this (Adam steps of that size only make NaN); the
lower bound is each config's own check."""


def preset(registry: Mapping[str, Mapping[str, Any]], name: str | None, what: str,
           hint: str = "") -> dict[str, Any] | None:
    """The one form of every named preset in hrirobust: a registry maps a name to the settings
    it overrides (a partial mapping, applied over the defaults: `resolve_config(presets=...)`, a
    task's reward weights, a teacher's parameters). Returns a deep copy of preset `name` (None
    for None); an unknown name is a one-line UsageError naming `what` and the choices."""
    import copy

    if name is None:
        return None
    if name not in registry:
        raise UsageError(f"{what} {name!r} is not one of {', '.join(registry)}{hint}")
    return copy.deepcopy(dict(registry[name]))


def check_bounds(name: str, value: Any, what: str) -> None:
    """A UsageError when a count named `name` exceeds `COUNT_LIMITS` or a learning rate is out
    of [0, LR_LIMIT]; `what` names it in the message (a flag or a config key)."""
    base = name.rsplit(".", 1)[-1]
    for x in value if isinstance(value, (list, tuple)) else (value,):
        if isinstance(x, str) and x.strip().isdigit():
            x = int(x)  # a size given as text ("S", "L" or a number)
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            continue
        limit = COUNT_LIMITS.get(base)
        if limit is not None and x > limit:
            raise UsageError(f"{what} {x}: at most {limit:,} (a larger value would not finish on any machine)")
        if (base == "lr" or base.endswith("_lr")) and x > LR_LIMIT:
            raise UsageError(f"{what} {x}: a learning rate is at most {LR_LIMIT:g}")


def check_seed(value: Any, key: str = "seed") -> None:
    """Seeds are integers in [0, 2**32) for every verb (numpy's and torch's common range)."""
    if isinstance(value, int) and not isinstance(value, bool) and not 0 <= value < SEED_LIMIT:
        raise UsageError(f"config key '{key}' = {value}: a seed is an integer from 0 to 2**32-1")


def check_positive(cfg: Any, *keys: str, allow_zero: bool = False) -> None:
    """Raise a UsageError naming the first of `keys` of `cfg` that is not > 0 (or >= 0)."""
    for k in keys:
        v = getattr(cfg, k)
        if v is None:
            continue
        vals = v if isinstance(v, (tuple, list)) else (v,)
        for x in vals:
            if x < 0 or (x == 0 and not allow_zero):
                need = "at least 0" if allow_zero else "positive"
                raise UsageError(f"config key '{k}' = {v!r} must be {need}")
