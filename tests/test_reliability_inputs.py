"""Every bad value is a usage error before any work or any write, over every verb.

The matrix is generated from the CLI (the verbs and parameters `test_contracts_cli` finds), so a
new verb is covered by default. Each case gives one verb one bad value and expects exit 2, exactly
one line on stderr, no traceback, and the temporary tree exactly as it was. A case that has nothing
to aim at in a verb (no numeric flag, no output, ...) fails until the verb is listed for that case
in `NOT_APPLICABLE`, with the reason.
"""

from __future__ import annotations

import json
import os
import typing
from pathlib import Path

import pytest
from helpers import one_line_error
from test_contracts_cli import (
    VERBS,
    _argv,
    _base_type,
    _flag,
    _has,
    _input_path,
    _params,
)

FILE_INPUTS = {"history": ".yaml", "population": ".yaml", "input": ".jsonl", "file": ".yaml", "env": ".yaml"}
"""Input parameters that name a text file (YAML, JSONL), not an artifact directory, and its suffix."""
POSITIVE_FIRST = ("steps", "episodes", "particles", "max_steps", "max_epochs", "num_envs", "deploy", "seeds",
                  "max_new_tokens", "batch_rows", "width", "jobs", "patience", "rounds")
"""Integer flags for which 0 is wrong, in the order the zero case tries them."""

NUMBER_TEXT = {"ird-render": ("--weights", "speed={}"), "policy-rollout": ("--epsilon", "0,{}")}
"""Verbs whose numbers of interest are text flags: (flag, template of the bad value)."""
NO_INPUT = "reads no input path"
NO_NUMBER = "has no numeric flag"
NO_OUT = "writes no output file"
NOT_APPLICABLE: dict[str, dict[str, str]] = {
    "wrong_kind": {"info": NO_INPUT, "ird-experiment": NO_INPUT, "bench": NO_INPUT,
                   "inspect": "shows an artifact of any kind"},
    "corrupt_manifest": {"info": NO_INPUT, "ird-experiment": NO_INPUT, "bench": NO_INPUT},
    "manifest_types": {"info": NO_INPUT, "ird-experiment": NO_INPUT, "bench": NO_INPUT},
    "non_utf8": {"info": NO_INPUT, "ird-experiment": NO_INPUT, "bench": NO_INPUT},
    "nan": {"info": NO_NUMBER, "inspect": NO_NUMBER, "recipe show": NO_NUMBER, "reward-table": NO_NUMBER,
            "bench": NO_NUMBER, "palm-table": NO_NUMBER, "palm-plot": NO_NUMBER},
    "negative": {"info": NO_NUMBER, "inspect": NO_NUMBER, "recipe show": NO_NUMBER, "reward-table": NO_NUMBER,
                 "bench": NO_NUMBER, "palm-table": NO_NUMBER, "palm-plot": NO_NUMBER,
                 "ird-render": "its numbers are weights, which may be negative",
                 "cos-infer": "its only integer flag is --batch-rows (see zero)",
                 "cos-classify": "its only integer flag is --batch-rows (see zero)"},
    "zero": {"info": NO_NUMBER, "inspect": NO_NUMBER, "recipe show": NO_NUMBER, "reward-table": NO_NUMBER,
             "bench": NO_NUMBER, "ird-render": NO_NUMBER, "palm-table": NO_NUMBER, "palm-plot": NO_NUMBER},
    "readonly_out": {"info": NO_OUT, "inspect": NO_OUT, "recipe show": NO_OUT, "recipe run": NO_OUT,
                     "bench": NO_OUT},
    "out_is_input": {"info": NO_OUT, "inspect": NO_OUT, "recipe show": NO_OUT, "recipe run": NO_OUT,
                     "bench": NO_OUT, "ird-experiment": NO_INPUT,
                     "policy-train": "--init may be the --out (documented in-place continuation)"},
}
"""case -> verb -> why the case does not apply to the verb."""

CASES = ["missing", "wrong_kind", "corrupt_manifest", "manifest_types", "non_utf8", "nan", "inf", "negative",
         "zero", "seed_negative", "seed_too_big", "readonly_out", "out_is_input", "markdown_is_out",
         "non_utf8_config"]
NOT_APPLICABLE["inf"] = NOT_APPLICABLE["nan"]
NOT_APPLICABLE["missing"] = {v: NO_INPUT for v in ("info", "ird-experiment", "bench")}
NOT_APPLICABLE["missing"]["ird-serve"] = ("a missing --history file starts a new design (issue 31); a missing folder "
                                          "is exit 2 (tests/test_ird_serve.py, tests/test_contracts_cli.py)")
for _case in ("missing", "wrong_kind", "corrupt_manifest", "manifest_types", "non_utf8"):
    NOT_APPLICABLE[_case].update({"rigid-personalize": "its inputs are POPULATION#member specs (text), checked by "
                                                       "tests/test_rigid_cli.py",
                                  "rigid-compare": "its inputs are NAME=FRONTIER_DIR specs (text), checked by "
                                                   "tests/test_rigid_cli.py"})
NOT_APPLICABLE["out_is_input"].update({"rigid-personalize": "its inputs are POPULATION#member specs (text)",
                                       "rigid-compare": "its inputs are NAME=FRONTIER_DIR specs (text)"})
