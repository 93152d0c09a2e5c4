"""The frontier runner (thesis Alg. 5): rounds of lambdas, resumable after a kill, a PNG with
labelled points, videos of the Pareto points, and the frontier of another robot refused."""

from __future__ import annotations

import dataclasses

import pytest
from rigid_fixtures import make_pair

from hrirobust.core.artifacts import is_artifact, load_artifact
from hrirobust.core.errors import UsageError
from hrirobust.rigid import adversary as adv_mod
from hrirobust.rigid.adversary import AdversaryConfig, _adversary_ppo
from hrirobust.rigid.frontier import (
    _RUN_NAME,
    FrontierConfig,
    load_frontier,
    run_frontier,
    run_name,
)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    return make_pair(tmp_path_factory.mktemp("rigid-frontier-pair"), steps=20_000)


def _cfg(**kw) -> FrontierConfig:
    adv = AdversaryConfig(ppo=dataclasses.replace(_adversary_ppo(), total_steps=3_200), eval_episodes=4, disc_warmup=2,
                          return_range=(-10.0, -60.0))  # a tiny pair: the robot may not matter yet
    return FrontierConfig(adversary=adv, **{"rounds": 2, "per_round": 2, "seeds": 1, **kw})


@pytest.mark.parametrize("batch", [1, None])
def test_a_killed_frontier_resumes_without_redoing_finished_runs(pair, tmp_path, monkeypatch, batch):
    """One run per job, or a round's runs batched: killed while the third run trains, the first
    two are written, and the rerun trains only the others."""
    out = tmp_path / "frontier"
    calls = {"n": 0}
    real = adv_mod.train_adversaries

    def dying(runs, **k):
        calls["n"] += len(runs)
        if calls["n"] in (3, 4):
            raise KeyboardInterrupt("killed")
        return real(runs, **k)

    monkeypatch.setattr(adv_mod, "train_adversaries", dying)
    with pytest.raises(KeyboardInterrupt):
        run_frontier(str(pair["pair"]), str(pair["pair"]), str(pair["canonical"]),
                     _cfg(videos=False, batch_members=batch), out)
    finished = [p for p in (tmp_path / "frontier.runs").iterdir() if is_artifact(p)]
    assert not out.exists() and len(finished) == 2
    calls["n"] = 10
    res = run_frontier(str(pair["pair"]), str(pair["pair"]), str(pair["canonical"]), _cfg(batch_members=batch), out)
    assert calls["n"] == 10 + 4 - len(finished)  # only the unfinished runs were trained
    assert res["runs"] == 4 and res["reused"] == len(finished) and 0 <= res["auc"] <= 1
    fr = load_frontier(out, str(pair["pair"]))
    assert len(fr["rows"]) == 4 and any(r["pareto"] for r in fr["rows"])
    art = load_artifact(out)
    assert "frontier.png" in art.manifest["files"]
    assert any(f.startswith("videos/P") and f.endswith(".mp4") for f in art.manifest["files"])
    lams = sorted(r["lambda"] for r in fr["rows"])
    assert lams[0] == pytest.approx(1e-5) and lams[-1] == pytest.approx(10.0)
    assert not (tmp_path / "frontier.runs").exists()


