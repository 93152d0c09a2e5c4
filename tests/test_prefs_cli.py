"""End to end through the CLI on tiny budgets: prefs-generate, reward-fit, reward-eval (all modes)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from hrirobust.core.artifacts import load_artifact

ENV = "hrirobust/Reacher-v0"


def save_random_policy(path, obs_dim=10, env_id=ENV):
    import gymnasium as gym

    from hrirobust.rl.policies import Policy, save_policy, space_spec

    obs = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float64)
    act = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    save_policy(path, Policy(space_spec(obs), space_spec(act), (16, 16)), env_id)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A policy, a preference set and two rewards, made once through the CLI."""
    from hrirobust.cli.main import run

    d = tmp_path_factory.mktemp("prefs")
    save_random_policy(d / "pol")
    assert run(["prefs-generate", "--env", ENV, "--policy", str(d / "pol"), "--size", "12", "--val", "6",
                "--test", "6", "--epsilons", "0,0.5,1", "--teacher", "mistakes", "--mistake-eps", "0.2",
                "--seed", "3", "--out", str(d / "prefs")]) == 0
    for view in ("causal", "full"):
        assert run(["reward-fit", "--prefs", str(d / "prefs"), "--features", view, "--hidden", "16,8",
                    "--max-epochs", "3", "--out", str(d / f"rew-{view}")]) == 0
    return d


