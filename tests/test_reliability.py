"""Nothing the user owns is deleted, one writer per artifact, killed runs leave no orphans."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from helpers import one_line_error

from hrirobust.core.artifacts import atomic_file, write_artifact
from hrirobust.core.errors import UsageError
from hrirobust.core.recipes import load_recipe, parse_recipe, path_hash, read_lock, run_recipe

CLI = [sys.executable, "-m", "hrirobust.cli.main"]


def _snapshot(root: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))}


# --------------------------------------------------------------------------- recipe outs are bounded

FAILING = "vars: {out: runs}\nsteps:\n  - name: s\n    run: touch {out}/new; exit 3\n    outs: ['{out}']\n"


@pytest.mark.parametrize("out, why", [
    (".", "working directory"), ("..", "outside"), ("ABS", "outside"), ("sub/..", "working directory"),
    ("r.yaml", "recipe file"), ("runs/..", "working directory"),
])
def test_failing_step_never_deletes_the_tree_or_the_recipe(workdir, cli, out, why):
    # (the old code removed each of these when the step failed; all stay inside pytest's tmp_path)
    if out == "ABS":
        out = str(workdir.parent / "elsewhere")
        (workdir.parent / "elsewhere").mkdir()
    (workdir / "r.yaml").write_text(FAILING)
    (workdir / "mine.txt").write_text("user data")
    before = _snapshot(workdir.parent)
    code, _, err = cli("recipe", "run", "r.yaml", "--set", f"out={out}")
    assert why in one_line_error(code, err)
    assert _snapshot(workdir.parent) == before


def test_out_holding_the_recipe_or_lock_is_refused(workdir):
    (workdir / "cfg").mkdir()
    with pytest.raises(UsageError, match="contains the recipe file"):
        parse_recipe("steps:\n  - {name: s, run: 'true', outs: [cfg]}\n", "cfg/r.yaml")
    with pytest.raises(UsageError, match="contains the lock file"):
        parse_recipe("lock: runs/x/l.lock\nsteps:\n  - {name: s, run: 'true', outs: [runs/x]}\n", "r.yaml")


def test_failing_step_removes_only_its_own_outs(workdir):
    (workdir / "r.yaml").write_text(FAILING.replace("touch {out}/new", "mkdir -p {out} && touch {out}/new"))
    (workdir / "mine.txt").write_text("user data")
    res = run_recipe(load_recipe("r.yaml"))
    assert res[0].status == "failed"
    assert not (workdir / "runs").exists() and (workdir / "mine.txt").read_text() == "user data"


# --------------------------------------------------------------------------- checkpoints carry a marker

TINY = ["--env", "hrirobust/Reacher-v0", "--steps", "16", "--num-envs", "2", "--set", "ppo.n_steps=8", "--set", "ppo.epochs=1",
        "--set", "ppo.minibatch_size=16", "--set", "ppo.hidden=8", "--set", "eval_episodes=0", "--set", "ppo.checkpoint_every=1"]


def test_policy_train_never_removes_a_users_ckpt_folder(workdir, cli):
    notes = workdir / "runs/pol.ckpt/notes.txt"
    notes.parent.mkdir(parents=True)
    notes.write_text("mine")
    code, _, err = cli("policy-train", *TINY, "--out", "runs/pol")
    assert "not an hrirobust checkpoint" in one_line_error(code, err)
    assert notes.read_text() == "mine" and not (workdir / "runs/pol").exists()


def test_fresh_with_a_plain_ckpt_file_is_a_usage_error(workdir, cli):
    (workdir / "pol.ckpt").write_text("mine")
    code, _, err = cli("policy-train", *TINY, "--fresh", "--out", "pol")
    assert "pol.ckpt" in one_line_error(code, err)
    assert (workdir / "pol.ckpt").read_text() == "mine"


def test_policy_train_removes_its_own_marked_checkpoint(workdir, cli, monkeypatch):
    from hrirobust.rl import checkpoint

    removed = []
    real = checkpoint.remove_checkpoint
    monkeypatch.setattr("hrirobust.rl.train.remove_checkpoint", lambda p: removed.append(real(p)) or removed[-1])
    code, _, err = cli("policy-train", *TINY, "--steps", "32", "--out", "pol")  # 2 iterations: 1 checkpoint
    assert code == 0, err
    assert removed == [True] and not (workdir / "pol.ckpt").exists() and (workdir / "pol/manifest.json").is_file()


# --------------------------------------------------------------------------- stale temp dirs of killed writes

def test_stale_temp_dirs_are_cleaned_on_the_next_write(workdir):
    for name in (".tmp-a-abc_1234", ".tmp-a.ckpt-zz99zz99", ".tmp-ab-abc_1234", ".tmp-a-b-abc_1234", "x.tmp-a-abc_1234"):
        (workdir / name).mkdir()
        (workdir / name / "f").write_text("partial")
    with write_artifact(workdir / "a", "demo"):
        pass
    left = sorted(p.name for p in workdir.iterdir())
    assert ".tmp-a-abc_1234" not in left, "the stale temp dir of 'a' is removed"
    assert {".tmp-a.ckpt-zz99zz99", ".tmp-ab-abc_1234", ".tmp-a-b-abc_1234", "x.tmp-a-abc_1234"} <= set(left)
    with write_artifact(workdir / "a.ckpt", "demo"):
        pass
    assert not (workdir / ".tmp-a.ckpt-zz99zz99").exists()
    (workdir / ".tmp-t.json-ab12cd34.json").write_text("{")
    with atomic_file(workdir / "t.json") as f:
        f.write("{}")
    assert not (workdir / ".tmp-t.json-ab12cd34.json").exists()


def test_an_artifact_moved_aside_by_a_killed_replace_is_restored(workdir):
    with write_artifact(workdir / "old-a", "demo") as w:
        w.meta["v"] = 1
    os.replace(workdir / "old-a", workdir / ".old-a-0123abcd")  # the kill fell between the two renames
    from hrirobust.core.artifacts import clean_stale, load_artifact

    clean_stale(workdir / "a")
    assert load_artifact(workdir / "a").meta == {"v": 1}


# --------------------------------------------------------------------------- signals reach the steps

def _live_in_group(pgid: int) -> list[int]:
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(int(stat.parent.name))
    return alive


@pytest.mark.parametrize("jobs", [1, 2])
def test_sigterm_to_recipe_run_stops_the_step_and_removes_its_partial_out(workdir, jobs):
    (workdir / "r.yaml").write_text(textwrap.dedent("""
        steps:
          - name: slow
            run: echo $$ > ../pgid && echo partial > slow.txt && sleep 60 && echo done >> slow.txt
            outs: [slow.txt]
    """))
    proc = subprocess.Popen([*CLI, "recipe", "run", "r.yaml", "--jobs", str(jobs)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    pgid_file = workdir.parent / "pgid"
    try:
        deadline = time.monotonic() + 60
        while not ((workdir / "slow.txt").exists() and pgid_file.exists()) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert (workdir / "slow.txt").exists(), "the step never started"
        proc.send_signal(signal.SIGTERM)  # to the runner only, not to its process group
        assert proc.wait(timeout=30) == 128 + signal.SIGTERM, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    pgid = int(pgid_file.read_text())
    deadline = time.monotonic() + 5
    while _live_in_group(pgid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _live_in_group(pgid) == [], "no process of the step is left"
    assert not (workdir / "slow.txt").exists(), "the partial out is removed"
    assert "slow" not in read_lock(load_recipe(workdir / "r.yaml").lock_path)


def test_stale_outs_are_cleared_before_a_step_runs(workdir):
    # the out is the recipe's (its lock says so) before the "killed run" leaves it changed: an out
    # the recipe never wrote is the user's and is refused instead (tests/test_recipe_ownership.py)
    (workdir / "r.yaml").write_text("steps:\n  - {name: s, run: 'echo x >> log.txt', outs: [log.txt]}\n")
    run_recipe(load_recipe("r.yaml"))
    (workdir / "log.txt").write_text("left by a killed run\n")
    run_recipe(load_recipe("r.yaml"))
    assert (workdir / "log.txt").read_text() == "x\n"


# --------------------------------------------------------------------------- one writer per artifact

HOLD = ("import sys, time; from hrirobust.core.locks import writer_lock\n"
        "with writer_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(60)\n")


def test_a_second_writer_exits_2_naming_the_holder(workdir, cli):
    holder = subprocess.Popen([sys.executable, "-c", HOLD, "runs/pol"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        code, _, err = cli("policy-train", *TINY, "--out", "runs/pol")
        assert f"pid {holder.pid}" in one_line_error(code, err)
        with pytest.raises(UsageError, match=f"pid {holder.pid}"):
            with write_artifact(workdir / "runs/pol", "demo"):
                pass
        assert not (workdir / "runs/pol").exists()
    finally:
        holder.kill()
        holder.wait()
    # the kernel dropped the dead holder's lock: the next writer goes ahead
    with write_artifact(workdir / "runs/pol", "demo"):
        pass
    assert [p.name for p in (workdir / "runs").iterdir()] == ["pol"], "no lock file is left behind"


# --------------------------------------------------------------------------- quoting and identity

def test_quoted_vars_keep_paths_with_spaces_and_quotes_one_word(workdir):
    r = parse_recipe("vars: {out: \"it's a dir\"}\nsteps:\n  - name: s\n    run: mkdir -p {out!q} && touch {out!q}/f\n"
                     "    outs: ['{out!q}/f']\n", "r.yaml")
    assert r.steps[0].outs == ("it's a dir/f",)
    assert run_recipe(r)[0].status == "ran"
    assert (workdir / "it's a dir" / "f").is_file()


def test_identical_rewrite_keeps_the_artifact_identity(workdir, monkeypatch):
    import hrirobust.core.artifacts as arts

    def write(created):
        monkeypatch.setattr(arts, "_dt", type("D", (), {"datetime": type("T", (), {
            "now": staticmethod(lambda tz=None: __import__("datetime").datetime(2026, 1, created))}),
            "timezone": __import__("datetime").timezone}))
        with write_artifact(workdir / "a", "demo", config={"x": 1}) as w:
            w.save_json({"v": 1}, "v.json")
        return path_hash(workdir / "a")

    first = write(1)
    assert write(2) == first, "a new creation time is not a change"
    (workdir / "a" / "v.json").write_text('{"v": 2}')
    assert path_hash(workdir / "a") != first, "an edited data file is a change"


def test_a_step_whose_out_has_a_live_writer_is_not_started(workdir):
    (workdir / "r.yaml").write_text("steps:\n  - {name: s, run: 'echo new > out.txt', outs: [out.txt]}\n")
    (workdir / "out.txt").write_text("being written\n")
    holder = subprocess.Popen([sys.executable, "-c", HOLD, "out.txt"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        res = run_recipe(load_recipe("r.yaml"))
        assert res[0].status == "failed" and f"pid {holder.pid}" in res[0].detail
        assert (workdir / "out.txt").read_text() == "being written\n", "the live writer's out is left alone"
    finally:
        holder.kill()
        holder.wait()


# --------------------------------------------------------------------------- trust and seeds

@pytest.mark.parametrize("how", ["set", "config"])
def test_trust_remote_code_comes_only_from_its_flag(workdir, cli, how):
    (workdir / "c.yaml").write_text("trust_remote_code: true\n")
    args = ["--set", "trust_remote_code=true"] if how == "set" else ["--config", "c.yaml"]
    code, _, err = cli("cos-generate", "--prompt", "p", *args)
    assert "--trust-remote-code flag" in one_line_error(code, err)


def test_trust_remote_code_flag_is_kept():
    from hrirobust.cli.cos import resolve
    from hrirobust.cos.generate import GenerateConfig

    assert resolve(GenerateConfig, None, [], trust_remote_code=True, prompt="p").trust_remote_code is True
    assert resolve(GenerateConfig, None, [], prompt="p").trust_remote_code is False


@pytest.mark.parametrize("seed", [-1, 2**32])
def test_one_seed_rule_for_config_keys(seed):
    from hrirobust.core.config import resolve_config
    from hrirobust.rl.train import PolicyTrainConfig

    with pytest.raises(UsageError, match="2\\*\\*32"):
        resolve_config(PolicyTrainConfig, None, [f"seed={seed}"])
    assert resolve_config(PolicyTrainConfig, None, [f"seed={2**32 - 1}"]).seed == 2**32 - 1


def test_history_weights_and_envs_must_be_finite():
    from hrirobust.ird.history import parse_history

    env = {"car0": [0.0, 0.3], "car1": [0.1, 0.8], "cone0": [0.0, 0.5], "cone1": [-0.1, 0.9]}
    w = {"car": 1.0, "lane": 2.0}
    parse_history({"mode": "joint", "designs": [{"env": env, "weights": w}]}, "h.yaml")
    with pytest.raises(UsageError, match="weights.lane must be a positive finite number"):
        parse_history({"mode": "joint", "designs": [{"env": env, "weights": {**w, "lane": float("nan")}}]}, "h.yaml")
    with pytest.raises(UsageError, match="env.car1 must be"):
        parse_history({"mode": "joint", "designs": [{"env": {**env, "car1": [float("inf"), 0.0]}, "weights": w}]},
                      "h.yaml")


def test_non_utf8_jsonl_of_any_name_is_a_usage_error(tmp_path):
    from hrirobust.cos.tasks import read_jsonl

    p = tmp_path / "prompts.data"
    p.write_bytes(b'{"prompt": "caf\xe9"}\n')
    with pytest.raises(UsageError, match="is not UTF-8 text"):
        read_jsonl(p, ("prompt",), "--input")


def test_a_prompt_past_the_models_context_is_a_usage_error():
    from types import SimpleNamespace

    from hrirobust.cos.prompts import PromptStyle, branch_ids

    lm = SimpleNamespace(tokenizer=lambda text, add_special_tokens: {"input_ids": list(range(len(text.split())))},
                         model=SimpleNamespace(config=SimpleNamespace(max_position_embeddings=16)))
    style = PromptStyle(chat=False)
    assert len(branch_ids(lm, style, "a " * 5, None)) == 5
    with pytest.raises(UsageError, match="20 tokens, at or past the model's context of 16 tokens"):
        branch_ids(lm, style, "a " * 20, None)


def test_a_set_value_longer_than_a_file_name_is_read_as_text(tmp_path, cli):
    """The text-input preflight looks at every value that could be a file: a --set longer than
    the filesystem's name limit is a value, not an internal error (it was: OSError ENAMETOOLONG)."""
    (tmp_path / "r.yaml").write_text("vars:\n  evals: x\nsteps:\n  - name: t\n    run: echo {evals}\n")
    long = " ".join(f"--eval runs/r/eval/model-s{i}-ood.json" for i in range(200))
    code, out, err = cli("recipe", "show", str(tmp_path / "r.yaml"), "--set", f"evals={long}")
    assert code == 0, err
