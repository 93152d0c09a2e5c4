"""policy-train / policy-eval / policy-rollout end to end through the CLI, on tiny budgets."""

from __future__ import annotations

import json
import sys
import types

import numpy as np
import pytest
from helpers import one_line_error

from hrirobust.core.trajectories import load_trajectories
from hrirobust.rl.policies import load_policy

ENV = "hrirobust/Reacher-v0"


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from hrirobust.cli.main import run

    out = tmp_path_factory.mktemp("rl") / "pol"
    rc = run(["policy-train", "--env", ENV, "--reward", "true", "--steps", "2048", "--num-envs", "8",
              "--set", "ppo.n_steps=64", "--set", "ppo.hidden=[16,16]", "--set", "eval_episodes=4", "--out", str(out),
              "--format", "json"])
    assert rc == 0
    return out


def test_policy_train_writes_a_policy_artifact(trained):
    manifest = json.loads((trained / "manifest.json").read_text())
    assert manifest["kind"] == "policy"
    assert manifest["metrics"]["env_steps"] == 2048
    assert manifest["config"]["ppo"]["gamma"] == 0.9  # Reacher preset (the ppo section)
    assert manifest["config"]["ppo"]["hidden"] == [16, 16]
    assert (trained / "train.csv").exists()
    assert not (trained.parent / "pol.ckpt").exists()
    assert load_policy(trained).env_id == ENV


def test_policy_eval_prints_and_writes_table(cli, trained, tmp_path):
    code, out, err = cli("policy-eval", "--policy", trained, "--episodes", "5", "--out", tmp_path / "e.json",
                         "--format", "json")
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    assert row["episodes"] == 5 and "true_return_std" in row and "success_rate" in row
    assert json.loads((tmp_path / "e.json").read_text())["true_return_mean"] == row["true_return_mean"]


def test_policy_rollout_writes_trajectories(cli, trained, tmp_path):
    code, _, err = cli("policy-rollout", "--policy", trained, "--episodes", "3", "--epsilon", "0,1",
                       "--out", tmp_path / "tr", "--seed", "1")
    assert code == 0, err
    trajs = load_trajectories(tmp_path / "tr")
    assert len(trajs) == 6 and sorted(set(trajs.epsilon)) == [0.0, 1.0]
    assert trajs.features.shape[-1] == 13


@pytest.mark.slow
def test_policy_rollout_renders_a_gif(cli, trained, tmp_path):
    code, _, err = cli("policy-rollout", "--policy", trained, "--episodes", "1", "--out", tmp_path / "tr",
                       "--video", tmp_path / "ep.gif")
    assert code == 0, err
    assert (tmp_path / "ep.gif").stat().st_size > 1000


def test_policy_train_uses_a_learned_reward(cli, tmp_path, monkeypatch):
    calls = []

    def load_reward_fn(path, env_id):
        assert env_id == ENV

        def fn(obs, action, next_obs, features):
            calls.append(features.shape)
            return -np.abs(features[:, 0])

        return fn

    fake = types.ModuleType("hrirobust.reward.model")
    fake.load_reward_fn = load_reward_fn
    monkeypatch.setitem(sys.modules, "hrirobust.reward.model", fake)
    (tmp_path / "rew").mkdir()
    (tmp_path / "rew" / "manifest.json").write_text("{}")
    code, out, err = cli("policy-train", "--env", ENV, "--reward", tmp_path / "rew", "--steps", "1024",
                         "--num-envs", "8", "--set", "ppo.n_steps=64", "--set", "eval_episodes=2",
                         "--out", tmp_path / "pol", "--format", "json")
    assert code == 0, err
    assert calls and calls[0] == (8, 13)
    row = json.loads(out.strip().splitlines()[-1])
    assert "eval_learned_return_mean" in row


@pytest.mark.parametrize("args, needle", [
    (["policy-train", "--env", "hrirobust/Nope-v0", "--steps", "64"], "--env"),
    (["policy-train", "--env", ENV, "--reward", "/no/such/reward", "--steps", "64"], "--reward"),
    (["policy-train", "--env", ENV, "--set", "ppo.lr=-1"], "lr"),
    (["policy-train", "--env", ENV, "--set", "bogus=1"], "bogus"),
])
def test_policy_train_bad_input_exits_2(cli, tmp_path, args, needle):
    code, _, err = cli(*args, "--out", tmp_path / "p")
    one_line_error(code, err, needle)