def test_prefs_generate_artifact(work, cli):
    art = load_artifact(work / "prefs", "preferences")
    m = art.metrics
    assert (m["train/trajectories"], m["val/trajectories"], m["test/trajectories"]) == (12, 6, 6)
    assert (m["train/pairs"], m["test/pairs"]) == (66, 15)
    assert 0.0 <= m["train/disagree_oracle"] <= 0.5
    assert art.meta["env_id"] == ENV and art.meta["teacher"]["mistake_eps"] == 0.2
    eps = art.load_npz("trajectories.npz")["epsilon"]
    assert sorted(set(eps.tolist())) == [0.0, 0.5, 1.0]
    # deterministic under the seed
    code, out, _ = cli("prefs-generate", "--policy", work / "pol", "--size", "12", "--val", "6", "--test", "6",
                       "--epsilons", "0,0.5,1", "--teacher", "mistakes", "--mistake-eps", "0.2", "--seed", "3",
                       "--out", work / "prefs2", "--format", "json")
    assert code == 0 and json.loads(out)["train pairs"] == 66
    a = load_artifact(work / "prefs").load_npz("pairs.npz")
    b = load_artifact(work / "prefs2").load_npz("pairs.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_prefs_generate_checkpoints(work, cli):
    save_random_policy(work / "pol-b")
    code, _, err = cli("prefs-generate", "--source", "checkpoints", "--policy", work / "pol", "--policy",
                       work / "pol-b", "--size", "6", "--val", "2", "--test", "2", "--out", work / "ck")
    assert code == 0, err
    assert load_artifact(work / "ck").metrics["train/pairs"] == 15


def test_reward_fit_metrics(work):
    for view, n in (("causal", 5), ("full", 13)):
        art = load_artifact(work / f"rew-{view}", "reward")
        assert len(art.meta["columns"]) == n
        for k in ("train/accuracy", "val/accuracy", "test/accuracy", "train/loss", "val/loss", "test/loss"):
            assert k in art.metrics


def test_reward_eval_modes(work, cli):
    code, out, err = cli("reward-eval", "accuracy", "--reward", work / "rew-causal", "--prefs", work / "prefs",
                         "--split", "all", "--format", "json")
    assert code == 0, err
    assert 0 <= json.loads(out)["test/accuracy"] <= 1
    code, out, err = cli("reward-eval", "epic", "--reward", work / "rew-full", "--reward", "true",
                         "--coverage", work / "prefs", "--coverage", work / "pol", "--episodes", "4",
                         "--out", work / "ev" / "epic", "--format", "json")
    assert code == 0, err
    res = json.loads(out)
    dists = [v for k, v in res.items() if k.startswith("epic/")]
    assert len(dists) == 2 and all(0 <= v <= 1 for v in dists)
    code, out, err = cli("reward-eval", "kl", "--reward", work / "rew-full", "--trajectories", work / "prefs", "--trajectories", work / "pol",
                         "--episodes", "6", "--set", "kl.hidden=16,16", "--set", "kl.max_epochs=3",
                         "--out", work / "ev" / "kl", "--format", "json")
    assert code == 0, err
    assert "kl/kl" in json.loads(out)
    code, _, err = cli("reward-eval", "saliency", "--reward", work / "rew-full", "--trajectories", work / "pol",
                       "--episodes", "1", "--out", work / "sal")
    assert code == 0, err
    art = load_artifact(work / "sal", "reward-eval")
    assert {"saliency.png", "spread.png", "saliency.npz"} <= set(art.manifest["files"])
    assert art.load_npz("saliency.npz")["saliency"].shape == (50, 13)
    code, out, err = cli("reward-eval", "returns", "--reward", work / "rew-full", "--trajectories", work / "pol",
                         "--trajectories", work / "prefs", "--episodes", "3", "--out", work / "ev" / "ret",
                         "--format", "json")
    assert code == 0, err
    res = json.loads(out)
    assert res["pol/episodes"] == 3 and "prefers pol over prefs" in res
    code, out, err = cli("reward-table", "--eval", work / "ev", "--out", work / "table.md")
    assert code == 0, err
    assert out == (work / "table.md").read_text()
    table = (work / "table.md").read_text()
    assert "| rew-full | fast (standardised) | full | mistakes (mistake_eps 0.2) | 1 |" in table
    assert "thesis Table 3.1, Reacher" in table and "Feeding" not in table
    assert "| rew-full |" in table.split("EPIC")[1]
    code, out, err = cli("reward-table", "--eval", work / "ev", "--per-seed")
    assert code == 0, err
    assert "| rew-full | fast (standardised) | full | mistakes (mistake_eps 0.2) | 1 |" in out

    # the preference set's section (thesis Table 3.5): the share of training labels against the oracle
    pct = 100 * load_artifact(work / "prefs").metrics["train/disagree_oracle"]
    assert f"| rew-full | mistakes (mistake_eps 0.2) | 12 | 66 | {pct:.3f} |" in table
    # EPIC between two learned rewards (Table 3.7's off-diagonal) is a table of its own, not a row's
    code, _, err = cli("reward-eval", "epic", "--reward", work / "rew-full", "--reward", work / "rew-causal",
                       "--coverage", work / "prefs", "--episodes", "4", "--out", work / "ev" / "epic-pair")
    assert code == 0, err
    code, out, err = cli("reward-table", "--eval", work / "ev", "--plot", work / "fig.png", "--format", "json")
    assert code == 0, err
    rec = json.loads(out)
    d = load_artifact(work / "ev" / "epic-pair").metrics["epic/rew-full~rew-causal@prefs"]
    assert f"| rew-full | rew-causal | 1 | prefs: {d:.3f} |" in rec["table"]
    # its Table 3.1, EPIC and (Reacher) joint-speed rows, once each
    assert rec["table"].count("| rew-full | fast (standardised) |") == 3
    assert "| reward | mode | mean joint speed, rad/s (pref / gt) |" in rec["table"]
    assert "| rew-causal |" not in rec["table"].split("EPIC to true")[0]  # no row from the pair evaluation
    assert (work / "fig.png").read_bytes()[:4] == b"\x89PNG" and rec["plot"] == str(work / "fig.png")
    code, _, err = cli("reward-table", "--eval", work / "ev", "--plot", work / "fig.pdf")
    assert code == 2 and "--plot" in err and not (work / "fig.pdf").exists()


def test_bad_inputs_exit_2(work, cli, tmp_path):
    from hrirobust.prefs.dataset import load_dataset, save_dataset

    # a preference set from another env
    ds = load_dataset(work / "prefs")
    other = dataclasses.replace(ds, trajectories=dataclasses.replace(ds.trajectories, env_id="hrirobust/LunarLander-v0"))
    save_dataset(tmp_path / "lunar", other)
    code, _, err = cli("reward-fit", "--prefs", tmp_path / "lunar", "--env", ENV, "--out", tmp_path / "r")
    assert code == 2 and "LunarLander" in err and "\n" not in err.strip()
    code, _, err = cli("reward-eval", "accuracy", "--reward", work / "rew-full", "--prefs", tmp_path / "lunar")
    assert code == 2 and "LunarLander" in err
    # a feature name that does not exist
    code, _, err = cli("reward-fit", "--prefs", work / "prefs", "--features", "diff_x,elbow", "--out", tmp_path / "r")
    assert code == 2 and "'elbow'" in err and "--features" in err
    # a policy of the wrong observation size
    save_random_policy(tmp_path / "bad-pol", obs_dim=8)
    code, _, err = cli("prefs-generate", "--policy", tmp_path / "bad-pol", "--size", "4", "--val", "2",
                       "--test", "2", "--out", tmp_path / "p")
    assert code == 2 and "size 8" in err
    code, _, err = cli("prefs-generate", "--policy", work / "pol", "--teacher", "lazy", "--out", tmp_path / "p")
    assert code == 2 and "--teacher" in err
    code, _, err = cli("reward-eval", "nope")
    assert code == 2 and "choose one of" in err
    code, _, err = cli("reward-eval", "table")
    assert code == 2 and "reward-table" in err
    code, _, err = cli("reward-eval", "kl", "--trajectories", work / "prefs", "--trajectories", work / "pol",
                       "--set", "kl.lr=0")
    assert code == 2 and "'lr'" in err
    code, _, err = cli("reward-eval", "kl", "--trajectories", work / "prefs", "--trajectories", work / "pol",
                       "--set", "kl_hidden=8")
    assert code == 2 and "unknown config key 'kl_hidden'" in err
    code, _, err = cli("reward-eval", "saliency", "--reward", work / "rew-full", "--trajectories", work / "pol")
    assert code == 2 and "--out" in err
    code, _, err = cli("reward-eval", "epic", "--reward", work / "rew-full", "--coverage", work / "prefs",
                       "--trajectories", work / "pol", "--out", tmp_path / "unused")
    assert code == 2 and "does not read --trajectories" in err and not (tmp_path / "unused").exists()
    code, _, err = cli("reward-table", "--eval", tmp_path / "nothing")
    assert code == 2 and "--eval" in err


def test_help_has_examples(cli):
    for verb in ("prefs-generate", "reward-fit", "reward-eval", "reward-table"):
        code, out, _ = cli(verb, "--help")
        assert code == 0 and "Example: hrirobust" in out


def test_learned_reward_plugs_into_policy_train(work, cli):
    code, out, err = cli("policy-train", "--env", ENV, "--reward", work / "rew-causal", "--steps", "256",
                         "--num-envs", "4", "--set", "ppo.minibatch_size=64", "--set", "eval_episodes=2",
                         "--fresh", "--out", work / "pref", "--format", "json")
    assert code == 0, err
    res = json.loads(out)
    assert res["reward"] == str(work / "rew-causal") and "eval_learned_return_mean" in res


def test_prefs_from_trajectories(cli, tmp_path):
    from synthetic_prefs import synthetic_trajectories

    from hrirobust.core.trajectories import save_trajectories

    save_trajectories(tmp_path / "t", synthetic_trajectories(30, 6, np.random.default_rng(0)))
    code, _, err = cli("prefs-generate", "--source", "trajectories", "--trajectories", tmp_path / "t",
                       "--size", "10", "--val", "4", "--test", "4", "--teacher", "equal", "--out", tmp_path / "p")
    assert code == 0, err
    assert load_artifact(tmp_path / "p").metrics["train/pairs"] == 45
    code, _, err = cli("prefs-generate", "--source", "trajectories", "--trajectories", tmp_path / "t",
                       "--size", "L", "--out", tmp_path / "p2")
    assert code == 2 and "needs 444" in err


def test_prefs_generate_takes_the_policys_env_with_set(cli, tmp_path):
    import gymnasium as gym

    from hrirobust.rl.policies import Policy, save_policy, space_spec

    obs = gym.spaces.Box(-np.inf, np.inf, (8,), np.float32)
    save_policy(tmp_path / "lunar-pol", Policy(space_spec(obs), space_spec(gym.spaces.Discrete(4)), (8, 8)),
                "hrirobust/LunarLander-v0")
    code, _, err = cli("prefs-generate", "--policy", tmp_path / "lunar-pol", "--set", "seed=5", "--size", "4",
                       "--val", "2", "--test", "2", "--max-steps", "20", "--out", tmp_path / "p")
    assert code == 0, err
    assert load_artifact(tmp_path / "p", "preferences").meta["env_id"] == "hrirobust/LunarLander-v0"
    # an env named by --set wins over the policy's (and the mismatch is then the usual error)
    code, _, err = cli("prefs-generate", "--policy", tmp_path / "lunar-pol", "--set", f"env={ENV}", "--size", "4",
                       "--val", "2", "--test", "2", "--max-steps", "20", "--out", tmp_path / "q")
    assert code == 2 and not (tmp_path / "q").exists()
