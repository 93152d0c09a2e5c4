"""human-cooptimize, render and bench envs end to end through the CLI, on tiny budgets."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from hrirobust.humans.population import load_member_policy, load_population
from hrirobust.humans.spec import read_spec

POP = """
env: hrirobust/ItchScratching-v0
env_kwargs: {max_episode_steps: 20}
penalties: [3.0]
seeds: [0]
itch: {mode: line, per_region: 1, regions: [q3, q4]}
splits: {train: [q3], test: [q4]}
"""


@pytest.fixture(scope="module")
def population(tmp_path_factory):
    from hrirobust.cli.main import run

    d = tmp_path_factory.mktemp("pop")
    (d / "pop.yaml").write_text(POP)
    rc = run(["human-cooptimize", "--population", str(d / "pop.yaml"), "--steps", "80", "--num-envs", "2",
              "--set", "ppo.n_steps=20", "--set", "ppo.epochs=1", "--set", "ppo.hidden=16,16", "--eval-episodes", "2",
              "--out", str(d / "pop"), "--format", "json"])
    assert rc == 0
    return d / "pop"


def test_human_cooptimize_writes_population_with_splits(population):
    members, meta = load_population(population)
    assert meta["env_id"] == "hrirobust/ItchScratching-v0"
    assert meta["splits"] == {"train": ["q3-0-cp3-s0"], "test": ["q4-0-cp3-s0"]}
    m = members[0]
    assert m["c_p"] == 3.0 and 0.5 <= m["params"]["itch_s"] < 0.75 and m["params"]["itch_theta"] == pytest.approx(-math.pi / 2, abs=1e-3)
    assert m["metrics"]["train_steps"] == 80 and 0.0 <= m["metrics"]["eval_success"] <= 1.0
    obs = np.zeros((3, 34))
    assert m["human"].act(obs).shape == (3, 10) and m["robot"].act(np.zeros((3, 30))).shape == (3, 7)
    h = load_member_policy(population, "q4-0-cp3-s0", "human")
    assert h.act(obs).shape == (3, 10)


def test_population_member_drives_a_fixed_human_env(population):
    from hrirobust.humans.partners import make_robot_vec

    env = make_robot_vec(2, task="itch", human=f"{population}#q3-0-cp3-s0", max_episode_steps=5)
    obs, _ = env.reset(seed=0)
    obs, rew, term, trunc, info = env.step(np.zeros((2, 7)))
    assert obs.shape == (2, 30) and np.isfinite(rew).all()


def test_population_member_keeps_its_identity(population):
    """POP#member rebuilds the member's own env: its itch, c_p and episode length (not defaults)."""
    import gymnasium as gym

    from hrirobust.envs import register_envs
    from hrirobust.humans.partners import make_robot_vec
    from hrirobust.humans.population import load_member

    m = load_member(population, "q3-0-cp3-s0")
    assert m["env_id"] == "hrirobust/ItchScratching-v0"
    assert m["env_kwargs"] == {"max_episode_steps": 20, "itch_s": m["params"]["itch_s"],
                               "itch_theta": m["params"]["itch_theta"], "human_action_penalty": 3.0}
    env = make_robot_vec(1, task="itch", human=f"{population}#q3-0-cp3-s0")
    env.reset(seed=0)
    inner = env.env
    assert inner.max_episode_steps == 20 and inner.c_p == 3.0
    assert inner.itch_s[0] == pytest.approx(m["params"]["itch_s"])
    assert inner.itch_theta[0] == pytest.approx(m["params"]["itch_theta"])
    register_envs()
    venv = gym.make_vec("hrirobust/ItchScratchingStaticHuman-v0", num_envs=1, vectorization_mode="vector_entry_point",
                        human=f"{population}#q4-0-cp3-s0")
    venv.reset(seed=1)
    assert venv.env.max_episode_steps == 20
    assert venv.env.itch_s[0] == pytest.approx(load_member(population, "q4-0-cp3-s0")["params"]["itch_s"])
    with pytest.raises(Exception, match="lives in hrirobust/ItchScratching-v0"):
        make_robot_vec(1, task="feeding", human=f"{population}#q3-0-cp3-s0")


def test_inspect_shows_the_member_table(cli, population):
    code, out, err = cli("inspect", population, "--format", "json")
    assert code == 0, err
    rows = {r["member"]: r for r in json.loads(out)["members"]}
    assert set(rows) == {"q3-0-cp3-s0", "q4-0-cp3-s0"}
    assert rows["q4-0-cp3-s0"]["split"] == "test" and rows["q4-0-cp3-s0"]["c_p"] == 3.0
    assert 0.0 <= rows["q3-0-cp3-s0"]["success"] <= 1.0
    code, out, _ = cli("inspect", population)
    assert code == 0 and "q4-0-cp3-s0" in out and "members" in out


