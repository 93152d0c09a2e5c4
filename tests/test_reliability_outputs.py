"""`--out` never replaces what is not ours, counts are bounded, and YAML is parsed strictly.

Each case is one the outside reliability matrix found destroying data, hanging or exiting 1; each
asserts exit 2 with one line on stderr and that the user's files are as they were.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import one_line_error

ENV = "hrirobust/Reacher-v0"


@pytest.fixture
def policy(tmp_path) -> Path:
    import gymnasium as gym

    from hrirobust.rl.policies import Policy, save_policy, space_spec

    obs = gym.spaces.Box(-np.inf, np.inf, (10,), np.float64)
    act = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    save_policy(tmp_path / "pol", Policy(space_spec(obs), space_spec(act), (8,)), ENV)
    return tmp_path / "pol"


@pytest.fixture
def prefs(tmp_path, policy, cli) -> Path:
    code, _, err = cli("policy-rollout", "--policy", policy, "--episodes", "4", "--epsilon", "0,1", "--max-steps",
                       "3", "--out", tmp_path / "trajs")
    assert code == 0, err
    code, _, err = cli("prefs-generate", "--source", "trajectories", "--trajectories", tmp_path / "trajs",
                       "--size", "4", "--val", "2", "--test", "2", "--out", tmp_path / "prefs")
    assert code == 0, err
    return tmp_path / "prefs"


def _tree(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() if p.is_file() else "dir" for p in sorted(root.rglob("*"))}


def _rollout(policy, out, *extra):
    return ["policy-rollout", "--policy", policy, "--episodes", "1", "--max-steps", "3", "--out", out, *extra]


# --------------------------------------------------------------------------- foreign manifest.json

@pytest.mark.parametrize("manifest", ['{"manifest_version": 3, "name": "ext", "version": "1.0"}', "{not json"])
def test_a_folder_with_another_programs_manifest_is_not_an_artifact(cli, tmp_path, policy, manifest):
    ext = tmp_path / "webext"
    ext.mkdir()
    (ext / "manifest.json").write_text(manifest)
    (ext / "background.js").write_text("chrome.runtime.onInstalled.addListener(() => {});\n")
    (ext / "main.py").write_text("print('mine')\n")
    before = _tree(ext)
    code, _, err = cli(*_rollout(policy, ext))
    one_line_error(code, err, "not an artifact")
    assert _tree(ext) == before


def test_is_artifact_needs_an_hrirobust_manifest(tmp_path, policy):
    from hrirobust.core.artifacts import artifact_kind, is_artifact

    assert artifact_kind(policy) == "policy"
    other = tmp_path / "other"
    other.mkdir()
    (other / "manifest.json").write_text(json.dumps({"kind": "policy", "schema": 1}))  # no hrirobust_version
    assert not is_artifact(other)
    (other / "manifest.json").write_text("[" * 100_000)
    assert not is_artifact(other)


# --------------------------------------------------------------------------- another kind

def test_an_artifact_of_another_kind_is_refused_unless_forced(cli, tmp_path, policy, prefs):
    before = _tree(prefs)
    code, _, err = cli(*_rollout(policy, prefs))
    one_line_error(code, err, "'preferences'", "'trajectories'", "--force")
    assert _tree(prefs) == before
    code, _, err = cli(*_rollout(policy, prefs, "--force"))
    assert code == 0, err
    assert json.loads((prefs / "manifest.json").read_text())["kind"] == "trajectories"


def test_cos_infer_does_not_replace_a_policy(cli, policy):
    before = _tree(policy)
    code, _, err = cli("cos-infer", "--context", "c", "--prompt", "p", "--text", "x", "--out", policy)
    one_line_error(code, err, "'policy'", "cos-lambda-posterior")
    assert _tree(policy) == before


def test_write_artifact_refuses_another_kind_itself(tmp_path, policy):
    from hrirobust.core.artifacts import replacing_other_kinds, write_artifact
    from hrirobust.core.errors import UsageError

    with pytest.raises(UsageError, match="'policy' artifact"):
        with write_artifact(policy, "trajectories"):
            pass
    with replacing_other_kinds(), write_artifact(policy, "trajectories"):
        pass
    assert json.loads((policy / "manifest.json").read_text())["kind"] == "trajectories"


# --------------------------------------------------------------------------- out and inputs

def test_out_equal_to_an_input_given_by_set_or_config(cli, tmp_path, policy):
    before = _tree(tmp_path)
    code, _, err = cli("policy-train", "--env", ENV, "--set", f"reward={policy}", "--out", policy)
    one_line_error(code, err, "--set reward")
    (tmp_path / "c.yaml").write_text(f"reward: {policy}\n")
    before = _tree(tmp_path)
    code, _, err = cli("policy-train", "--env", ENV, "--config", tmp_path / "c.yaml", "--out", policy)
    one_line_error(code, err, "--config reward")
    assert _tree(tmp_path) == before


@pytest.mark.parametrize("verb,key", [("palm-train", "population"), ("human-cooptimize", "init_population")])
def test_population_given_by_set_is_not_the_out(cli, tmp_path, verb, key):
    from hrirobust.core.artifacts import write_artifact

    with write_artifact(tmp_path / "pop", "human-population") as w:
        w.save_json({}, "spec.json")
    (tmp_path / "spec.yaml").write_text("env: hrirobust/AssistiveReacher-v0\nreacher: {train: 1}\n")
    extra = ["--population", tmp_path / "spec.yaml"] if verb == "human-cooptimize" else []
    before = _tree(tmp_path)
    code, _, err = cli(verb, *extra, "--set", f"{key}={tmp_path / 'pop'}", "--out", tmp_path / "pop")
    one_line_error(code, err, f"--set {key}")
    assert _tree(tmp_path) == before


def test_cos_outputs_given_by_set_around_the_input(cli, tmp_path):
    inp = tmp_path / "in.jsonl"
    inp.write_text('{"prompt": "p", "context": "c"}\n')
    before = _tree(tmp_path)
    code, _, err = cli("cos-generate", "--input", inp, "--set", f"out={inp}")
    one_line_error(code, err, "--set out", "--input")
    prev = tmp_path / "prev"
    prev.mkdir()
    (prev / "q.jsonl").write_text("{}\n")
    before = _tree(tmp_path)
    code, _, err = cli("cos-mcq", "--input", prev / "q.jsonl", "--set", f"out={prev}")
    one_line_error(code, err)
    assert _tree(tmp_path) == before


def test_outputs_inside_an_input_artifact(cli, tmp_path, policy):
    before = _tree(tmp_path)
    for argv in (_rollout(policy, policy / "sub"),
                 ["policy-eval", "--policy", policy, "--episodes", "1", "--out", policy / "eval.json"],
                 _rollout(policy, tmp_path / "r", "--video", policy / "manifest.mp4")):
        code, _, err = cli(*argv)
        one_line_error(code, err, str(policy))
    assert _tree(tmp_path) == before


def test_outputs_inside_any_artifact(cli, tmp_path, policy):
    """ird-render --out prop/proposal.png would replace the proposal's own picture."""
    before = _tree(tmp_path)
    code, _, err = cli("ird-render", "--env", tmp_path / "env.yaml", "--out", policy / "proposal.png")
    one_line_error(code, err, "inside the artifact")
    assert _tree(tmp_path) == before


