"""A recipe owns only what it wrote, and `{var!q}` holds wherever it is written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from helpers import one_line_error

from hrirobust.core.errors import UsageError
from hrirobust.core.recipes import load_recipe, parse_recipe, read_lock, run_recipe, shell_contexts

ROOT = Path(__file__).resolve().parent.parent


def _recipe(workdir: Path, body: str) -> Path:
    f = workdir / "r.yaml"
    f.write_text(textwrap.dedent(body))
    return f


def _asides(root: Path) -> list[str]:
    return [p.name for p in root.rglob("*recipe-aside*")]


# --------------------------------------------------------------------------- the user's outs are refused

def test_a_users_file_inside_a_dir_out_is_refused_before_any_step_runs(workdir):
    (workdir / "data").mkdir()
    (workdir / "data/notes.txt").write_text("mine")
    f = _recipe(workdir, """
        steps:
          - {name: first, run: 'echo x > first.txt', outs: [first.txt]}
          - {name: s, run: 'mkdir -p data && echo x > data/out.txt', outs: [data], deps: [first]}
    """)
    with pytest.raises(UsageError, match=r"step 's' would replace 'data'.*--adopt"):
        run_recipe(load_recipe(f))
    assert (workdir / "data/notes.txt").read_text() == "mine"
    assert not (workdir / "first.txt").exists(), "no step ran"


def test_a_users_file_named_as_an_out_is_refused(workdir):
    (workdir / "notes.txt").write_text("mine")
    f = _recipe(workdir, "steps:\n  - {name: s, run: 'true', outs: [notes.txt]}\n")
    with pytest.raises(UsageError, match="'notes.txt', which exists but was not written by this recipe"):
        run_recipe(load_recipe(f))
    assert (workdir / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_failing_append_over_a_users_log_is_refused_and_adopting_it_keeps_the_original(workdir, jobs):
    (workdir / "log.txt").write_text("my log\n")
    f = _recipe(workdir, "steps:\n  - {name: s, run: 'echo appended >> log.txt; exit 3', outs: [log.txt]}\n")
    with pytest.raises(UsageError, match="log.txt"):
        run_recipe(load_recipe(f), jobs=jobs)
    assert (workdir / "log.txt").read_text() == "my log\n"
    [res] = run_recipe(load_recipe(f), adopt=True, jobs=jobs)
    assert res.status == "failed"
    assert (workdir / "log.txt").read_text() == "my log\n", "the original is put back"
    assert _asides(workdir) == []
    with pytest.raises(UsageError, match="log.txt"):  # still the user's: the step never succeeded
        run_recipe(load_recipe(f))


def test_a_symlink_named_as_an_out_is_refused(workdir):
    (workdir / "notes.txt").write_text("mine")
    (workdir / "link.txt").symlink_to("notes.txt")
    f = _recipe(workdir, "steps:\n  - {name: s, run: 'echo new > link.txt', outs: [link.txt]}\n")
    with pytest.raises(UsageError, match="link.txt"):
        run_recipe(load_recipe(f))
    assert os.readlink(workdir / "link.txt") == "notes.txt"
    assert (workdir / "notes.txt").read_text() == "mine"


def test_adopting_a_folder_puts_it_back_whole_when_the_step_fails(workdir):
    (workdir / "data").mkdir()
    (workdir / "data/notes.txt").write_text("mine")
    (workdir / "data/link").symlink_to("notes.txt")
    f = _recipe(workdir, "steps:\n  - {name: s, run: 'mkdir -p data && echo x > data/notes.txt; exit 1', outs: [data]}\n")
    [res] = run_recipe(load_recipe(f), adopt=True)
    assert res.status == "failed"
    assert (workdir / "data/notes.txt").read_text() == "mine"
    assert os.readlink(workdir / "data/link") == "notes.txt"
    assert _asides(workdir) == []


def test_an_adopted_out_becomes_the_recipes_once_its_step_succeeds(workdir):
    (workdir / "notes.txt").write_text("mine")
    f = _recipe(workdir, "steps:\n  - {name: s, run: 'echo new >> notes.txt', outs: [notes.txt]}\n")
    [res] = run_recipe(load_recipe(f), adopt=True)
    assert res.status == "ran"
    assert (workdir / "notes.txt").read_text() == "new\n", "the step started from nothing"
    assert _asides(workdir) == []
    assert [r.status for r in run_recipe(load_recipe(f))] == ["up to date"]
    assert [r.status for r in run_recipe(load_recipe(f), force=True)] == ["ran"], "no --adopt needed now"


def test_only_the_selected_steps_outs_are_checked(workdir):
    (workdir / "notes.txt").write_text("mine")
    f = _recipe(workdir, """
        steps:
          - {name: a, run: 'echo x > notes.txt', outs: [notes.txt]}
          - {name: b, run: 'echo y > b.txt', outs: [b.txt]}
    """)
    assert [r.status for r in run_recipe(load_recipe(f), only="b")] == ["ran"]
    assert (workdir / "notes.txt").read_text() == "mine"


def test_the_dry_run_refuses_too(workdir):
    (workdir / "notes.txt").write_text("mine")
    f = _recipe(workdir, "steps:\n  - {name: s, run: 'echo x > notes.txt', outs: [notes.txt]}\n")
    with pytest.raises(UsageError, match="--adopt"):
        run_recipe(load_recipe(f), dry_run=True)
    assert [r.status for r in run_recipe(load_recipe(f), dry_run=True, adopt=True)] == ["would run"]
    assert (workdir / "notes.txt").read_text() == "mine"


# --------------------------------------------------------------------------- the lock is written only over a lock

def test_a_lock_naming_a_users_file_is_refused(workdir):
    (workdir / "notes.txt").write_text("my notes")
    f = _recipe(workdir, "lock: notes.txt\nsteps:\n  - {name: s, run: 'echo x > out.txt', outs: [out.txt]}\n")
    with pytest.raises(UsageError, match="lock notes.txt exists and is not a hrirobust recipe lock"):
        run_recipe(load_recipe(f))
    assert (workdir / "notes.txt").read_text() == "my notes"
    assert not (workdir / "out.txt").exists()


@pytest.mark.parametrize("content", ['{"name": "web", "version": 2}', '{"version": 2, "steps": [], "x": 1}', "", "{"])
def test_a_lock_over_a_file_that_is_not_ours_is_refused(workdir, content):
    (workdir / "package.json").write_text(content)
    f = _recipe(workdir, "lock: package.json\nsteps:\n  - {name: s, run: 'echo x > out.txt', outs: [out.txt]}\n")
    with pytest.raises(UsageError, match="not a hrirobust recipe lock"):
        run_recipe(load_recipe(f))
    assert (workdir / "package.json").read_text() == content


def test_a_lock_naming_a_directory_is_refused_before_any_step_runs(workdir):
    (workdir / "locks").mkdir()
    f = _recipe(workdir, "lock: locks\nsteps:\n  - {name: s, run: 'echo x > out.txt', outs: [out.txt]}\n")
    with pytest.raises(UsageError, match="lock locks is a directory"):
        run_recipe(load_recipe(f))
    assert not (workdir / "out.txt").exists()


def test_a_lock_written_before_the_kind_mark_is_still_ours(workdir):
    f = _recipe(workdir, "steps:\n  - {name: s, run: 'echo x > out.txt', outs: [out.txt]}\n")
    run_recipe(load_recipe(f))
    lock = load_recipe(f).lock_path
    data = json.loads(lock.read_text())
    assert data["kind"] == "hrirobust-recipe-lock"
    lock.write_text(json.dumps({"version": data["version"], "steps": data["steps"]}))
    assert [r.status for r in run_recipe(load_recipe(f))] == ["up to date"]
    lock.write_text(json.dumps({"version": 1, "steps": data["steps"]}))  # an older version: re-run, still ours
    assert [r.status for r in run_recipe(load_recipe(f))] == ["ran"]
    assert set(read_lock(lock)) == {"s"}


# --------------------------------------------------------------------------- what the recipe wrote

def test_outs_the_recipe_wrote_keep_todays_behaviour(workdir):
    f = _recipe(workdir, """
        vars: {v: a, code: "0"}
        steps:
          - {name: s, run: 'echo {v} >> out.txt; exit {code}', outs: [out.txt]}
    """)
    assert [r.status for r in run_recipe(load_recipe(f))] == ["ran"]
    assert [r.status for r in run_recipe(load_recipe(f, {"v": "b"}))] == ["ran"]
    assert (workdir / "out.txt").read_text() == "b\n", "a rerun replaces its out"
    [res] = run_recipe(load_recipe(f, {"v": "c", "code": "3"}))
    assert res.status == "failed" and not (workdir / "out.txt").exists(), "a failed rerun removes its partial out"
    assert set(read_lock(load_recipe(f).lock_path)) == {"s"}, "and leaves its lock entry"
    assert [r.status for r in run_recipe(load_recipe(f, {"v": "d"}))] == ["ran"], "still the recipe's"


def test_a_first_run_that_fails_leaves_no_lock(workdir):
    f = _recipe(workdir, "steps:\n  - {name: s, run: 'echo x > out.txt; exit 1', outs: [out.txt]}\n")
    [res] = run_recipe(load_recipe(f))
    assert res.status == "failed"
    assert sorted(p.name for p in workdir.iterdir()) == ["r.yaml"]


def test_what_a_killed_run_left_is_still_the_recipes(workdir):
    _recipe(workdir, """
        vars: {wait: "60"}
        steps:
          - name: slow
            run: echo $$ > ../step.pid && echo line >> slow.txt && sleep {wait}
            outs: [slow.txt]
    """)
    code = "from hrirobust.core.recipes import load_recipe, run_recipe; run_recipe(load_recipe('r.yaml'))"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pid_file = workdir.parent / "step.pid"
    try:
        deadline = time.monotonic() + 60
        while not ((workdir / "slow.txt").exists() and pid_file.exists()) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert (workdir / "slow.txt").exists(), "the step never started"
    finally:
        proc.kill()  # SIGKILL: the runner cannot clean up
        proc.wait()
        if pid_file.exists():
            with __import__("contextlib").suppress(ProcessLookupError):
                os.killpg(int(pid_file.read_text()), signal.SIGKILL)
    [res] = run_recipe(load_recipe("r.yaml", {"wait": "0"}))
    assert res.status == "ran", "the out it claimed is the recipe's: no --adopt needed"
    assert (workdir / "slow.txt").read_text() == "line\n", "and it was cleared before the step"


# --------------------------------------------------------------------------- through the CLI

def test_cli_refusal_is_one_line_naming_the_out_and_adopt(workdir, cli):
    (workdir / "notes.txt").write_text("mine")
    _recipe(workdir, "steps:\n  - {name: s, run: 'echo new > notes.txt', outs: [notes.txt]}\n")
    code, _, err = cli("recipe", "run", "r.yaml")
    line = one_line_error(code, err)
    assert "notes.txt" in line and "--adopt" in line
    assert (workdir / "notes.txt").read_text() == "mine"
    code, _, err = cli("recipe", "run", "r.yaml", "--adopt")
    assert code == 0, err
    assert (workdir / "notes.txt").read_text() == "new\n"


# --------------------------------------------------------------------------- quoting

PWN = "vars: {msg: hi}\nsteps:\n  - name: greet\n    run: 'echo \"{msg!q}\" > f.txt'\n    outs: [f.txt]\n"


def test_q_inside_double_quotes_is_refused_and_never_runs_the_substitution(workdir, cli):
    (workdir / "r.yaml").write_text(PWN)
    code, _, err = cli("recipe", "run", "r.yaml", "--set", "msg=$(touch PWNED)")
    line = one_line_error(code, err)
    assert "step 'greet'" in line and "inside double quotes" in line and "echo {msg!q}" in line
    assert not (workdir / "PWNED").exists() and not (workdir / "f.txt").exists()
    with pytest.raises(UsageError, match="inside double quotes"):
        load_recipe("r.yaml")  # refused for any value, at parse time


NASTY = ["$(touch PWNED)", "`touch PWNED`", "'; touch PWNED; '", '"; touch PWNED; "', "x\ntouch PWNED #",
         "a'b\"c$d\\e", "${x:-$(touch PWNED)}", "*", "-n", "", " two  words ", "#c", "\\"]


@pytest.mark.parametrize("template", ["printf %s {v!q}", "printf %s pre{v!q}post", 'printf %s "$(printf %s {v!q})"',
                                      "x={v!q}; printf %s \"$x\"", "( printf %s {v!q} )"])
def test_q_as_a_bare_word_is_one_literal_word_whatever_it_holds(workdir, template):
    for value in NASTY:
        r = parse_recipe(f"vars: {{v: x}}\nsteps:\n  - name: s\n    run: {json.dumps(template)}\n", "r.yaml", {"v": value})
        out = subprocess.run(r.steps[0].run, shell=True, executable="/bin/bash", capture_output=True, text=True)
        expected = value if "pre" not in template else f"pre{value}post"
        assert out.stdout == expected, (template, value, out.stderr)
        assert not (workdir / "PWNED").exists(), (template, value)


@pytest.mark.parametrize("run, context", [
    ("echo '{v!q}'", "inside single quotes"),
    ('echo "{v!q}"', "inside double quotes"),
    ('echo "$(echo "{v!q}")"', "inside double quotes"),
    ("echo $'{v!q}'", "inside $'...' quotes"),
    ("echo `echo {v!q}`", "inside backquotes"),
    ("echo x # {v!q}", "in a comment"),
    ("cat <<EOF\n{v!q}\nEOF", "in a here-document"),
    ("echo $(( {v!q} + 1 ))", "inside an arithmetic expression"),
    ("echo \\{v!q}", "right after a backslash"),
])
def test_q_where_its_quotes_do_not_hold_is_refused(run, context):
    with pytest.raises(UsageError, match=rf"step 's': \{{v!q\}} is {__import__('re').escape(context)}"):
        parse_recipe(f"vars: {{v: x}}\nsteps:\n  - name: s\n    run: {json.dumps(run)}\n", "r.yaml")


def test_plain_and_deps_outs_contexts_are_unchanged():
    r = parse_recipe("vars: {v: \"a b\"}\nsteps:\n  - name: s\n    run: echo \"{v}\" '{v}' {v!q}\n"
                     "    outs: ['{v!q}/f']\n", "r.yaml")
    assert r.steps[0].run == "echo \"a b\" 'a b' 'a b'" and r.steps[0].outs == ("a b/f",)


def test_q_through_another_var_follows_the_rule_where_that_var_is_used():
    body = "vars: {{v: x, arg: '--name {{v!q}}'}}\nsteps:\n  - name: s\n    run: {run}\n"
    assert parse_recipe(body.format(run="echo {arg}"), "r.yaml").steps[0].run == "echo --name x"
    with pytest.raises(UsageError, match=r"\{v!q\} \(through var 'arg'\) is inside double quotes"):
        parse_recipe(body.format(run="'echo \"{arg}\"'"), "r.yaml")


def test_a_plain_value_that_opens_a_quote_is_seen():
    with pytest.raises(UsageError, match="inside double quotes"):
        parse_recipe("vars: {v: x, q: '\"'}\nsteps:\n  - name: s\n    run: echo {q}{v!q}{q}\n", "r.yaml")


def test_shell_contexts_follow_nesting():
    cmd = 'a "$(b \'c\' d)" e # f'
    at = {k: cmd.index(k) for k in "abcdef"}
    assert shell_contexts(cmd, set(at.values())) == {
        at["a"]: "", at["b"]: "", at["c"]: "inside single quotes", at["d"]: "", at["e"]: "", at["f"]: "in a comment"}


def test_every_shipped_recipe_still_parses():
    for f in sorted((ROOT / "recipes").glob("*.yaml")):
        assert load_recipe(f).steps, f