def test_min_success_retrains_then_fails_or_marks(cli, tmp_path):
    p = tmp_path / "pop.yaml"
    p.write_text("env: hrirobust/AssistiveReacher-v0\nreacher: {train: 1, test: 0}\n")
    base = ["human-cooptimize", "--population", p, "--steps", "80", "--num-envs", "2", "--set", "ppo.n_steps=20",
            "--set", "ppo.epochs=1", "--set", "ppo.hidden=8,8", "--eval-episodes", "2"]
    # an untrained reacher human essentially never reaches its target: success 1.0 is out of reach
    code, _, err = cli(*base, "--min-success", "1.0", "--retries", "1", "--out", tmp_path / "a")
    assert code == 1 and "below --min-success 1.0 after 1 retries: train0" in err
    assert not (tmp_path / "a").exists()
    code, _, err = cli(*base, "--min-success", "1.0", "--retries", "1", "--set", "on_fail=mark",
                       "--out", tmp_path / "b")
    assert code == 0, err
    members, _ = load_population(tmp_path / "b")
    assert members[0]["passed"] is False and members[0]["attempts"] == 2
    code, _, err = cli(*base, "--min-success", "0.0", "--out", tmp_path / "c")
    assert code == 0, err
    members, _ = load_population(tmp_path / "c")
    assert members[0]["passed"] is True and members[0]["attempts"] == 1


def test_base_pair_warm_starts_every_member(cli, tmp_path):
    import torch

    from hrirobust.core.artifacts import load_artifact

    p = tmp_path / "pop.yaml"
    p.write_text(POP)
    code, _, err = cli("human-cooptimize", "--population", p, "--base-steps", "80", "--steps", "40", "--num-envs", "2",
                       "--set", "ppo.n_steps=20", "--set", "ppo.epochs=1", "--set", "ppo.hidden=16,16",
                       "--set", "ppo.lr=1e-9", "--eval-episodes", "1", "--out", tmp_path / "pop")
    assert code == 0, err
    art = load_artifact(tmp_path / "pop")
    assert art.meta["base"]["env_kwargs"] == {"itch_mode": "line", "itch_region": ["q3", "q4"], "human_action_penalty": 3.0}
    assert art.meta["base"]["metrics"]["train_steps"] == 80
    base = art.load_tensors("base-robot.safetensors")
    members, _ = load_population(tmp_path / "pop")
    for m in members:
        assert m["metrics"]["train_steps"] == 40
        w = dict(m["robot"].state_dict())
        # lr ~ 0: a warm-started member keeps the base weights (a fresh init would differ everywhere)
        for k, v in base.items():
            if v.dtype.is_floating_point and "obs_" not in k:
                assert torch.allclose(w[k], v, atol=1e-5), k


@pytest.mark.parametrize("spec, match", [
    ("itch: {mode: exposd}", "itch.mode 'exposd'"),
    ("itch: {per_regon: 2}", "unknown key.*itch.per_regon"),
    ("itch: {regions: [q1, q2]}\nsplits: {tset: [q2], train: [q1]}", "unknown split name.*tset"),
    ("itch: {regions: [q1, q2]}\nsplits: {train: [q1]}", "q2 are in no split"),
    ("itch: {regions: [q1]}\nsplits: {train: [q3]}", "names region 'q3'"),
    ("itch: {per_region: 0}", "itch.per_region 0"),
    ("penalties: [.nan]", "must be finite"),
    ("members: [{name: a, c_pp: 3}]", "members\\[0\\].c_pp"),
    ("members: [{name: a, split: tset}]", "members\\[0\\].split 'tset'"),
    ("env_kwargs: [1]", "env_kwargs must be a mapping"),
    ("members: [{name: base}]", "'base' is reserved"),
])
def test_population_spec_typos_are_named(tmp_path, spec, match):
    from hrirobust.core.errors import UsageError

    p = tmp_path / "pop.yaml"
    p.write_text("env: hrirobust/ItchScratching-v0\n" + spec + "\n")
    with pytest.raises(UsageError, match=match):
        read_spec(p)


@pytest.mark.parametrize("mode", ["line", "around", "exposed"])
def test_itch_population_modes_place_the_itch_where_they_say(tmp_path, mode):
    """line: every itch on the lateral line; around: anywhere around the limb; exposed: on the side
    that faces the robot (the env's EXPOSED range), which D²'s experts can reach."""
    from hrirobust.envs.assistive.itch import EXPOSED, LATERAL

    p = tmp_path / "pop.yaml"
    p.write_text(f"env: hrirobust/ItchScratching-v0\nitch: {{mode: {mode}, per_region: 40, regions: [q1]}}\n")
    spec = read_spec(p)
    theta = np.array([m["params"]["itch_theta"] for m in spec["members"]])
    assert len(theta) == 40 and spec["base_env_kwargs"]["itch_mode"] == mode
    if mode == "line":
        assert np.allclose(theta, round(LATERAL, 4))
    elif mode == "exposed":
        assert EXPOSED[0] <= theta.min() and theta.max() <= EXPOSED[1]
    else:
        assert theta.min() < EXPOSED[0] or theta.max() > EXPOSED[1]  # 40 draws leave the exposed side