def test_rigid_compare_picture_beside_out_follows_the_out_rules(cli, tmp_path):
    (tmp_path / "t.png").mkdir()
    (tmp_path / "t.png" / "mine.txt").write_text("x")
    before = _tree(tmp_path)
    code, _, err = cli("rigid-compare", "--frontier", f"a={tmp_path / 'f'}", "--out", tmp_path / "t.md")
    one_line_error(code, err, "t.png")
    assert _tree(tmp_path) == before


# --------------------------------------------------------------------------- bounds before work

@pytest.mark.parametrize("argv", [
    ["--episodes", str(2**70)], ["--max-steps", str(2**70)], ["--episodes", str(10**12)]])
def test_absurd_rollout_counts_are_refused(cli, tmp_path, policy, argv):
    code, _, err = cli("policy-rollout", "--policy", policy, *argv, "--out", tmp_path / "r")
    one_line_error(code, err, "at most")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("verb,argv,needle", [
    ("policy-train", ["--env", ENV, "--steps", str(2**70)], "--steps"),
    ("policy-train", ["--env", ENV, "--num-envs", str(2**40)], "--num-envs"),
    ("policy-train", ["--env", ENV, "--set", "ppo.lr=1e308"], "learning rate is at most"),
    ("policy-train", ["--env", ENV, "--set", "ppo.num_envs=1099511627776"], "num_envs"),
    ("render", ["--env", "hrirobust/AssistiveReacher-v0", "--width", "65536"], "--width"),
])
def test_absurd_values_are_refused_with_the_limit(cli, tmp_path, verb, argv, needle):
    out = tmp_path / ("v.gif" if verb == "render" else "o")
    code, _, err = cli(verb, *argv, "--out", out)
    one_line_error(code, err, needle)
    assert not out.exists()


