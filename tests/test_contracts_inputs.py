"""Every input of every verb, flag or config key, refuses an artifact of the wrong kind and may not
be the verb's `--out`.

Generated from the CLI: the verbs and their path parameters come from `test_contracts_cli`; the
config keys a verb reads inputs from come from its config dataclass, found by running the verb
with an unknown `--set` key and noting the class `resolve_config` checks it against. A config
field is an input when it is typed as a path or named in `INPUT_KEYS`. A new verb, flag or config
input is covered without new test code; a case that cannot apply is listed in `NOT_APPLICABLE`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from helpers import one_line_error
from test_contracts_cli import VERBS, _argv, _has, _is_path, _params
from test_contracts_config import config_class, config_fields

import hrirobust

INPUT_KEYS = {"reward", "init", "population", "init_population", "model", "input", "heldout_from"}
"""Config fields typed as text that name an input (an artifact, a spec file or a model folder)."""
FILE_INPUTS = {"history": ".yaml", "population": ".yaml", "input": ".jsonl", "file": ".yaml", "env": ".yaml"}
"""Inputs that name a text file, not an artifact directory, and its suffix."""
NOT_INPUTS = {"out", "markdown", "video", "config"}
NOT_APPLICABLE: dict[tuple[str, str], str] = {
    ("inspect", "path"): "shows an artifact of any kind",
    ("policy-train", "init"): "--init may be the --out (documented in-place continuation)",
    ("human-cooptimize", "population"): "the population spec is a YAML file; the out check is the flag's",
    ("cos-generate", "model"): "a model folder that is not an hrirobust artifact (a transformers checkpoint)",
    ("cos-infer", "model"): "a model folder that is not an hrirobust artifact (a transformers checkpoint)",
    ("cos-classify", "model"): "a model folder that is not an hrirobust artifact (a transformers checkpoint)",
    ("cos-mcq", "model"): "a model folder that is not an hrirobust artifact (a transformers checkpoint)",
}
"""(verb, input) -> why the wrong-kind case does not apply (the out-is-input case still does)."""
NO_OUT_CASE = {("policy-train", "init"): "--init may be the --out (documented in-place continuation)"}


def _config_inputs(cls) -> list[str]:
    out = []
    for key, tp in config_fields(cls):
        if key.rsplit(".", 1)[-1] in NOT_INPUTS:
            continue
        if "Path" in str(tp) or key.rsplit(".", 1)[-1] in INPUT_KEYS:
            out.append(key)
    return out


def _cases() -> list[tuple[str, str, str]]:
    """(verb, "flag" or "set", parameter name or config key)."""
    import tempfile

    cases = []
    with tempfile.TemporaryDirectory() as t:
        for verb in VERBS:
            flags = [p.name for p in _params(verb) if p.name not in NOT_INPUTS and _is_path(verb, p)]
            cases += [(verb, "flag", n) for n in flags]
            cls = config_class(verb, Path(t))
            if cls is not None:
                cases += [(verb, "set", k) for k in _config_inputs(cls)]
    return cases


CASES = _cases()


def _fake(tmp: Path, name: str) -> Path:
    """An hrirobust artifact of a kind no verb reads (or a directory where a file belongs)."""
    target = tmp / ("wrong" + FILE_INPUTS.get(name.rsplit(".", 1)[-1], ""))
    target.mkdir()
    if target.suffix:
        return target
    (target / "manifest.json").write_text(json.dumps({"kind": "no-such-kind", "schema": 1, "files": [],
                                                      "hrirobust_version": hrirobust.__version__}))
    return target


def _args(verb: str, how: str, name: str, tmp: Path, value: Path, out: Path | None = None) -> list[str]:
    given = {name: value} if how == "flag" else {}
    if out is not None and _has(verb, "out"):
        given["out"] = out
    argv = _argv(verb, tmp, **given)
    if how == "set":
        argv += ["--set", f"{name}={value}"]
    if out is not None and not _has(verb, "out"):
        argv += ["--set", f"out={out}"]
    return argv


def _tree(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() if p.is_file() else "dir" for p in sorted(root.rglob("*"))}


def test_the_generated_cases_reach_config_inputs():
    found = {(v, n) for v, how, n in CASES if how == "set"}
    assert {("policy-train", "reward"), ("palm-train", "population"), ("human-cooptimize", "init_population"),
            ("cos-generate", "input"), ("cos-mcq", "input")} <= found, found


@pytest.mark.parametrize("verb,how,name", CASES, ids=[f"{v}-{h}-{n}" for v, h, n in CASES])
def test_an_input_of_the_wrong_kind_is_one_line(verb, how, name, cli, tmp_path, monkeypatch):
    if (verb, name) in NOT_APPLICABLE:
        pytest.skip(NOT_APPLICABLE[(verb, name)])
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HRIROBUST_NO_COMPILE", "1")
    argv = _args(verb, how, name, tmp_path, _fake(tmp_path, name))
    before = _tree(tmp_path)
    code, _, err = cli(*argv)
    one_line_error(code, err)
    assert _tree(tmp_path) == before, "a refused command changed the tree"


@pytest.mark.parametrize("verb,how,name", CASES, ids=[f"{v}-{h}-{n}" for v, h, n in CASES])
def test_an_input_is_never_the_out(verb, how, name, cli, tmp_path, monkeypatch):
    if (verb, name) in NO_OUT_CASE:
        pytest.skip(NO_OUT_CASE[(verb, name)])
    if not _has(verb, "out") and not (_has(verb, "sets") and how == "set"):
        pytest.skip(f"{verb} writes no --out")
    monkeypatch.chdir(tmp_path)
    value = _fake(tmp_path, name)
    if value.suffix:
        value.rmdir()
        value.write_text("a: 1\n" if value.suffix == ".yaml" else "{}\n")
    argv = _args(verb, how, name, tmp_path, value, out=value)
    before = _tree(tmp_path)
    code, _, err = cli(*argv)
    one_line_error(code, err)
    assert _tree(tmp_path) == before, "a refused command changed the tree"
    assert os.path.exists(value)
