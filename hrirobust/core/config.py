"""Verb configs: a frozen dataclass per verb, resolved as defaults < YAML file < --set < flags.

Unknown keys and values of the wrong type are `UsageError`s that name the key, so a typo in a
YAML file or a `--set` never silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
import os
import types
import typing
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
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(key, value, a)
            except UsageError as e:
                errors.append(str(e))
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
                return int(float(value)) if float(value).is_integer() else int(value)
            except ValueError:
                pass
        raise UsageError(f"config key '{key}': expected an integer, got {value!r}")
    if tp is float:
        if isinstance(value, bool):
            raise UsageError(f"config key '{key}': expected a number, got {value!r}")
        if isinstance(value, (int, float)):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise UsageError(f"config key '{key}': expected a number, got {value!r}")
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


def read_yaml_config(path: str | os.PathLike) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"--config {p} does not exist")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise UsageError(f"--config {p}{where}: invalid YAML ({getattr(e, 'problem', e)})") from e
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UsageError(f"--config {p} must be a mapping of config keys, got {type(data).__name__}")
    return data


def resolve_config(
    cls: type[T],
    config_file: str | os.PathLike | None = None,
    sets: Iterable[str] = (),
    **flags: Any,
) -> T:
    """Build `cls` from its defaults, a YAML file, `--set` pairs and flags (in that order).

    Flags whose value is None were not given and do not override anything.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls} is not a dataclass")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    layers: list[tuple[str, Mapping[str, Any]]] = []
    if config_file is not None:
        layers.append((f"--config {config_file}", read_yaml_config(config_file)))
    layers.append(("--set", parse_sets(sets)))
    layers.append(("flags", {k: v for k, v in flags.items() if v is not None}))
    for source, layer in layers:
        for key, value in layer.items():
            norm = key.replace("-", "_")
            if norm not in fields:
                known = ", ".join(sorted(fields))
                raise UsageError(f"unknown config key '{key}' (from {source}); known keys: {known}")
            values[norm] = _coerce(norm, value, hints[norm])
    try:
        return cls(**values)
    except TypeError as e:
        raise UsageError(f"config: {e}") from e
