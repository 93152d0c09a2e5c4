"""reward-fit's thesis schedule: the papers' one-Adam-step-per-pair loop, raw/standardised inputs,
warm starts, and the usage errors around them."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from synthetic_prefs import synthetic_trajectories

from hrirobust.core.artifacts import load_artifact
from hrirobust.core.errors import UsageError
from hrirobust.prefs.dataset import PairSet, PreferenceDataset, build_dataset
from hrirobust.prefs.teachers import Teacher
from hrirobust.reward.fit import FitConfig, ThesisLoop, fit_bradley_terry, make_net, prepare

COLS = np.arange(7)


@pytest.fixture(scope="module")
def ds():
    rng = np.random.default_rng(1)
    return build_dataset(synthetic_trajectories(40, 10, rng), n_val=8, n_test=10, teacher=Teacher(), rng=rng)


def _close(a, b, atol):
    for (k, x), y in zip(a.net.state_dict().items(), b.net.state_dict().values()):
        torch.testing.assert_close(x, y, rtol=1e-3, atol=atol, msg=k)


@pytest.mark.parametrize("inputs", ["raw", "standardised"])
def test_numpy_loop_follows_the_autograd_loop(ds, inputs):
    """The NumPy loop = autograd + torch.optim.Adam, one pair at a time (the papers' code path).
    Two float32 paths agree to rounding until a pre-activation crosses LeakyReLU's kink on one
    side and not the other, after which they drift apart (chaotically, not by a bias); two short
    epochs stay well before that on this set."""
    cfg = FitConfig(hidden=(16, 8), schedule="thesis", inputs=inputs, lr=1e-2, weight_decay=1e-4)
    fast = fit_bradley_terry(ds, COLS, cfg, epochs=2)
    ref = fit_bradley_terry(ds, COLS, cfg, epochs=2, reference=True)
    _close(fast, ref, atol=1e-4)
    np.testing.assert_allclose([h["train_loss"] for h in fast.history],
                               [h["train_loss"] for h in ref.history], rtol=1e-4)
    assert fast.history[-1]["val_loss"] == pytest.approx(ref.history[-1]["val_loss"], rel=1e-4)


@pytest.mark.parametrize("ragged", [False, True])
def test_one_adam_step_per_pair(ds, ragged):
    """After k pairs the loop's weights equal k single-pair Adam steps of torch in the same order
    (ragged: episodes of different lengths, the padded steps masked out)."""
    if ragged:
        t = ds.trajectories
        lengths = np.where(np.arange(len(t)) % 3 == 0, 6, t.lengths).astype(t.lengths.dtype)
        ds = PreferenceDataset(dataclasses.replace(t, lengths=lengths), ds.splits, ds.teacher)
    cfg = FitConfig(hidden=(16, 8), schedule="thesis", inputs="standardised", lr=1e-2, weight_decay=1e-4)
    net = make_net(cfg, ds, COLS)
    ref = make_net(cfg, ds, COLS)
    x, mask = prepare(ds, COLS)
    tr = ds.splits["train"]
    loop = ThesisLoop(net, x, mask, tr.pairs, tr.label, cfg)
    opt = torch.optim.Adam(ref.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    for k in range(25):
        i, j = (int(v) for v in tr.pairs[k])
        y = float(tr.label[k])
        loss = loop._step(i, j, y)
        opt.zero_grad()
        logits = torch.stack([ref.returns(x[i:i + 1], mask[i:i + 1])[0], ref.returns(x[j:j + 1], mask[j:j + 1])[0]])
        ref_loss = torch.nn.functional.cross_entropy(logits[None], torch.tensor([[1 - y, y]]))
        ref_loss.backward()
        opt.step()
        assert loss == pytest.approx(float(ref_loss.detach()), rel=1e-4, abs=1e-6), k
    loop.sync()
    for (k, a), b in zip(net.state_dict().items(), ref.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5, msg=k)


def test_schedule_metrics_and_inputs(ds):
    n = len(ds.splits["train"])
    th = fit_bradley_terry(ds, COLS, FitConfig(hidden=(8, 4), schedule="thesis"), epochs=2)
    assert th.metrics["batch_pairs"] == 1 and th.metrics["optimizer_steps"] == 2 * n
    assert th.meta == {"schedule": "thesis", "inputs": "raw", "warm_start": False}
    assert float(th.net.mean.abs().max()) == 0.0 and float((th.net.std - 1).abs().max()) == 0.0
    fast = fit_bradley_terry(ds, COLS, FitConfig(hidden=(8, 4)), epochs=2)
    assert fast.metrics["optimizer_steps"] == 2 * 16 and fast.meta["inputs"] == "standardised"
    # the input scaling is its own switch
    raw_fast = fit_bradley_terry(ds, COLS, FitConfig(hidden=(8, 4), inputs="raw"), epochs=1)
    std_th = fit_bradley_terry(ds, COLS, FitConfig(hidden=(8, 4), schedule="thesis", inputs="standardised"), epochs=1)
    assert raw_fast.meta["inputs"] == "raw" and std_th.meta["inputs"] == "standardised"


def test_thesis_schedule_learns(ds):
    res = fit_bradley_terry(ds, COLS, FitConfig(hidden=(32, 16), schedule="thesis", lr=1e-3, max_epochs=15, patience=3))
    # 45 test pairs of 10 trajectories: test accuracy ranges 0.78-1.0 over data seeds (chance 0.5)
    assert res.metrics["train/accuracy"] > 0.9 and res.metrics["test/accuracy"] > 0.75
    assert 1 <= res.best_epoch <= res.epochs <= 15


def test_warm_start_keeps_weights_and_scaling(ds):
    cfg = FitConfig(hidden=(8, 4), seed=3)
    first = fit_bradley_terry(ds, COLS, cfg, epochs=2)
    # another seed would initialise differently; init wins, and brings its standardiser
    again = make_net(dataclasses.replace(cfg, seed=9, inputs="raw"), ds, COLS, init=first.net)
    for (k, a), b in zip(first.net.state_dict().items(), again.state_dict().values()):
        torch.testing.assert_close(a, b, msg=k)
    tuned = fit_bradley_terry(ds, COLS, dataclasses.replace(cfg, schedule="thesis", lr=1e-5), epochs=1, init=first.net)
    assert tuned.meta["warm_start"] and tuned.meta["inputs"] == "standardised"
    assert tuned.metrics["val/loss"] == pytest.approx(first.metrics["val/loss"], rel=0.05)
    with pytest.raises(UsageError, match="--init"):
        make_net(dataclasses.replace(cfg, hidden=(4, 4)), ds, COLS, init=first.net)


def test_empty_validation_split_is_a_usage_error(ds):
    empty = PairSet(index=ds.splits["val"].index, pairs=np.zeros((0, 2), np.int32),
                    label=np.zeros(0, np.float32), oracle=np.zeros(0, np.float32))
    bad = PreferenceDataset(ds.trajectories, {**ds.splits, "val": empty}, ds.teacher)
    with pytest.raises(UsageError, match="validation split has no labelled pairs"):
        fit_bradley_terry(bad, COLS, FitConfig(hidden=(8, 4)))


def test_bad_schedule_and_inputs():
    with pytest.raises(UsageError, match="--schedule"):
        FitConfig(schedule="sgd")
    with pytest.raises(UsageError, match="--inputs"):
        FitConfig(inputs="minmax")


def test_cli_thesis_schedule_and_init(tmp_path, cli):
    from tests.test_prefs_cli import save_random_policy

    save_random_policy(tmp_path / "pol")
    code, _, err = cli("prefs-generate", "--policy", tmp_path / "pol", "--size", "10", "--val", "5", "--test", "5",
                       "--epsilons", "0,1", "--seed", "2", "--out", tmp_path / "prefs")
    assert code == 0, err
    code, out, err = cli("reward-fit", "--prefs", tmp_path / "prefs", "--hidden", "8,4", "--schedule", "thesis",
                         "--max-epochs", "2", "--out", tmp_path / "r1", "--format", "json")
    assert code == 0, err
    rec = json.loads(out)
    assert rec["schedule"] == "thesis" and rec["inputs"] == "raw" and rec["batch_pairs"] == 1
    art = load_artifact(tmp_path / "r1", "reward")
    assert art.meta["schedule"] == "thesis" and art.config["inputs"] == "auto"
    code, out, err = cli("reward-fit", "--prefs", tmp_path / "prefs", "--hidden", "8,4", "--init", tmp_path / "r1",
                         "--max-epochs", "1", "--out", tmp_path / "r2", "--format", "json")
    assert code == 0, err
    assert load_artifact(tmp_path / "r2", "reward").meta["warm_start"] is True
    assert str(tmp_path / "r1") in " ".join(load_artifact(tmp_path / "r2", "reward").manifest["inputs"])
    code, _, err = cli("reward-fit", "--prefs", tmp_path / "prefs", "--hidden", "16,4", "--init", tmp_path / "r1",
                       "--out", tmp_path / "r3")
    assert code == 2 and "--init" in err and not (tmp_path / "r3").exists()
    code, _, err = cli("reward-fit", "--prefs", tmp_path / "prefs", "--schedule", "sgd", "--out", tmp_path / "r4")
    assert code == 2 and "--schedule" in err


def test_table_groups_seeds_by_mode():
    from hrirobust.reward.report import _ms, _prefers, _thesis_row, group_seeds

    rows = [{"reward": f"/x/reward-full-thesis-s{s}", "mode": "thesis (raw)", "features": "full", "teacher": "oracle",
             "env": "hrirobust/Reacher-v0", "test_acc": a, "pref_success": p, "prefers_pref": s != 2}
            for s, a, p in ((0, 0.95, 0.1), (1, 0.97, 0.3), (2, 0.96, 0.2))]
    rows.append({"reward": "/x/reward-full-fast-s0", "mode": "fast (standardised)", "features": "full",
                 "teacher": "oracle", "env": "hrirobust/Reacher-v0", "test_acc": 0.99})
    g = {r["reward"] + "|" + r["mode"]: r for r in group_seeds(rows)}
    th = g["reward-full-thesis|thesis (raw)"]
    assert th["seeds"] == 3 and th["prefers_pref"] == (2, 3)
    assert _ms(th["test_acc"]) == "0.960 ± 0.008" and _ms(th["pref_success"]) == "0.200 ± 0.082"
    assert _ms(g["reward-full-fast|fast (standardised)"]["test_acc"]) == "0.990"
    assert _thesis_row("hrirobust/FeedingStaticHuman-v0")[0].endswith("Feeding")
    assert _thesis_row("hrirobust/ItchScratchingStaticHuman-v0")[0].endswith("Itching")
    assert _thesis_row("hrirobust/LunarLander-v0") is None

    # --per-seed: every reward artifact keeps its row, in the same shape
    per = {r["reward"]: r for r in group_seeds(rows, per_seed=True)}
    assert sorted(per) == ["reward-full-fast-s0"] + [f"reward-full-thesis-s{s}" for s in range(3)]
    assert per["reward-full-thesis-s1"]["seeds"] == 1 and _ms(per["reward-full-thesis-s1"]["test_acc"]) == "0.970"
    assert _prefers(per["reward-full-thesis-s2"]["prefers_pref"]) == "no" and _prefers(th["prefers_pref"]) == "2 of 3 seeds"


def test_causal_confusion_recipe_runs_both_modes_with_three_seeds():
    from pathlib import Path

    from hrirobust.core.recipes import load_recipe, topological_order

    recipe = load_recipe(Path(__file__).parents[1] / "recipes" / "causal-confusion.yaml", {"out": "runs/cc-test"})
    topological_order(recipe)  # deps resolve, no cycle
    fits = {s.name: s for s in recipe.steps if s.name.startswith("reward@")}
    assert set(fits) == {f"reward@{r}-{m}" for r in ("full", "causal", "stochastic") for m in ("thesis", "fast")}
    for name, step in fits.items():
        assert len(step.outs) == 3
        assert ("--schedule thesis --inputs raw" if name.endswith("thesis") else "--schedule batched") in step.run
    assert recipe.step("table").run.startswith("hrirobust reward-table")

    # rl_args reach the expert (GT) and every PREF policy, the same RL for both, and nothing else
    cap = "--set ppo.max_log_std_start=-1.5 --set ppo.max_log_std=-1.5"
    recipe = load_recipe(Path(__file__).parents[1] / "recipes" / "causal-confusion.yaml",
                         {"out": "runs/cc-test", "rl_args": cap})
    trains = [s for s in recipe.steps if "policy-train" in s.run]
    assert {s.name for s in trains} == {"expert"} | {f"pref@{r}-{m}" for r in ("full", "causal", "stochastic")
                                                     for m in ("thesis", "fast")}
    assert all(s.run.count(cap) == 1 for s in trains)  # a PREF step loops over its 3 seeds
    assert not any(cap in s.run for s in recipe.steps if s not in trains)


def test_noisy_teachers_recipe_labels_one_set_of_trajectories_per_size_five_ways():
    """recipes/noisy-teachers.yaml (thesis §3.5, Figs. 3.11b/3.12, Tables 3.5-3.7): every teacher
    labels the same trajectories of a size (one seed for all sets), the thesis loop fits every
    reward, the stochastic and the oracle reward are compared seed by seed, and the table draws
    Fig. 3.12."""
    from pathlib import Path

    from hrirobust.core.recipes import load_recipe, topological_order

    path = Path(__file__).parents[1] / "recipes" / "noisy-teachers.yaml"
    recipe = load_recipe(path, {"out": "runs/nt-test"})
    topological_order(recipe)
    keys = {f"{t}-{z}" for t in ("oracle", "stochastic", "myopic", "skip", "mistakes") for z in ("S", "L")}
    assert {s.name.split("@")[1] for s in recipe.steps if s.name.startswith("reward@")} == keys
    prefs = {s.name: s.run for s in recipe.steps if s.name.startswith("prefs@")}
    assert all("--seed 0 " in run for run in prefs.values())
    assert "--teacher stochastic --beta 1 " in prefs["prefs@stochastic-L"]
    assert "--teacher skip --skip-threshold 1.5 " in prefs["prefs@skip-S"]
    assert "--teacher mistakes --mistake-eps 0.1 " in prefs["prefs@mistakes-S"]
    assert all("--schedule thesis --inputs raw" in s.run for s in recipe.steps if s.name.startswith("reward@"))
    pair = recipe.step("epic-pair@L")
    assert set(pair.deps) >= {"pref@stochastic-L", "pref@oracle-L"} and pair.run.count("--coverage") == 3
    assert "--plot runs/nt-test/fig312.png" in recipe.step("table").run
    # the thesis' Table 3.5 sizes, and Feeding's skip threshold
    recipe = load_recipe(path, {"out": "runs/nt-test", "sizes": "{M: M, L: L}", "skip_threshold": "0.1"})
    assert "--size M --teacher skip --skip-threshold 0.1 " in recipe.step("prefs@skip-M").run


def test_model_capacity_recipe_fits_each_width_on_the_same_set_of_a_size():
    """recipes/model-capacity.yaml (thesis §3.5, Fig. 3.10, Tables 3.3-3.4): per size one oracle
    set, and every width's three thesis-loop rewards learn from it with their own hidden layers."""
    from pathlib import Path

    from hrirobust.core.recipes import load_recipe, topological_order

    path = Path(__file__).parents[1] / "recipes" / "model-capacity.yaml"
    recipe = load_recipe(path, {"out": "runs/cap-test"})
    topological_order(recipe)
    keys = {f"{z}-{h}" for z in ("S", "L") for h in ("128x64", "256x256x256")}
    fits = {s.name.split("@")[1]: s for s in recipe.steps if s.name.startswith("reward@")}
    assert set(fits) == keys
    for key, step in fits.items():
        size, hidden = key.split("-")
        assert f"--prefs runs/cap-test/prefs-{size} " in step.run and tuple(step.deps) == (f"prefs@{size}",)
        assert f"--hidden {hidden.replace('x', ',')} " in step.run and "--schedule thesis --inputs raw" in step.run
        assert len(step.outs) == 3
    assert "--teacher oracle --seed 0 " in recipe.step("prefs@S").run
    ev = recipe.step("eval@L-256x256x256")
    assert set(ev.deps) == {"pref@L-256x256x256", "expert", "prefs@L"} and "--coverage runs/cap-test/prefs-L " in ev.run
    assert "--plot runs/cap-test/fig310.png" in recipe.step("table").run
    wider = load_recipe(path, {"out": "runs/cap-test", "hiddens": '{256x256x256x256: "256,256,256,256"}'})
    assert "--hidden 256,256,256,256 " in wider.step("reward@S-256x256x256x256").run


def test_table_keeps_a_kl_run_without_reward(tmp_path):
    """A `reward-eval kl` run without --reward lands in the row of the reward behind its policy's
    rollouts (found through the recorded inputs), or in a row of its own: never dropped."""
    from pathlib import Path

    from hrirobust.core.artifacts import write_artifact
    from hrirobust.reward.eval import KIND as EVAL_KIND
    from hrirobust.reward.eval import SCHEMA as EVAL_SCHEMA
    from hrirobust.reward.model import KIND as REWARD_KIND
    from hrirobust.reward.model import SCHEMA as REWARD_SCHEMA
    from hrirobust.reward.report import collect_rows, find_evals

    with write_artifact(tmp_path / "reward-s0", REWARD_KIND, REWARD_SCHEMA, config={"features": "full"}) as w:
        w.metrics.update({"test/accuracy": 0.9})
    with write_artifact(tmp_path / "policy", "policy", 1, config={}, inputs=[tmp_path / "reward-s0"]):
        pass
    with write_artifact(tmp_path / "rollouts", "trajectories", 1, config={}, inputs=[tmp_path / "policy"]):
        pass
    for name, data in (("kl", ["prefs", str(tmp_path / "rollouts")]), ("kl-orphan", ["a", "b"])):
        with write_artifact(tmp_path / "evals" / name, EVAL_KIND, EVAL_SCHEMA, config={}) as w:
            w.meta.update({"mode": "kl", "rewards": [], "data": data, "coverage": []})
            w.metrics.update({"kl/kl": 3.5 if name == "kl" else 7.0})
    rows = {Path(r["reward"]).name: r for r in collect_rows(find_evals([tmp_path / "evals"]))}
    assert rows["reward-s0"]["kl"] == 3.5 and rows["reward-s0"]["test_acc"] == 0.9
    assert rows["kl-orphan"]["kl"] == 7.0


def test_joint_speed_of_reacher_trajectories_and_its_table_section(tmp_path):
    """`reward-eval returns` reports each source's mean |joint angular velocity| where the env's
    features hold them (Reacher's vel_1, vel_2: Fig. 3.2a's spinning arm), over real steps only;
    reward-table shows PREF's beside GT's; a table without them has no such section."""
    import dataclasses

    import numpy as np

    from hrirobust.core.artifacts import write_artifact
    from hrirobust.core.trajectories import Trajectories
    from hrirobust.reward.eval import KIND as EVAL_KIND
    from hrirobust.reward.eval import SCHEMA as EVAL_SCHEMA
    from hrirobust.reward.model import KIND as REWARD_KIND
    from hrirobust.reward.model import SCHEMA as REWARD_SCHEMA
    from hrirobust.reward.report import table_markdown
    from hrirobust.reward.returns import joint_speed

    feats = np.zeros((2, 3, 3))
    feats[0, :, 1], feats[0, :, 2] = 2.0, -4.0  # episode 0: |vel| 2 and 4 on all 3 steps
    feats[1, 0, 1:] = 1.0
    feats[1, 1:, 1:] = 100.0  # padding after episode 1's one real step: not counted
    t = Trajectories(obs=np.zeros((2, 3, 1)), actions=np.zeros((2, 3, 1)), next_obs=np.zeros((2, 3, 1)),
                     features=feats, rewards=np.zeros((2, 3)), lengths=np.array([3, 1]),
                     feature_names=("diff_x", "vel_1", "vel_2"), feature_tags=("causal",) * 3,
                     env_id="hrirobust/Reacher-v0")
    assert joint_speed(t) == (3 * 3.0 + 1.0) / 4
    assert joint_speed(dataclasses.replace(t, feature_names=("a", "b", "c"))) is None

    with write_artifact(tmp_path / "reward-s0", REWARD_KIND, REWARD_SCHEMA, config={"features": "full"}) as w:
        w.metrics.update({"test/accuracy": 0.9})
    for name, speeds in (("ret", (9.5, 1.25)), ("ret-none", None)):
        with write_artifact(tmp_path / name / "e", EVAL_KIND, EVAL_SCHEMA, config={}) as w:
            w.meta.update({"mode": "returns", "rewards": [str(tmp_path / "reward-s0")], "data": ["x/pref", "x/expert"]})
            w.metrics.update({"pref/true_return": -40.0, "expert/true_return": -5.0, "prefers pref over expert": True})
            if speeds:
                w.metrics.update({"pref/joint_speed": speeds[0], "expert/joint_speed": speeds[1]})
    table = table_markdown([tmp_path / "ret"])
    assert "| mean joint speed, rad/s (pref / gt) |" in table and "| 9.500 / 1.250 |" in table
    assert "joint speed" not in table_markdown([tmp_path / "ret-none"])
