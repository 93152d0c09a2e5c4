"""reward-iterate resumes from the last finished round: a run killed (SIGKILL) mid-round and rerun
ends bit-identical to an uninterrupted one; a run with other flags is refused (exit 2).

Bit-identical, not close: every round's randomness is the numpy generator saved in the round's
state, or torch generators seeded from `seed + round`; the dataset is regrown from the saved
trajectories and pairs, and both runs warm-start each round from the saved weights. The runs go
through subprocesses with the same environment (one torch thread), as a user's reruns would.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file

from hrirobust.core.artifacts import load_artifact

ROUNDS = 2
FLAGS = ["--new", "3", "--reward-epochs", "2", "--policy-iterations", "1", "--seed", "3"]
CLI = "import sys; from hrirobust.cli.main import run; sys.exit(run(sys.argv[1:]))"


def _env() -> dict:
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "HRIROBUST_NO_COMPILE": "1"}


def _args(d: Path, out: Path, rounds: int = ROUNDS) -> list[str]:
    return ["reward-iterate", "--prefs", str(d / "prefs"), "--reward", str(d / "r"), "--policy", str(d / "pol"),
            "--rounds", str(rounds), *FLAGS, "--out", str(out), "--format", "json"]


def _run(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", CLI, *args], env=_env(), capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A random Reacher policy, a small preference set and a reward fitted to it."""
    from hrirobust.cli.main import run
    from tests.test_prefs_cli import save_random_policy

    d = tmp_path_factory.mktemp("iterate-resume")
    save_random_policy(d / "pol")
    assert run(["prefs-generate", "--policy", str(d / "pol"), "--size", "8", "--val", "4", "--test", "4",
                "--epsilons", "0,1", "--seed", "1", "--out", str(d / "prefs")]) == 0
    assert run(["reward-fit", "--prefs", str(d / "prefs"), "--hidden", "8,4", "--max-epochs", "2",
                "--out", str(d / "r")]) == 0
    return d


@pytest.fixture(scope="module")
def uninterrupted(inputs):
    out = inputs / "whole"
    res = _run(_args(inputs, out))
    assert res.returncode == 0, res.stderr
    return out


def _assert_same_run(a: Path, b: Path, rounds: int = ROUNDS) -> None:
    """Every round's reward and policy weights, new trajectories, pairs, generator state and
    record, and the summary's per-round table, equal bit for bit."""
    assert (a / "summary" / "rounds.csv").read_text() == (b / "summary" / "rounds.csv").read_text()
    assert load_artifact(b / "summary", "reward-iterate").metrics["rounds_done"] == rounds
    for k in range(rounds + 1):
        if k:
            for name in ("reward/reward.safetensors", "policy/policy-agent.safetensors"):
                wa, wb = load_file(a / f"round-{k}" / name), load_file(b / f"round-{k}" / name)
                assert wa.keys() == wb.keys()
                for key in wa:
                    np.testing.assert_array_equal(wa[key], wb[key], err_msg=f"round {k} {name} {key}")
            for name in ("trajectories.npz", "pairs.npz"):
                with np.load(a / f"round-{k}" / "state" / name) as za, np.load(b / f"round-{k}" / "state" / name) as zb:
                    assert za.files == zb.files
                    for key in za.files:
                        np.testing.assert_array_equal(za[key], zb[key], err_msg=f"round {k} {name} {key}")
        sa = json.loads((a / f"round-{k}" / "state" / "state.json").read_text())
        sb = json.loads((b / f"round-{k}" / "state" / "state.json").read_text())
        assert sa == sb, f"round {k}"


def test_killed_mid_round_resumes_to_the_uninterrupted_run(inputs, uninterrupted):
    out = inputs / "killed"
    proc = subprocess.Popen([sys.executable, "-c", CLI, *_args(inputs, out)], env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # round 1 is finished (its state is written before round 2 starts) and round 2 has begun: kill
    # while round 2's policy trains
    marker = out / "round-2" / "reward" / "manifest.json"
    deadline = time.monotonic() + 240
    try:
        while not marker.exists():
            assert proc.poll() is None, "the run ended before round 2's reward was written"
            assert time.monotonic() < deadline, "round 2 never started"
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert (out / "round-1" / "state" / "manifest.json").exists()
    assert not (out / "round-2" / "state").exists(), "round 2 finished before the kill"
    assert load_artifact(out / "summary", "reward-iterate").metrics["rounds_done"] == 1

    res = _run(_args(inputs, out))  # the same command again resumes
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["resumed_from_round"] == 1 and f"round {ROUNDS}" in doc
    _assert_same_run(uninterrupted, out)
    assert not list(out.rglob(".tmp-*")), "a killed write's leftovers remain"


def test_resume_with_other_flags_is_refused_and_more_rounds_continue(inputs, uninterrupted, cli):
    out = inputs / "short"
    res = _run(_args(inputs, out, rounds=1))
    assert res.returncode == 0, res.stderr

    changed = [a if a != "3" else "4" for a in _args(inputs, out, rounds=ROUNDS)]  # --new 4 --seed 4
    code, _, err = cli(*changed)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "iterate.new" in err and "iterate.seed" in err and "rerun with the flags" in err

    code, _, err = cli(*_args(inputs, out, rounds=1))
    assert code == 2 and "finished reward-iterate run (1 rounds)" in err and "--rounds above 1" in err

    # a user's non-empty folder is still refused, and never taken for a run
    (inputs / "mine").mkdir()
    (inputs / "mine" / "notes.txt").write_text("mine")
    code, _, err = cli(*_args(inputs, inputs / "mine"))
    assert code == 2 and "non-empty" in err

    res = _run(_args(inputs, out, rounds=ROUNDS))  # more rounds continue the finished run
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["resumed_from_round"] == 1
    _assert_same_run(uninterrupted, out)
