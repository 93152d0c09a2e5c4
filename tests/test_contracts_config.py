"""The config contract, over every verb with `--set` (found by walking the CLI).

DESIGN.md: every verb resolves one dataclass as defaults < presets < YAML file < `--set` < flags
actually given, and a flag's own default is None so that it never shadows the file or `--set`.
For every leaf key of each verb's config dataclass (found by running the verb with an unknown
`--set` key and noting the class `resolve_config` checks it against), `--set key=V` and a
`--config` file with `key: V` must reach the merged values that `resolve_config` builds the
config from, unless a flag for that key is given. A flag whose default is not None (such as
`--lambda 1.0` or `--videos/--no-videos` defaulting to true) fails here. A new verb or key is
covered without new test code.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import pytest
from test_contracts_cli import EXTRA, VERBS, _argv, _has, _params

from hrirobust.cli._preflight import FILE_SUFFIXES, OUTPUTS

SENTINEL = "zz-contract-value"
"""What every key is set to: the merged values are compared before any type check (an output
key gets the suffix its verb writes, which the preflight checks before the config is built)."""


def _sentinel(verb: str, key: str) -> str:
    if key in OUTPUTS:
        return SENTINEL + FILE_SUFFIXES.get(verb, {}).get(key, ("",))[0]
    return SENTINEL


class _Resolved(Exception):
    """Raised by the spy once the config's merged values are known, to stop the verb there."""


def _spy_build(record: list):
    import hrirobust.core.config as C

    real = C._build

    def build(cls, raw, prefix="", base=None):
        if not prefix and not record:
            record.append((cls, raw))
            raise _Resolved
        return real(cls, raw, prefix, base)

    return build


def _resolve(verb: str, tmp: Path, extra: list[str]) -> tuple[type, dict] | None:
    """(config class, merged raw values) of the verb's first `resolve_config`, or None."""
    import hrirobust.core.config as C
    from hrirobust.cli.main import run

    record: list = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(C, "_build", _spy_build(record))
        mp.chdir(tmp)
        run(_argv(verb, tmp) + extra)
    return record[0] if record else None


def config_fields(cls, prefix: str = ""):
    """(dotted key, type) of every leaf field of a config dataclass, sections flattened."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            yield from config_fields(tp, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", tp


def config_class(verb: str, tmp: Path):
    """The dataclass the verb resolves its config into, or None (no --set, or none resolved)."""
    found = _resolve(verb, tmp, []) if _has(verb, "sets") else None
    return found[0] if found else None


def _get(raw: dict, key: str):
    for part in key.split("."):
        if not isinstance(raw, dict) or part not in raw:
            return None
        raw = raw[part]
    return raw


def _cases() -> list[tuple[str, str]]:
    import tempfile

    out = []
    with tempfile.TemporaryDirectory() as t:
        for verb in VERBS:
            if not _has(verb, "sets"):
                continue
            found = _resolve(verb, Path(t), [])
            if found is None:
                continue
            given = {p.name for p in _params(verb) if p.required}  # flags the sample argv gives
            given |= {a[2:].replace("-", "_") for a in EXTRA.get(verb, []) if a.startswith("--")}
            out += [(verb, k) for k, _ in config_fields(found[0]) if k.rsplit(".", 1)[-1] not in given]
    return out


CASES = _cases()


def test_every_verb_with_set_resolves_a_config():
    verbs = {v for v, _ in CASES}
    assert {"policy-train", "rigid-adversary", "rigid-frontier", "palm-train", "cos-generate"} <= verbs, verbs


@pytest.mark.parametrize("verb,key", CASES, ids=[f"{v}:{k}" for v, k in CASES])
def test_set_and_config_reach_the_config(verb, key, tmp_path):
    value = _sentinel(verb, key)
    found = _resolve(verb, tmp_path, ["--set", f"{key}={value}"])
    assert found is not None, f"{verb} did not resolve its config"
    assert _get(found[1], key) == value, (
        f"{verb} --set {key}=V is shadowed (got {_get(found[1], key)!r}): a flag passes a default that is "
        "not None")
    conf = tmp_path / "c.yaml"
    head, *rest = key.split(".")
    body = f"{head}: {value}\n" if not rest else f"{head}:\n" + "".join(
        "  " * (i + 1) + f"{p}:" + (f" {value}\n" if i == len(rest) - 1 else "\n") for i, p in enumerate(rest))
    conf.write_text(body)
    found = _resolve(verb, tmp_path, ["--config", str(conf)])
    assert found is not None and _get(found[1], key) == value, f"{verb} --config {key}: V is shadowed (got {_get(found[1], key)!r})"