def test_reacher_and_feeding_population_specs(tmp_path):
    p = tmp_path / "r.yaml"
    p.write_text("env: hrirobust/AssistiveReacher-v0\nreacher: {train: 36, test: 12}\n")
    spec = read_spec(p)
    alphas = {s: [m["params"]["alpha_h"] for m in spec["members"] if m["split"] == s] for s in ("train", "test")}
    assert len(alphas["train"]) == 36 and len(alphas["test"]) == 12
    assert max(alphas["train"]) <= math.pi / 2 and min(alphas["test"]) >= math.pi / 2
    p.write_text("env: hrirobust/Feeding-v0\npenalties: [3, 3.5, 4]\nseeds: [0, 1]\n")
    assert len(read_spec(p)["members"]) == 6


def test_bad_population_is_a_usage_error(cli, tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("env: hrirobust/ItchScratching-v0\nitch: {regions: [q9]}\n")
    code, _, err = cli("human-cooptimize", "--population", p, "--steps", "10", "--out", tmp_path / "o")
    assert code == 2 and "q9" in err
    code, _, err = cli("human-cooptimize", "--population", tmp_path / "missing.yaml", "--out", tmp_path / "o")
    assert code == 2 and "--population" in err
    p.write_text("env: hrirobust/Reacher-v0\n")
    code, _, err = cli("human-cooptimize", "--population", p, "--out", tmp_path / "o")
    assert code == 2 and "two-agent" in err


def _gl_works() -> bool:
    try:
        import mujoco

        m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
        r = mujoco.Renderer(m, 16, 16)
        r.update_scene(mujoco.MjData(m))
        r.render()
        r.close()
        return True
    except Exception:
        return False


@pytest.mark.parametrize("env_id", ["hrirobust/Feeding-v0", "hrirobust/AssistiveReacher-v0"])
def test_render_writes_a_gif(cli, tmp_path, env_id):
    if "Reacher" not in env_id and not _gl_works():
        code, _, err = cli("render", "--env", env_id, "--steps", "2", "--out", tmp_path / "v.gif")
        assert code == 2 and "MUJOCO_GL" in err
        return
    code, out, err = cli("render", "--env", env_id, "--steps", "3", "--width", "64", "--height", "48",
                         "--out", tmp_path / "v.gif", "--format", "json")
    assert code == 0, err
    assert json.loads(out)["frames"] == 4 and os.path.getsize(tmp_path / "v.gif") > 0
    from PIL import Image

    im = Image.open(tmp_path / "v.gif")
    assert im.size == (64, 48)  # identical frames (nobody moves) may be merged by the GIF writer


def test_render_rejects_bad_outputs(cli, tmp_path):
    code, _, err = cli("render", "--env", "hrirobust/Feeding-v0", "--out", tmp_path / "v.avi")
    assert code == 2 and ".gif" in err
    code, _, err = cli("render", "--env", "hrirobust/Reacher-v0", "--out", tmp_path / "v.gif")
    assert code == 2 and "two-agent" in err


def test_bench_envs_quick(cli, monkeypatch):
    import hrirobust.bench.envs as b

    monkeypatch.setattr(b, "TASKS", ("hrirobust/AssistiveReacher-v0",))
    code, out, _ = cli("bench", "envs", "--quick", "--json")
    assert code == 0
    res = json.loads(out.strip().splitlines()[-1])
    vec, single = res["AssistiveReacher/vector_steps_per_s"], res["AssistiveReacher/single_steps_per_s"]
    assert res["num_envs"] == 8 and vec > 0 and single > 0  # the quick run's batch
    # the reported speedup and simulated time are those of the two measured rates
    assert res["AssistiveReacher/vector_speedup"] == pytest.approx(vec / single, rel=0.02)
    assert res["AssistiveReacher/sim_seconds_per_wall_s"] == pytest.approx(vec * 0.1, abs=0.1)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["hrirobust/ItchScratchingStaticHuman-v0", "hrirobust/FeedingStaticHuman-v0"])
def test_reward_learning_verbs_run_on_static_human_envs(cli, tmp_path, env_id):
    code, _, err = cli("policy-train", "--env", env_id, "--reward", "true", "--steps", "256", "--num-envs", "4",
                       "--set", "ppo.n_steps=32", "--set", "eval_episodes=1", "--out", tmp_path / "pt")
    assert code == 0, err
    code, _, err = cli("prefs-generate", "--policy", tmp_path / "pt", "--size", "6", "--val", "4", "--test", "4",
                       "--max-steps", "20", "--out", tmp_path / "prefs")
    assert code == 0, err
    code, _, err = cli("reward-fit", "--prefs", tmp_path / "prefs", "--features", "causal", "--out", tmp_path / "rew")
    assert code == 0, err