def test_policy_rollout_bad_epsilon_and_video(cli, trained, tmp_path):
    code, _, err = cli("policy-rollout", "--policy", trained, "--epsilon", "2", "--out", tmp_path / "t")
    assert code == 2 and "--epsilon" in err
    code, _, err = cli("policy-rollout", "--policy", trained, "--video", tmp_path / "v.avi", "--out", tmp_path / "t")
    assert code == 2 and "--video" in err
    code, _, err = cli("policy-eval", "--policy", tmp_path / "missing")
    assert code == 2 and "--policy" in err


def test_policy_train_refuses_a_foreign_out_dir_before_training(cli, tmp_path):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    code, _, err = cli("policy-train", "--env", ENV, "--steps", "64", "--out", tmp_path / "busy")
    assert code == 2 and "--out" in err


def test_policy_train_resumes_after_a_kill(cli, tmp_path, monkeypatch):
    import hrirobust.rl.ppo as ppo

    real = ppo.train_ppo
    args = ["policy-train", "--env", ENV, "--steps", "2048", "--num-envs", "8", "--set", "ppo.n_steps=32",
            "--set", "ppo.checkpoint_every=2", "--set", "eval_episodes=0", "--out", tmp_path / "pol", "--format", "json"]

    def killed(*a, **kw):
        def cb(it, row):
            if it == 5:
                raise KeyboardInterrupt
        return real(*a, **kw, callback=cb)

    monkeypatch.setattr("hrirobust.rl.train.train_ppo", killed)
    code, _, _ = cli(*args)
    assert code != 0 and (tmp_path / "pol.ckpt" / "manifest.json").exists()
    assert not (tmp_path / "pol").exists()
    monkeypatch.setattr("hrirobust.rl.train.train_ppo", real)
    code, out, err = cli(*args)
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    assert row["resumed_from_iteration"] == 4 and row["env_steps"] == 2048
    assert not (tmp_path / "pol.ckpt").exists()


def test_write_video_mp4_round_trips_odd_sized_frames(tmp_path):
    import imageio.v2 as imageio

    from hrirobust.rl.rollout import write_video

    frames = [np.full((33, 47, 3), 20 * i, dtype=np.uint8) for i in range(10)]  # odd sizes: padded to even
    assert write_video(tmp_path / "v.mp4", frames, fps=10) == 10
    back = [f for f in imageio.get_reader(tmp_path / "v.mp4")]  # list() trips on len() == inf
    assert len(back) == 10 and back[0].shape == (34, 48, 3)
    assert abs(float(back[5].mean()) - 100) < 6 and abs(float(back[9].mean()) - 180) < 6
    assert [p.name for p in tmp_path.iterdir()] == ["v.mp4"]  # no temporary file left behind


def test_policy_rollout_renders_a_mujoco_mp4(cli, trained, tmp_path):
    import imageio.v2 as imageio

    code, out, err = cli("policy-rollout", "--policy", trained, "--episodes", "1", "--out", tmp_path / "tr",
                         "--video", tmp_path / "ep.mp4", "--format", "json")
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    reader = imageio.get_reader(tmp_path / "ep.mp4")
    frames = [f for f in reader]
    assert reader.get_meta_data()["codec"] == "h264"
    assert len(frames) == row["video_frames"] == 51  # reset frame + 50 steps
    assert frames[0].std() > 5  # a rendered scene, not a blank frame


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # gymnasium viewer __del__ after a failed GL init
def test_video_render_failure_is_one_line_usage_error(cli, trained, tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "no-such-backend")
    code, _, err = cli("policy-rollout", "--policy", trained, "--episodes", "1", "--out", tmp_path / "tr",
                       "--video", tmp_path / "ep.mp4")
    one_line_error(code, err, "MUJOCO_GL", "--video")
    assert not (tmp_path / "ep.mp4").exists()


