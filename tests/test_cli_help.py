"""`hrirobust --help` groups the verbs by system and fits 80 columns; progress reaches logs."""

from __future__ import annotations

import io
import json

import typer

from hrirobust.cli.main import PANELS, build_app
from hrirobust.cli.output import LineReporter


def _help(cli, monkeypatch, *args: str) -> str:
    monkeypatch.setenv("COLUMNS", "80")
    code, out, err = cli(*args, "--help")
    assert code == 0, err
    return out


def test_every_verb_sits_in_a_known_panel():
    root = typer.main.get_command(build_app())
    missing = {n: getattr(c, "rich_help_panel", None) for n, c in root.commands.items()
               if getattr(c, "rich_help_panel", None) not in PANELS}
    assert not missing, f"verbs without a panel of {PANELS}: {missing}"


def test_help_lists_panels_in_the_readme_order_without_cut_summaries(cli, monkeypatch):
    out = _help(cli, monkeypatch)
    headings = [line[:-1] for line in out.splitlines() if line.endswith(":") and not line.startswith(" ")]
    assert [h for h in headings if h in PANELS] == list(PANELS)
    assert "Commands:" not in out  # nothing left outside a panel
    assert all(len(line) <= 80 for line in out.splitlines()), out
    # a summary is its own phrase: never cut with "...", nor at an abbreviation ("thesis Fig.")
    rows = [line.split(None, 1) for line in out[out.index("RL engine:"):].splitlines() if line.startswith("  ")]
    assert len(rows) >= 30 and all(not text.endswith(("...", "Fig.", "Alg.", "eq.")) for _, text in rows), rows
    assert out.index("policy-train") < out.index("prefs-generate") < out.index("ird-propose") \
        < out.index("human-cooptimize") < out.index("palm-train") < out.index("rigid-naturalness") \
        < out.index("cos-generate") < out.index("bench")


def test_group_help_fits_too(cli, monkeypatch):
    out = _help(cli, monkeypatch, "recipe")
    assert "run " in out and "show " in out and not out.rstrip().endswith("...")


def test_line_reporter_is_quiet_at_first_then_rate_limited():
    now = [0.0]
    stream = io.StringIO()
    rep = LineReporter(every=10, stream=stream, clock=lambda: now[0])
    with rep.task("ppo", total=100) as t:
        for _ in range(10):  # 10 advances, 4 s apart: lines at 12 s, 24 s, 36 s
            now[0] += 4
            t.advance(10, ret=1.5)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 4, lines
    assert lines[0] == "hrirobust: ppo: 30/100 (30%), 12s elapsed, about 28s left, ret=1.5"
    assert lines[-1] == "hrirobust: ppo: 100/100 (100%), 40s elapsed, done, ret=1.5"

    short = io.StringIO()
    quick = LineReporter(every=10, stream=short, clock=lambda: now[0])
    with quick.task("rollouts", total=2) as t:
        t.advance(2)
    assert short.getvalue() == ""  # a short task prints nothing, so an error stays one line


def test_json_output_keeps_stdout_one_document_and_progress_on_stderr(cli, tmp_path, monkeypatch):
    monkeypatch.setenv("HRIROBUST_PROGRESS_EVERY", "0")  # every advance prints: a long run, shortened
    code, out, err = cli("policy-train", "--env", "hrirobust/Reacher-v0", "--reward", "true", "--steps", "256",
                         "--num-envs", "4", "--set", "ppo.n_steps=32", "--set", "ppo.hidden=[16,16]",
                         "--set", "eval_episodes=2", "--out", tmp_path / "pol", "--format", "json")
    assert code == 0, err
    json.loads(out)  # stdout: the result alone
    lines = err.splitlines()
    assert any(line.startswith("hrirobust: ppo: ") and "elapsed" in line for line in lines), err
    assert lines[-1].startswith("hrirobust: ppo: 256/256 (100%)") and "done" in lines[-1], err
