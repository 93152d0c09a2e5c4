"""ird-serve stops cleanly on SIGTERM or SIGINT, also while it computes a proposal.

Stopping used to abort with exit 134 ("terminate called without an active exception"): the design
loop's daemon thread was still inside torch when the interpreter finalised, and was killed as it
took the GIL back. Now the CLI leaves without finalising when the loop does not end within the
stop's few seconds. Each test here is bounded (a stop takes seconds; the tests well under a minute).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import urllib.request

import pytest
import yaml

pytest.importorskip("starlette")

from hrirobust.envs.driving import core  # noqa: E402

ENV = {"car0": [0.0, 0.75], "car1": [-0.13, 1.0], "cone0": [0.13, 0.5], "cone1": [-0.13, 1.5]}
# a first proposal that scores many candidates (minutes, eager) after a belief built in a second or two
SLOW_FIRST = ["--particles", "4", "--candidates", "2048", "--set", "normalizers=2", "--set", "mcmc_steps=1",
              "--set", "plan_iterations=40"]
CHOOSING = "choosing the first environment"
# ird-serve with its design loop stuck in one long call (time.sleep) while choosing the first env
STUCK = ("import time\nimport hrirobust.ird.session as s\n"
         "s.design_loop = lambda *a, **k: time.sleep(60)\nfrom hrirobust.cli.main import main\nmain()\n")


@pytest.fixture(autouse=True)
def _eager(monkeypatch):
    monkeypatch.setenv("HRIROBUST_NO_COMPILE", "1")


@pytest.fixture
def history(tmp_path):
    p = tmp_path / "design.yaml"
    p.write_text(yaml.safe_dump({"mode": "joint", "designs": [{"env": ENV, "weights": dict(core.TRUE_WEIGHTS)}]},
                                sort_keys=False))
    return p


def _start(tmp_path, history, code="from hrirobust.cli.main import main; main()", args=SLOW_FIRST):
    proc = subprocess.Popen([sys.executable, "-c", code, "ird-serve", "--history", str(history), "--port", "0", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    first = proc.stdout.readline()
    assert first.startswith("ird-serve: http://"), first + proc.stderr.read()
    return proc, first.split(": ", 1)[1].strip()


def _wait_phase(proc, url, prefix, timeout=40):
    deadline = time.monotonic() + timeout
    while True:
        st = json.loads(urllib.request.urlopen(url + "api/state", timeout=10).read())
        if st["busy"] and st["phase"].startswith(prefix):
            return st
        assert time.monotonic() < deadline and proc.poll() is None, st
        time.sleep(0.1)


def _stop(proc, signum, timeout=30):
    t0 = time.monotonic()
    proc.send_signal(signum)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return proc.returncode, out, err, time.monotonic() - t0


def _clean(tmp_path, history, before):
    assert history.read_bytes() == before, "the history is as it was"
    left = sorted(p.name for p in tmp_path.iterdir())
    assert not [n for n in left if n.endswith(".lock") or n.startswith((".tmp-", ".old-"))], left
    rounds = tmp_path / "design.proposal.rounds"
    assert not rounds.exists() or not [p for p in rounds.iterdir() if p.name.startswith(".tmp-")]


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_during_the_first_proposal_stops_cleanly(tmp_path, history, signum):
    before = history.read_bytes()
    proc, url = _start(tmp_path, history)
    try:
        _wait_phase(proc, url, CHOOSING)
        time.sleep(0.5)  # well inside the scoring: torch is running in the loop's thread
        code, out, err, took = _stop(proc, signum)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert code == 0, f"exit {code}: {err}"
    assert out.splitlines()[-1] == f"ird-serve: stopped; {history} is as last accepted", out
    assert "terminate called" not in err and "Traceback" not in err, err
    assert took < 20, f"the stop took {took:.1f} s"
    first = tmp_path / "design.proposal.rounds" / "round001"
    if first.exists():  # the proposal finished within the stop's seconds: then it is whole
        from hrirobust.core.artifacts import load_artifact

        load_artifact(first, "ird-proposal")
    _clean(tmp_path, history, before)


def test_a_loop_stuck_outside_python_still_exits_0_and_releases_the_locks(tmp_path, history):
    before = history.read_bytes()
    proc, url = _start(tmp_path, history, STUCK, args=["--particles", "4"])
    try:
        _wait_phase(proc, url, CHOOSING)
        code, out, err, took = _stop(proc, signal.SIGTERM)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert code == 0, f"exit {code}: {err}"
    assert out.splitlines()[-1].startswith("ird-serve: stopped;"), out
    assert "terminate called" not in err and "Traceback" not in err, err
    assert took < 20
    _clean(tmp_path, history, before)


def test_leaving_at_once_removes_the_round_being_written(tmp_path):
    """A stop that leaves while the design thread still writes a round (`_leave_now`) removes that
    round's unfinished `.tmp-roundNNN-*` folder and the unfinished latest proposal beside `--out`
    (`.tmp-design.proposal-*`, written after the round: a CI run met it), and nothing else."""
    import sys

    rounds = tmp_path / "design.proposal.rounds"
    out = tmp_path / "design.proposal"
    (rounds / "round001").mkdir(parents=True)
    (rounds / ".tmp-round002-ab12cd_3").mkdir()
    (rounds / ".tmp-round002-ab12cd_3" / "manifest.json").write_text("{")
    (rounds / "notes.txt").write_text("a user's file")
    out.mkdir()
    (out / "manifest.json").write_text("{}")
    (tmp_path / ".tmp-design.proposal-ya7vgbwl").mkdir()
    (tmp_path / ".tmp-design.proposal-ya7vgbwl" / "manifest.json").write_text("{")
    (tmp_path / ".tmp-other-ya7vgbwl").mkdir()  # not this session's: kept
    code = ("import sys; from pathlib import Path; from hrirobust.cli.ird_serve import _leave_now; "
            "_leave_now(Path(sys.argv[1]), Path(sys.argv[2]))")
    proc = subprocess.run([sys.executable, "-c", code, str(rounds), str(out)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in rounds.iterdir()) == ["notes.txt", "round001"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".tmp-other-ya7vgbwl", "design.proposal",
                                                          "design.proposal.rounds"]
    assert (out / "manifest.json").read_text() == "{}"
