import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from helpers import one_line_error

from hrirobust.core.artifacts import write_artifact


def test_version(cli):
    import hrirobust

    code, out, _ = cli("--version")
    assert code == 0 and out.strip() == f"hrirobust {hrirobust.__version__}"


def test_info_json(cli):
    code, out, _ = cli("info", "--format", "json")
    info = json.loads(out)
    assert code == 0
    for key in ("torch", "mujoco", "gymnasium", "transformers", "torch_threads",
                "default_llm_installed", "ray_importable"):
        assert key in info
    assert info["torch_threads"] >= 1


def test_bad_format(cli):
    code, _, err = cli("info", "--format", "xml")
    one_line_error(code, err, "--format 'xml'")


def test_unknown_option_is_one_line(cli):
    code, _, err = cli("info", "--bogus")
    one_line_error(code, err, "No such option: --bogus")


def test_recipe_no_such_file(cli):
    code, _, err = cli("recipe", "run", "no-such-file.yaml")
    one_line_error(code, err, "no-such-file.yaml does not exist")


def test_recipe_cycle(cli, tmp_path):
    f = tmp_path / "cyc.yaml"
    f.write_text("steps:\n  - {name: a, run: echo, deps: [b]}\n  - {name: b, run: echo, deps: [a]}\n")
    code, _, err = cli("recipe", "run", f)
    one_line_error(code, err, "cycle: a -> b -> a")


def test_inspect_wrong_kind(cli, tmp_path):
    with write_artifact(tmp_path / "t", "trajectories") as w:
        w.save_npz({"x": np.zeros(1)}, "x.npz")
    code, _, err = cli("inspect", tmp_path / "t", "--kind", "policy")
    one_line_error(code, err, "is a 'trajectories' artifact, expected 'policy'")
    code, out, _ = cli("inspect", tmp_path / "t", "--format", "json")
    assert code == 0 and json.loads(out)["kind"] == "trajectories"


def test_internal_error_exits_1(cli, monkeypatch):
    import hrirobust.cli.info as info

    def boom():
        raise RuntimeError("kaput")

    monkeypatch.setattr(info, "collect_info", boom)
    code, _, err = cli("info")
    assert code == 1
    one_line_error(None, err, "internal error: RuntimeError: kaput")
    monkeypatch.setenv("HRIROBUST_DEBUG", "1")
    code, _, err = cli("info")
    assert code == 1 and "Traceback" in err


def test_recipe_acceptance_through_cli(cli, tmp_path, monkeypatch):
    """Three steps, one failing on purpose; after the fix only it and its dependent run."""
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "three.yaml"
    f.write_text(textwrap.dedent("""
        vars: {ok: "no"}
        steps:
          - name: one
            run: echo 1 > one.txt
            outs: [one.txt]
          - name: two
            run: test {ok} = yes && echo 2 > two.txt
            deps: [one.txt]
            outs: [two.txt]
          - name: three
            run: cat one.txt two.txt > three.txt
            deps: [one.txt, two.txt]
            outs: [three.txt]
    """))
    code, out, err = cli("recipe", "run", f, "--format", "json")
    assert code == 1
    assert {r["step"]: r["status"] for r in json.loads(out)} == {
        "one": "ran", "two": "failed", "three": "blocked"}
    code, out, _ = cli("recipe", "show", f, "--format", "json", "--set", "ok=yes")
    assert {r["step"]: r["status"].split(" (")[0] for r in json.loads(out)} == {
        "one": "up to date", "two": "stale", "three": "stale"}
    code, out, _ = cli("recipe", "run", f, "--set", "ok=yes", "--format", "json")
    assert code == 0
    assert {r["step"]: r["status"] for r in json.loads(out)} == {
        "one": "up to date", "two": "ran", "three": "ran"}


def test_recipe_log_shows_brackets_in_commands_as_written(cli, tmp_path, monkeypatch):
    """The human log prints each step's command literally: YAML lists such as [q1, q2] are not
    taken for rich markup and dropped."""
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "r.yaml"
    f.write_text(textwrap.dedent("""
        steps:
          - name: s
            run: >-
              printf '%s\\n' 'regions: [q1, q2]' > o.txt
            outs: [o.txt]
    """))
    code, _, err = cli("recipe", "run", f)
    assert code == 0, err
    assert "regions: [q1, q2]" in err
    assert (tmp_path / "o.txt").read_text() == "regions: [q1, q2]\n"


def test_console_script_exit_code(tmp_path):
    """The installed entry point (not just the in-process runner) exits 2 on bad input."""
    proc = subprocess.run([sys.executable, "-m", "hrirobust.cli.main", "recipe", "run", str(tmp_path / "x.yaml")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    one_line_error(None, proc.stderr, "does not exist")


@pytest.mark.parametrize("argv", [["--help"], ["recipe", "--help"], ["recipe", "run", "--help"]])
def test_help(cli, argv):
    code, out, _ = cli(*argv)
    assert code == 0 and "Usage" in out
