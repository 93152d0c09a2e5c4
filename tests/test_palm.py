"""PALM (thesis ch. 5): the history window, the encoders, the expert observation, adaptation and
the verbs end to end on a tiny reacher population."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from helpers import make_population, one_line_error, tiny_cooptimize_args

from hrirobust.envs.assistive.reacher2d import AssistiveReacherVecEnv
from hrirobust.palm.history import HistoryVecEnv, WindowLayout
from hrirobust.palm.model import METHODS, PalmPolicy, pred_loss

POP = "env: hrirobust/AssistiveReacher-v0\npenalties: [3.0]\nreacher: {train: 2, test: 1}\n"
ACT = {"type": "box", "shape": [2], "low": [-1.0, -1.0], "high": [1.0, 1.0]}


@pytest.fixture(scope="module")
def population(tmp_path_factory):
    return make_population(tmp_path_factory.mktemp("palm-pop"), POP, *tiny_cooptimize_args(80, 20))


TINY = ["--steps", "320", "--num-envs", "4", "--set", "ppo.n_steps=40", "--set", "ppo.minibatch_size=80",
        "--set", "ppo.epochs=1", "--set", "ppo.hidden=16"]


@pytest.fixture(scope="module")
def model(population, tmp_path_factory):
    from hrirobust.cli.main import run

    out = tmp_path_factory.mktemp("palm-model") / "palm"
    assert run(["palm-train", "--population", str(population), "--method", "palm", *TINY, "--out", str(out)]) == 0
    return out


def test_history_window_zeroes_current_actions_and_restarts_per_episode():
    env = HistoryVecEnv(AssistiveReacherVecEnv(2, max_episode_steps=3), window=4)
    L = env.layout
    assert L.entry == 11 + 2 + 2 + 1 and env.single_observation_space["robot"].shape == (L.dim,)
    obs, _ = env.reset(seed=0)
    w = L.unflatten(obs["robot"])
    assert (w[:, :3] == 0).all() and (w[:, 3, 11:15] == 0).all() and (w[:, 3, -1] == 1).all()
    o0 = w[:, 3, :11].copy()
    rng = np.random.default_rng(0)
    a_r, a_h = rng.uniform(-1, 1, (2, 2)), rng.uniform(-1, 1, (2, 2))
    h0 = env.env.h.copy()
    obs, *_ = env.step({"robot": a_r, "human": a_h})
    w = L.unflatten(obs["robot"])
    np.testing.assert_allclose(w[:, 2, :11], o0)
    # the step's actions are in the previous entry; the human's as the change of its position
    np.testing.assert_allclose(w[:, 2, 11:13], (env.env.h - h0) / env.env.human_pose_scale)
    assert not np.allclose(w[:, 2, 11:13], a_h)
    np.testing.assert_allclose(w[:, 2, 13:15], a_r)
    assert (w[:, 3, 11:15] == 0).all()  # the current step's actions are not known yet
    np.testing.assert_allclose(w[:, 3, :11], env.env._observe()["robot"])
    for _ in range(2):
        obs, _, _, trunc, info = env.step({"robot": a_r, "human": a_h})
    assert trunc.all()
    fin = L.unflatten(info["final_obs"]["robot"])
    assert (fin[:, :, -1] == 1).all()  # the finished episode's last window: 4 real entries
    w = L.unflatten(obs["robot"])
    assert (w[:, :3] == 0).all() and (w[:, 3, -1] == 1).all()  # a new episode's window


@pytest.mark.parametrize("method", METHODS)
def test_encoder_sees_only_the_window(method):
    """The tail (the human's action of the current step, the expert action, the reward) never
    reaches the encoder or the policy; the current observation does (but for LILI/RILI, whose
    target it is)."""
    layout = WindowLayout(11, 2, 2, 4)
    torch.manual_seed(0)
    p = PalmPolicy(method, layout, 3 if method.startswith("rma") else 0, ACT, hidden=(16,))
    if method.startswith("rma"):
        p.phase.fill_(2)  # deployed RMA reads the window (phase 1 reads the given ID by design)
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(5, p.obs_dim))
    z0, a0 = p.latent(obs), p.act(obs)
    tail = obs.copy()
    tail[:, layout.dim:] = rng.normal(size=(5, p.obs_dim - layout.dim)) * 10
    np.testing.assert_allclose(p.latent(tail), z0, atol=1e-6)
    np.testing.assert_allclose(p.act(tail), a0, atol=1e-6)
    np.testing.assert_allclose(p.act(obs[:, :layout.dim]), p.act(np.concatenate(
        [obs[:, :layout.dim], np.zeros((5, p.obs_dim - layout.dim))], 1)), atol=1e-6)  # deployment pads
    cur = obs.copy()
    cur[:, layout.current] += 3.0
    if method in ("lili", "rili"):
        np.testing.assert_allclose(p.latent(cur), z0, atol=1e-6)
    else:
        assert not np.allclose(p.latent(cur), z0)


def test_expert_observation_rebuild_matches_what_the_itch_expert_saw():
    from hrirobust.envs.assistive.itch import ItchScratchingVecEnv
    from hrirobust.palm.envs import expert_obs

    seen = ItchScratchingVecEnv(3, itch_s=0.7, itch_theta=-1.5708)  # as in co-optimisation: it sees the itch
    blind = ItchScratchingVecEnv(3, itch_s=0.7, itch_theta=-1.5708, robot_observes_target=False)
    o_seen, _ = seen.reset(seed=4)
    o_blind, _ = blind.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(3):
        np.testing.assert_allclose(expert_obs("itch", o_blind["robot"], blind.hidden_params(), 30), o_seen["robot"],
                                   atol=1e-9)
        act = {"robot": rng.uniform(-1, 1, (3, 7)), "human": rng.uniform(-1, 1, (3, 10))}
        o_seen = seen.step(act)[0]
        o_blind = blind.step(act)[0]
    # the reacher's experts saw the robot observation itself
    x = rng.normal(size=(2, 11))
    assert expert_obs("reacher", x, {}, 11) is x


def test_training_tail_holds_each_rows_expert_action_on_the_learners_state(population):
    from hrirobust.humans.population import load_population
    from hrirobust.palm.envs import build_train_env

    members, _ = load_population(population)
    train = [m for m in members if m["split"] == "train"]
    env = build_train_env("hrirobust/AssistiveReacher-v0", {}, train, 6, 4, "palm", 0)
    obs, info = env.reset(seed=0)
    L, T = env.layout, env.tail
    for _ in range(3):
        idx = env.mixture.partner_index
        cur = obs[:, L.current]
        want = np.stack([train[m]["robot"].act(cur[i:i + 1])[0] for i, m in enumerate(idx)])
        np.testing.assert_allclose(obs[:, L.dim + T.expert.start:L.dim + T.expert.stop], want, atol=1e-5)
        assert (obs[:, L.dim + T.human.start:L.dim + T.human.stop] == 0).all()  # not known before the step
        obs, _, _, _, info = env.step(np.zeros((6, 2)))
        # the step's late target (the human's displacement over it) is what the next window records
        s, e, v = info["late_obs"]
        assert (s, e) == (L.dim + T.human.start, L.dim + T.human.stop)
        np.testing.assert_allclose(L.unflatten(obs[:, :L.dim])[:, -2, 11:13], v, atol=1e-12)


def test_two_human_toy_latent_separates_the_humans():
    """Two humans with opposite habits (one pushes +0.5, the other -0.5, with noise): the decoder
    sees only z, so fitting L_pred must put the two humans in two separate clusters of z."""
    layout = WindowLayout(2, 1, 1, 4)
    torch.manual_seed(0)
    p = PalmPolicy("palm", layout, 0, {"type": "box", "shape": [1], "low": [-1.0], "high": [1.0]}, hidden=(8,))
    p.normalize_obs = False
    rng = np.random.default_rng(0)
    n = 512
    sign = np.where(rng.random(n) < 0.5, 1.0, -1.0)
    win = np.zeros((n, 4, layout.entry))
    win[:, :, :2] = rng.uniform(-1, 1, (n, 4, 2))  # observations say nothing about who it is
    win[:, :3, 2] = 0.5 * sign[:, None] + 0.1 * rng.normal(size=(n, 3))  # past human actions
    win[:, :3, 3] = rng.uniform(-1, 1, (n, 3))
    win[:, :, -1] = 1.0
    tail = np.zeros((n, p.tail.dim))
    tail[:, p.tail.human] = (0.5 * sign)[:, None]  # the current step's action: the target
    raw = torch.tensor(np.concatenate([win.reshape(n, -1), tail], 1), dtype=torch.float32)
    opt = torch.optim.Adam(list(p.encoder_parameters()) + list(p.decoder_parameters()), lr=1e-2)
    for _ in range(200):
        loss = pred_loss(p, raw, raw, c_kl=0.01)
        opt.zero_grad()
        loss.backward()
        opt.step()
    z = p.latent(raw.numpy())
    a, b = z[sign > 0], z[sign < 0]
    axis = a.mean(0) - b.mean(0)
    pa, pb = a @ axis, b @ axis
    gap = (pa.mean() - pb.mean()) / np.sqrt(0.5 * (pa.var() + pb.var()))
    assert float(loss.detach()) < 0.05 and gap > 4.0, (float(loss.detach()), gap)
    assert pa.min() > pb.max()  # no episode of one human falls among the other's


def test_adaptation_changes_only_encoder_and_decoder(population, model):
    from hrirobust.humans.population import load_member
    from hrirobust.palm import load_model
    from hrirobust.palm.evaluate import AdaptConfig, adapt

    policy, wrap, meta = load_model(model)
    member = load_member(population, "test0-cp3-s0")
    new, rep = adapt(policy, meta, member, AdaptConfig(episodes=4, steps=3, lr=1e-2))
    before, after = policy.state_dict(), new.state_dict()
    enc = {n for n, q in policy.named_parameters() if any(q is e for e in policy.encoder_parameters() + policy.decoder_parameters())}
    assert enc and 1 <= rep["chosen_step"] <= 3
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and changed <= enc, changed - enc
    assert isinstance(wrap(AssistiveReacherVecEnv(1)), HistoryVecEnv)


def test_the_thesis_config_builds_a_six_layer_encoder_that_trains_and_reloads(population, tmp_path):
    from pathlib import Path

    from hrirobust.cli.main import run
    from hrirobust.palm import load_model

    cfg = Path(__file__).parents[1] / "docs" / "configs" / "palm-thesis.yaml"
    out = tmp_path / "thesis"
    assert run(["palm-train", "--population", str(population), "--config", str(cfg), "--steps", "160", "--split", "train,test",
                "--num-envs", "4", "--set", "ppo.n_steps=40", "--set", "ppo.minibatch_size=80", "--set", "ppo.epochs=1",
                "--out", str(out)]) == 0
    policy, _, meta = load_model(out)
    assert policy.gru.num_layers == 6 and policy.enc_layers == 6 and policy.latent_dim == 4
    assert meta["label"] == "palm-thesis"  # palm-eval names its rows so, apart from the default PALM
    assert len(meta["train_members"]) == 3  # --split train,test: every human (Fig. 5.6's didactic run)
    obs = np.zeros((2, policy.layout.dim))
    assert policy.act(obs).shape == (2, 2)
    with torch.no_grad():  # acting's path (`_features`) agrees with the module's for a deep GRU
        x = policy.norm_obs(obs)
        np.testing.assert_allclose(policy._features(x).numpy(), policy.encode(x)[0].numpy(), atol=1e-6)


def test_palm_eval_says_which_humans_experts_are_below_the_gate(population, model, tmp_path, cli):
    """Issue 33's expert-quality gate: a member whose co-optimised expert succeeds in fewer than
    95% of its episodes is marked in palm-eval's rows and summary, and palm-eval says so."""
    from hrirobust.humans.population import load_population

    members, _ = load_population(population)
    test = [m for m in members if m["split"] == "test"]
    assert all(m["metrics"]["eval_success"] < 0.95 for m in test)  # a tiny co-optimisation
    code, out, err = cli("palm-eval", "--model", str(model), "--population", str(population), "--split", "test",
                         "--episodes", "2", "--out", str(tmp_path / "e.json"))
    assert code == 0, err
    doc = json.loads((tmp_path / "e.json").read_text())
    assert doc["summary"]["experts_below_gate"] == len(test)
    r = doc["members"][0]
    assert r["expert_gate"] is False and r["expert_gate_from"] == "population"
    assert r["expert_gate_success"] == test[0]["metrics"]["eval_success"]
    assert f"{len(test)} of {len(test)} members' experts succeed in fewer than 95%" in " ".join(err.split())
    assert cli("palm-table", "--eval", str(tmp_path / "e.json"), "--out", str(tmp_path / "t.md"))[0] == 0
    assert "humans' experts succeed in fewer than 95%" in (tmp_path / "t.md").read_text()


def test_an_adaptation_anchor_keeps_the_encoding_near_the_unadapted_one(population, model):
    from hrirobust.humans.population import load_member
    from hrirobust.palm import load_model
    from hrirobust.palm.envs import build_train_env
    from hrirobust.palm.evaluate import AdaptConfig, adapt, rollout

    policy, _, meta = load_model(model)
    member = load_member(population, "test0-cp3-s0")
    env = build_train_env(meta["env_id"], meta["env_kwargs"], [member], 4, 4, "palm", 1, experts=False)
    raw, *_ = rollout(policy, env, env.max_episode_steps, seed=1)
    x = policy.norm_obs(raw.reshape(-1, raw.shape[-1]))
    moved = {}
    for anchor in (0.0, 100.0):
        new, rep = adapt(policy, meta, member, AdaptConfig(episodes=4, steps=3, lr=3e-2, anchor=anchor))
        assert rep["anchor"] == anchor
        with torch.no_grad():
            moved[anchor] = float((new.encode(x)[0] - policy.encode(x)[0]).square().sum(-1).mean())
    assert 0 < moved[100.0] < 0.5 * moved[0.0], moved


def test_palm_verbs_end_to_end(population, model, tmp_path):
    from hrirobust.cli.main import run

    spec = f"{population}#test0-cp3-s0"
    assert run(["palm-adapt", "--model", str(model), "--human", spec, "--episodes", "4", "--steps", "2",
                "--out", str(tmp_path / "adapted")]) == 0
    for split, extra in (("train", []), ("test", ["--adapt", "--adapt-episodes", "3", "--adapt-steps", "1"])):
        assert run(["palm-eval", "--model", str(model), "--population", str(population), "--split", split,
                    "--episodes", "3", *extra, "--out", str(tmp_path / f"{split}.json")]) == 0
    doc = json.loads((tmp_path / "test.json").read_text())
    assert doc["label"] == "palm+adapt" and doc["members"][0]["adapt"]["episodes"] == 3
    r = doc["members"][0]
    assert r["normalised"] == pytest.approx((r["return"] - r["return_random"]) / (r["return_expert"] - r["return_random"]))
    assert len(r["latents"]) == 3 and len(r["latents"][0]) == 4
    evals = ["--eval", str(tmp_path / "train.json"), "--eval", str(tmp_path / "test.json")]
    assert run(["palm-table", *evals, "--out", str(tmp_path / "t.md")]) == 0
    assert "| palm |" in (tmp_path / "t.md").read_text()
    folder = tmp_path / "evals"
    folder.mkdir()
    for i, e in enumerate(evals[1::2]):
        (folder / f"{i}.json").write_text(open(e).read())
    assert run(["palm-table", "--eval", str(folder), "--out", str(tmp_path / "t.json")]) == 0
    table = json.loads((tmp_path / "t.json").read_text())
    assert [r["method"] for r in table["rows"]] == ["palm+adapt", "palm"] and table["orderings"] == []
    assert run(["palm-plot", *evals, "--out", str(tmp_path / "z.png")]) == 0
    assert (tmp_path / "z.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("method", ["lili", "mlp"])
def test_adapting_a_model_without_reward_free_prediction_is_a_usage_error(population, tmp_path, capsys, method):
    from hrirobust.cli.main import run

    out = tmp_path / method
    assert run(["palm-train", "--population", str(population), "--method", method, *TINY[:2], "--num-envs", "4",
                "--set", "ppo.n_steps=40", "--set", "ppo.epochs=1", "--set", "ppo.hidden=8", "--out", str(out)]) == 0
    capsys.readouterr()
    code = run(["palm-adapt", "--model", str(out), "--human", f"{population}#test0-cp3-s0", "--out", str(tmp_path / "a")])
    one_line_error(code, capsys.readouterr().err, "not available")
    assert not (tmp_path / "a").exists()


def test_ablation_needs_palm_and_every_method_trains(population, tmp_path, capsys):
    from hrirobust.cli.main import run

    assert run(["palm-train", "--population", str(population), "--method", "rnn", "--ablation", "no-kl",
                "--out", str(tmp_path / "x")]) == 2
    assert "ablation of PALM" in capsys.readouterr().err
    for method, ablation in (("rma-onehot", "none"), ("rili", "none"), ("palm", "frozen")):
        out = tmp_path / f"{method}-{ablation}"
        assert run(["palm-train", "--population", str(population), "--method", method, "--ablation", ablation,
                    *TINY, "--set", "phase2_steps=160", "--set", "pretrain_steps=160", "--out", str(out)]) == 0
        man = json.loads((out / "manifest.json").read_text())
        assert man["kind"] == "palm-model" and man["meta"]["method"] == method


def test_a_loaded_palm_robot_runs_unchanged_in_pair_rollouts_and_fixed_partner_envs(population, model):
    from hrirobust.envs.assistive.wrappers import FixedPartnerVecEnv
    from hrirobust.humans.population import load_member
    from hrirobust.palm import load_model
    from hrirobust.rl.pair_rollout import pair_rollout_env

    policy, wrap, meta = load_model(model)
    member = load_member(population, "test0-cp3-s0")
    env = wrap(AssistiveReacherVecEnv(3, **member["env_kwargs"]))
    trajs = pair_rollout_env(env, policy, member["human"], 4, np.random.default_rng(0))
    assert len(trajs) == 4 and trajs.robot_obs.shape[-1] == policy.layout.dim
    single = FixedPartnerVecEnv(wrap(AssistiveReacherVecEnv(2, **member["env_kwargs"])), "robot", member["human"])
    obs, _ = single.reset(seed=0)
    obs, *_ = single.step(policy.act(obs))
    assert obs.shape == (2, policy.obs_dim) == (2, policy.layout.dim)


def test_with_human_signal_action_a_scripted_humans_push_is_the_prediction_target(population):
    """The first version's observation model (`human_signal="action"`), kept for comparison:
    reacher with human_step 0, L_pred's target is the push the held human will apply (not the
    partner policy's action, which moves nothing), and the next window records it."""
    from hrirobust.envs.assistive.reacher2d import fingertip
    from hrirobust.humans.population import load_population
    from hrirobust.palm.envs import build_train_env

    members, _ = load_population(population)
    train = [m for m in members if m["split"] == "train"]
    env = build_train_env("hrirobust/AssistiveReacher-v0", {"human_step": 0.0, "dynamics": "hold"}, train, 6, 4, "palm", 0,
                          human_signal="action")
    env.reset(seed=0)
    env.base.h[:] = fingertip(env.base.q)  # every row holds its human
    obs, *_ = env.step(np.zeros((6, 2)))
    L, T = env.layout, env.tail
    for _ in range(2):
        human = obs[:, L.dim + T.human.start:L.dim + T.human.stop]
        np.testing.assert_allclose(human, env.base.human_force())
        assert np.linalg.norm(human, axis=1).min() >= 0.5  # k_H >= 0.5 while held
        obs, *_ = env.step(np.zeros((6, 2)))
        np.testing.assert_allclose(L.unflatten(obs[:, :L.dim])[:, -2, 11:13], human, atol=1e-6)


def test_palm_recipes_cover_every_method_ablation_and_seed_and_itch_reuses_a_population(population, tmp_path,
                                                                                         monkeypatch):
    """Both PALM recipes train and evaluate every method (and PALM's ablations) for seeds 0-2; the itch
    recipe's population step copies a population built before (pop_from) instead of co-optimising."""
    import os
    import sys
    from pathlib import Path

    from hrirobust.core.recipes import load_recipe, run_recipe, topological_order

    root = Path(__file__).parents[1] / "recipes"
    labels = ["palm", "palm-no-pred", "palm-no-kl", "palm-frozen"] + [m for m in METHODS if m != "palm"]
    for name in ("palm-reacher.yaml", "palm-itch.yaml"):
        recipe = load_recipe(root / name, {"out": "runs/palm-test"})
        topological_order(recipe)
        steps = {s.name for s in recipe.steps}
        for label in labels:
            for seed in range(3):
                evaluation = f"eval-palm@s{seed}" if label == "palm" else f"eval@{label}-s{seed}"
                assert {f"train@{label}-s{seed}", evaluation} <= steps, (name, label, seed)
        assert "--adapt" in recipe.step("eval-palm@s0").run

    # the itch recipe's train_args reach every training (and only the trainings)
    cap = "--set ppo.max_log_std_start=-2.0 --set ppo.max_log_std=-2.0"
    recipe = load_recipe(root / "palm-itch.yaml", {"out": "runs/palm-test", "train_args": cap})
    trains = [s for s in recipe.steps if s.name.startswith("train@")]
    assert len(trains) == 3 * len(labels) and all(cap in s.run for s in trains)
    assert not any(cap in s.run for s in recipe.steps if not s.name.startswith("train@"))

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PATH", str(Path(sys.executable).parent) + os.pathsep + os.environ["PATH"])
    recipe = load_recipe(root / "palm-itch.yaml", {"out": "it", "pop_from": str(population)})
    [result] = run_recipe(recipe, only="population")
    assert result.status == "ran", result
    assert json.loads((tmp_path / "it/pop/manifest.json").read_text()) == json.loads(
        (population / "manifest.json").read_text())


def test_the_learner_holds_its_log_std_as_the_population_did_unless_told_free(tmp_path):
    """Issue 33 item 5: a population co-optimised with a log-std ceiling (the itch populations'
    -1.5) passes it to palm-train's learner by default; `learner_log_std=free` leaves it to PPO."""
    import torch

    from hrirobust.cli.main import run
    from hrirobust.palm.artifact import load_model

    held = make_population(tmp_path, POP, *tiny_cooptimize_args(80, 20, "--set", "ppo.max_log_std_start=-1.5",
                                                                  "--set", "ppo.max_log_std=-1.5"))
    for how, capped in (("population", True), ("free", False)):
        out = tmp_path / f"palm-{how}"
        assert run(["palm-train", "--population", str(held), "--method", "mlp", *TINY,
                    "--set", f"learner_log_std={how}", "--out", str(out)]) == 0
        policy, _, _ = load_model(out)
        cfg = json.loads((out / "manifest.json").read_text())["config"]
        assert (cfg["ppo"]["max_log_std"] == -1.5) is capped
        assert bool((policy.log_std <= -1.5 + 1e-6).all()) is capped
        assert torch.isfinite(policy.log_std).all()


def test_labels_name_the_rows_and_an_ordering_can_be_asked_for(population, model, tmp_path, cli):
    """Two settings of one method tabulate apart (palm-eval --label, or the model's palm-train
    label), and palm-table --ordering tests an ordering of any two labels over seeds."""
    for label, name in ((None, "palm.json"), ("palm-x", "x.json")):
        args = ["--label", label] if label else []
        code, out, err = cli("palm-eval", "--model", str(model), "--population", str(population), "--split", "test",
                             "--episodes", "2", *args, "--out", str(tmp_path / name), "--format", "json")
        assert code == 0, err
        assert json.loads(out)["label"] == (label or "palm")
    evals = ["--eval", str(tmp_path / "palm.json"), "--eval", str(tmp_path / "x.json")]
    code, _, err = cli("palm-table", *evals, "--ordering", "palm-x>palm", "--out", str(tmp_path / "t.json"))
    assert code == 0, err
    table = json.loads((tmp_path / "t.json").read_text())
    assert {r["method"] for r in table["rows"]} == {"palm", "palm-x"}
    (row,) = table["orderings"]  # palm-x is no thesis method: only the ordering asked for
    assert (row["better"], row["worse"], row["seeds"]) == ("palm-x", "palm", 1)
    assert row["diff_mean"] == 0.0 and row["holds"] is False  # one model under two names
    for bad, needle in ((["--ordering", "palm"], "BETTER>WORSE"), (["--ordering", "nope>palm"], "labelled nope"),
                        (["--ordering", "a b>palm"], "letters, digits")):
        code, _, err = cli("palm-table", *evals, *bad, "--out", str(tmp_path / "bad.md"))
        one_line_error(code, err, needle)
        assert not (tmp_path / "bad.md").exists()
    code, _, err = cli("palm-eval", "--model", str(model), "--population", str(population), "--label", "two words",
                       "--out", str(tmp_path / "bad.json"))
    one_line_error(code, err, "--label", "letters, digits")
    assert not (tmp_path / "bad.json").exists()


def test_palm_table_columns_lay_tasks_side_by_side_as_table_5_1(population, model, tmp_path, cli):
    """palm-table --column NAME=PATH: one column per task (OOD per method), the orderings per task
    and thesis Table 5.1 below; --column and --eval exclude each other."""
    code, _, err = cli("palm-eval", "--model", str(model), "--population", str(population), "--split", "test",
                       "--episodes", "2", "--out", str(tmp_path / "a" / "palm-s0-ood.json"))
    assert code == 0, err
    doc = json.loads((tmp_path / "a" / "palm-s0-ood.json").read_text())
    doc["seed"] = 1  # a second seed of the model (its values shifted)
    doc["summary"]["normalised_mean"] += 0.1
    (tmp_path / "a" / "palm-s1-ood.json").write_text(json.dumps(doc))
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "palm-s0-ood.json").write_text((tmp_path / "a" / "palm-s0-ood.json").read_text())
    code, _, err = cli("palm-table", "--column", f"reach={tmp_path / 'a'}", "--column", f"itch D1={tmp_path / 'b'}",
                       "--out", str(tmp_path / "t51.json"))
    assert code == 0, err
    t = json.loads((tmp_path / "t51.json").read_text())
    assert t["columns"] == ["reach", "itch D1"]
    (row,) = t["rows"]
    one = json.loads((tmp_path / "a" / "palm-s0-ood.json").read_text())["summary"]["normalised_mean"]
    assert row["method"] == "palm" and row["reach"]["seeds"] == 2 and row["itch D1"]["seeds"] == 1
    assert row["itch D1"]["mean"] == round(one, 3)
    code, _, err = cli("palm-table", "--column", f"reach={tmp_path / 'a'}", "--out", str(tmp_path / "t51.md"))
    assert code == 0, err
    md = (tmp_path / "t51.md").read_text()
    assert "| method | reach OOD |" in md and "| thesis Table 5.1 (OOD, 3 seeds) | Reach | Itch D1 | Itch D2 | Itch D3 |" in md
    assert "| palm/frozen | 0.24 ± 0.04 | 0.21 ± 0.06 | 0.15 ± 0.07 | 0.11 ± 0.05 |" in md
    for bad, needle in ((["--column", f"reach={tmp_path / 'a'}", "--eval", str(tmp_path / "a")], "not both"),
                        ([], "or neither"), (["--column", "reach"], "NAME=PATH"),
                        (["--column", f"r={tmp_path / 'a'}", "--ordering", "palm>mlp"], "--ordering is for one task")):
        code, _, err = cli("palm-table", *bad, "--out", str(tmp_path / "bad.md"))
        one_line_error(code, err, needle)
        assert not (tmp_path / "bad.md").exists()