def test_absurd_prefs_and_candidates(cli, tmp_path):
    code, _, err = cli("prefs-generate", "--source", "trajectories", "--trajectories", tmp_path / "t",
                       "--size", str(2**40), "--out", tmp_path / "p")
    one_line_error(code, err, "--size")
    (tmp_path / "h.yaml").write_text("mode: joint\ndesigns: []\n")
    code, _, err = cli("ird-propose", "--history", tmp_path / "h.yaml", "--candidates", str(2**40),
                       "--out", tmp_path / "x")
    one_line_error(code, err, "--candidates")


# --------------------------------------------------------------------------- output names

def test_output_names_are_checked_before_work(cli, tmp_path, policy):
    code, _, err = cli("ird-render", "--env", tmp_path / "e.yaml", "--out", tmp_path / "e.txt")
    one_line_error(code, err, ".png")
    code, _, err = cli(*_rollout(policy, tmp_path / ("a" * 300)))
    one_line_error(code, err, "300 bytes")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    code, _, err = cli(*_rollout(policy, tmp_path / "dangling"))
    one_line_error(code, err, "dangling")
    assert (tmp_path / "dangling").is_symlink() and not (tmp_path / "nowhere").exists()


def test_an_unwritable_target_is_refused(cli, tmp_path, policy):
    code, _, err = cli(*_rollout(policy, "/proc/hrirobust-out"))
    one_line_error(code, err, "/proc")


# --------------------------------------------------------------------------- strict YAML

def test_duplicate_yaml_keys_are_refused(cli, tmp_path):
    (tmp_path / "c.yaml").write_text("lr: 1e-3\nhidden: 8\nlr: 1e-2\n")
    code, _, err = cli("policy-train", "--env", ENV, "--config", tmp_path / "c.yaml", "--out", tmp_path / "o")
    one_line_error(code, err, "duplicate key 'lr'", "line 3")


def test_an_alias_bomb_history_is_refused(cli, tmp_path):
    lines = ["mode: joint", "x0: &d0 {env: {}, weights: {speed: 1}}"]
    for i in range(1, 4):
        prev = f"*d{i - 1}"
        lines.append(f"x{i}: &d{i} [{', '.join([prev] * 15)}]")
    lines.append("designs: *d3")
    (tmp_path / "h.yaml").write_text("\n".join(lines) + "\n")
    assert (tmp_path / "h.yaml").stat().st_size < 3000
    code, _, err = cli("ird-propose", "--history", tmp_path / "h.yaml", "--out", tmp_path / "x")
    one_line_error(code, err, "aliases")


def test_strict_yaml_keeps_merge_keys_and_small_aliases():
    from hrirobust.core.config import load_yaml_text

    assert load_yaml_text("a: &a {x: 1}\nb: {<<: *a, y: 2}\nc: *a\n") == {
        "a": {"x": 1}, "b": {"x": 1, "y": 2}, "c": {"x": 1}}


def test_a_deeply_nested_manifest_is_one_line(cli, tmp_path):
    d = tmp_path / "deep"
    d.mkdir()
    (d / "manifest.json").write_text("[" * 100_000)
    code, _, err = cli("inspect", d)
    one_line_error(code, err)


@pytest.mark.parametrize("verb,flag,name", [("cos-generate", "--input", "deep.jsonl"),
                                            ("palm-table", "--eval", "deep.json")])
def test_deeply_nested_json_inputs_are_one_line(cli, tmp_path, verb, flag, name):
    body = '{"prompt": ' + "[" * 100_000 + "}\n" if name.endswith(".jsonl") else "[" * 100_000
    (tmp_path / name).write_text(body)
    out = tmp_path / ("o.jsonl" if verb == "cos-generate" else "t.md")
    code, _, err = cli(verb, flag, tmp_path / name, "--out", out)
    one_line_error(code, err, name)
    assert not out.exists()


@pytest.mark.parametrize("verb,name,ok,bad", [
    ("palm-eval", "out", "e.csv", "e.txt"), ("palm-table", "out", "t.json", "t.png"),
    ("ird-render", "out", "e.svg", "e.txt"), ("policy-eval", "out", "e.csv", "e.md")])
def test_file_outputs_take_every_format_their_verb_writes(verb, name, ok, bad):
    from hrirobust.cli._preflight import _check_suffix
    from hrirobust.core.errors import UsageError

    _check_suffix(verb, name, "--out", Path(ok))
    with pytest.raises(UsageError, match="give a file name ending in"):
        _check_suffix(verb, name, "--out", Path(bad))