def test_a_repeated_lambda_reuses_its_run_and_is_listed_once(pair, tmp_path, monkeypatch):
    """Runs are named by (lambda, seed) and their key only: a lambda asked for again, by a later
    round or twice in one round, is the run already written (not trained again), listed once in
    points.csv, and still in its seed's history; a later frontier at OUT reuses every run."""
    import numpy as np

    from hrirobust.rigid import frontier_math

    calls = {"n": 0}
    real, real_next = adv_mod.train_adversaries, frontier_math.next_lambdas

    def counting(runs, **k):
        calls["n"] += len(runs)
        return real(runs, **k)

    seen = []

    def repeating(nat, lams, *a, **k):  # round 2: lambda 10 again, twice, and 0.1; round 3: 0.1 thrice
        seen.append([float(x) for x in lams])
        return real_next(nat, lams, *a, **k) if not len(lams) else np.array([lams[-1], lams[-1], 0.1])

    monkeypatch.setattr(adv_mod, "train_adversaries", counting)
    monkeypatch.setattr(frontier_math, "next_lambdas", repeating)
    out = tmp_path / "frontier"
    args = (str(pair["pair"]), str(pair["pair"]), str(pair["canonical"]), _cfg(rounds=3, videos=False), out)
    res = run_frontier(*args)
    assert calls["n"] == 3  # 1e-5 and 10, then 0.1
    assert res["runs"] == 3 and res["repeated"] == 5 and res["reused"] == 0
    assert seen[2] == pytest.approx([1e-5, 10.0, 10.0, 10.0, 0.1])  # the history sees every run asked for
    rows = load_frontier(out, str(pair["pair"]))["rows"]
    names = [r["name"] for r in rows]
    assert len(set(names)) == 3 and sorted(r["lambda"] for r in rows) == pytest.approx([1e-5, 0.1, 10.0])
    assert sum(r["pareto"] for r in rows) == res["pareto_points"] <= 3
    assert all(n.startswith(("lam1e-05-s0-", "lam10-s0-", "lam0.1-s0-")) for n in names)
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted(names)
    res = run_frontier(*args)  # the same frontier again at OUT: every run is the earlier frontier's
    assert calls["n"] == 3 and res["runs"] == 3 and res["reused"] == 3


def test_run_names_are_plain_names_of_lambda_seed_and_key():
    assert run_name(1e-5, 0, "abc") == "lam1e-05-s0-abc" and run_name(1e5, 3, "k") == "lam1e05-s3-k"
    assert all(_RUN_NAME.fullmatch(run_name(lam, 1, "0123456789ab")) for lam in (1e-9, 0.3, 10.0, 123456.0, 1e20))


def test_a_frontier_of_another_robot_is_refused(pair, tmp_path):
    from hrirobust.rl.policies import save_policy

    out = tmp_path / "fr"
    run_frontier(str(pair["pair"]), str(pair["pair"]), str(pair["canonical"]), _cfg(rounds=1, videos=False), out)
    other = tmp_path / "other-robot"
    save_policy(other, {"agent": pair["robot"]}, pair["trajs"].env_id, config={"other": True})
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(UsageError, match="another robot"):
        run_frontier(str(other), str(pair["pair"]), str(pair["canonical"]), _cfg(rounds=1), out)
    with pytest.raises(UsageError, match="another robot"):
        load_frontier(out, str(other))
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("bad", [{"lam_min": 0.0}, {"lam_min": -1.0}, {"lam_min": 10.0, "lam_max": 1.0},
                                 {"rounds": 0}, {"rounds": 2, "per_round": 1}, {"batch_members": 0}])
def test_bad_frontier_config_is_a_usage_error(bad):
    with pytest.raises(UsageError):
        FrontierConfig(**bad)


def test_batched_rounds_give_the_runs_of_one_run_per_job(pair, tmp_path):
    """A round's adversaries trained together (population-batched PPO, each with its own lambda,
    seed, discriminator and torch stream) score as the same runs trained one per job."""
    rows = {}
    for batch in (1, None):
        out = tmp_path / f"fr-{batch}"
        run_frontier(str(pair["pair"]), str(pair["pair"]), str(pair["canonical"]),
                     _cfg(rounds=1, per_round=3, videos=False, batch_members=batch), out)
        rows[batch] = load_frontier(out, str(pair["pair"]))["rows"]
    assert [r["name"] for r in rows[1]] == [r["name"] for r in rows[None]]
    for a, b in zip(rows[1], rows[None]):
        assert int(b["batch_members"]) == 3 and a.get("batch_members") in (None, "")
        for k in ("lambda", "naturalness", "adversarialness", "robot_return", "cost_mean"):
            assert float(b[k]) == pytest.approx(float(a[k]), rel=1e-3, abs=1e-3), k