for _case in ("nan", "negative", "zero"):  # "inf" is the same dict as "nan"
    NOT_APPLICABLE[_case]["rigid-compare"] = NO_NUMBER


def _numeric(verb: str, kinds: tuple[type, ...]):
    hints = typing.get_type_hints(VERBS[verb].callback, include_extras=True)
    return [p for p in _params(verb) if p.name != "seed" and _base_type(hints.get(p.name)) in kinds
            and not getattr(p, "is_flag", False)]


def _fake_artifact(path: Path, manifest: bytes) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    (path / "manifest.json").write_bytes(manifest)
    return path


def _case_args(case: str, verb: str, tmp: Path, monkeypatch) -> list[str] | None:
    """The argv of one case, or None when the case has nothing to aim at in the verb."""
    inp = _input_path(verb)
    if case in ("missing", "wrong_kind", "corrupt_manifest", "manifest_types", "non_utf8"):
        if inp is None:
            return None
        target = tmp / ("bad-input" + FILE_INPUTS.get(inp.name, ""))
        if case == "wrong_kind":
            if inp.name in FILE_INPUTS:
                target.mkdir()  # a directory where a file belongs
            else:
                _fake_artifact(target, json.dumps({"kind": "no-such-kind", "schema": 1, "files": []}).encode())
        elif case == "corrupt_manifest":
            if inp.name in FILE_INPUTS:
                target.write_text("{unclosed: [")
            else:
                _fake_artifact(target, b'{"kind": "policy", "sch')
        elif case == "manifest_types":
            if inp.name in FILE_INPUTS:
                target.write_text("- just\n- a list\n")
            else:
                _fake_artifact(target, json.dumps({"kind": "policy", "schema": "abc", "meta": {}, "files": {}}).encode())
        elif case == "non_utf8":
            if inp.name in FILE_INPUTS:
                target.write_bytes(b"\xff\xfe\x00bad")
            else:
                _fake_artifact(target, b'{"kind": "\xff\xfe"}')
        return _argv(verb, tmp, **{inp.name: target})
    if case in ("nan", "inf"):
        if verb in NUMBER_TEXT:
            flag, template = NUMBER_TEXT[verb]
            return _argv(verb, tmp) + [flag, template.format(case)]
        params = _numeric(verb, (float,)) or _numeric(verb, (int,))
        return None if not params else _argv(verb, tmp) + [_flag(params[0]), case]
    if case == "negative":
        params = _numeric(verb, (int,))
        params = [p for p in params if p.name not in ("batch_rows",)]
        return None if not params else _argv(verb, tmp) + [_flag(params[0]), "-1"]
    if case == "zero":
        params = {p.name: p for p in _numeric(verb, (int,))}
        name = next((n for n in POSITIVE_FIRST if n in params), None)
        return None if name is None else _argv(verb, tmp) + [_flag(params[name]), "0"]
    if case in ("seed_negative", "seed_too_big"):
        if not _has(verb, "seed"):
            return "skip"
        return _argv(verb, tmp) + ["--seed", "-1" if case == "seed_negative" else str(2**32)]
    if case == "readonly_out":
        if not _has(verb, "out"):
            return None
        ro = tmp / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        if os.geteuid() == 0:  # root writes anywhere: have the check see the directory as read-only
            import hrirobust.cli._preflight as pre

            real = pre._writable
            monkeypatch.setattr(pre, "_writable", lambda p: real(p) and Path(p) != ro)
        return _argv(verb, tmp, out=ro / "x")
    if case == "out_is_input":
        if not _has(verb, "out") or inp is None:
            return None
        target = _fake_artifact(tmp / "in", json.dumps({"kind": "no-such-kind", "schema": 1, "files": []}).encode())
        if inp.name in FILE_INPUTS:
            target = tmp / "in.yaml"
            target.write_text("a: 1\n")
        return _argv(verb, tmp, **{inp.name: target, "out": target})
    if case == "markdown_is_out":
        if not (_has(verb, "markdown") and _has(verb, "out")):
            return "skip"
        return _argv(verb, tmp, out=tmp / "same.md", markdown=tmp / "same.md")
    if case == "non_utf8_config":
        if not _has(verb, "config"):
            return "skip"
        (tmp / "bad.yaml").write_bytes(b"lr: \xff\xfe\n")
        return _argv(verb, tmp) + ["--config", str(tmp / "bad.yaml")]
    raise AssertionError(case)


def _snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else "dir") for p in sorted(root.rglob("*"))}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("verb", list(VERBS))
def test_bad_input_is_one_line_and_touches_nothing(verb, case, cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if verb in NOT_APPLICABLE.get(case, {}):
        pytest.skip(NOT_APPLICABLE[case][verb])
    args = _case_args(case, verb, tmp_path, monkeypatch)
    if args == "skip":
        pytest.skip(f"{verb} has no flag for {case}")  # the flag itself is absent: nothing to test
    assert args is not None, f"{verb}: no target for case {case!r}; make it testable or list it in NOT_APPLICABLE"
    before = _snapshot(tmp_path)
    code, _, err = cli(*args)
    one_line_error(code, err)
    assert _snapshot(tmp_path) == before, "a refused command changed the tree"


def test_not_applicable_names_real_verbs_and_cases():
    for case, verbs in NOT_APPLICABLE.items():
        assert case in CASES
        assert set(verbs) <= set(VERBS), set(verbs) - set(VERBS)