@pytest.mark.skipif(not __import__("hrirobust.envs.lunar", fromlist=["x"]).box2d_available(), reason="needs Box2D")
def test_lunar_lander_trains_rolls_out_and_renders(cli, tmp_path):
    import imageio.v2 as imageio

    pol = tmp_path / "lunar"
    code, out, err = cli("policy-train", "--env", "hrirobust/LunarLander-v0", "--reward", "true", "--steps", "512",
                         "--num-envs", "4", "--set", "ppo.n_steps=128", "--set", "eval_episodes=2", "--out", pol,
                         "--format", "json")
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    assert row["env_steps"] == 512 and "eval_true_return_mean" in row
    p = load_policy(pol)
    assert p.discrete and p.env_id == "hrirobust/LunarLander-v0"
    code, out, err = cli("policy-rollout", "--policy", pol, "--episodes", "2", "--out", tmp_path / "tr",
                         "--video", tmp_path / "ep.mp4", "--max-steps", "60", "--format", "json")
    assert code == 0, err
    trajs = load_trajectories(tmp_path / "tr")
    assert trajs.features.shape[-1] == 9 and trajs.actions.dtype.kind == "i"
    frames = [f for f in imageio.get_reader(tmp_path / "ep.mp4")]
    assert frames[0].shape == (400, 600, 3) and len(frames) >= 2


def test_policy_train_warm_starts_from_init(cli, trained, tmp_path):
    """--init starts from the artifact's weights and observation statistics: with a vanishing lr they stay."""
    code, _, err = cli("policy-train", "--env", ENV, "--init", trained, "--steps", "512", "--num-envs", "8",
                       "--set", "ppo.n_steps=64", "--set", "ppo.hidden=[16,16]", "--set", "ppo.lr=1e-12",
                       "--set", "eval_episodes=0", "--out", tmp_path / "ft")
    assert code == 0, err
    a, b = load_policy(trained), load_policy(tmp_path / "ft")
    sa, sb = a.state_dict(), b.state_dict()
    for k in sa:
        if not k.startswith("obs_"):
            assert np.allclose(sa[k].numpy(), sb[k].numpy(), atol=1e-8), k
    assert float(sb["obs_count"]) > float(sa["obs_count"])  # statistics carried on, then updated
    manifest = json.loads((tmp_path / "ft" / "manifest.json").read_text())
    assert manifest["config"]["init"] == str(trained)


@pytest.mark.parametrize("extra, needle", [
    (["--set", "ppo.hidden=[16,16]", "--env", "hrirobust/LunarLander-v0"], "not hrirobust/LunarLander-v0"),
    (["--set", "ppo.hidden=[32,32]"], "hidden"),
])
def test_policy_train_init_mismatch_exits_2(cli, trained, tmp_path, extra, needle):
    args = ["policy-train", "--env", ENV, "--init", trained, "--steps", "64", "--out", tmp_path / "x", *extra]
    code, _, err = cli(*args)
    assert code == 2 and needle in err, err
    assert not (tmp_path / "x").exists()


def test_flat_ppo_keys_are_deprecated_aliases_of_the_ppo_section(tmp_path):
    """policy-train took PPO keys at the top level before its `ppo:` section; they still work, for
    one release, with a warning naming the new key (file and --set alike)."""
    import warnings

    from hrirobust.rl.train import resolve_train_config

    (tmp_path / "c.yaml").write_text("gamma: 0.5\nppo:\n  epochs: 3\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cfg = resolve_train_config(tmp_path / "c.yaml", ["lr=0.001", "ppo.n_steps=16"], env=ENV, total_steps=4096)
    assert (cfg.ppo.gamma, cfg.ppo.epochs, cfg.ppo.lr, cfg.ppo.n_steps, cfg.ppo.total_steps) == (0.5, 3, 0.001, 16, 4096)
    assert cfg.ppo.num_envs == 64  # the Reacher preset, under the file and --set
    said = sorted(str(w.message) for w in caught if issubclass(w.category, FutureWarning))
    assert said == ["config key 'gamma' (from --config " + str(tmp_path / "c.yaml") + ") is deprecated: use 'ppo.gamma'",
                    "config key 'lr' (from --set) is deprecated: use 'ppo.lr'"]


def test_a_deprecated_key_warns_in_one_line_and_still_trains(cli, tmp_path):
    code, _, err = cli("policy-train", "--env", ENV, "--steps", "64", "--num-envs", "2", "--set", "n_steps=32",
                       "--set", "ppo.hidden=[8]", "--set", "eval_episodes=0", "--out", tmp_path / "p")
    assert code == 0, err
    assert "hrirobust: warning: config key 'n_steps' (from --set) is deprecated: use 'ppo.n_steps'" in err.splitlines()
