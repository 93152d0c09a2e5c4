"""Scripted privileged experts (issue 33 item 2): the reacher's controller solves the task, it
stands where a population member's expert robot stands (artifact, mixture, PALM's BC target,
palm-eval's normaliser), and `human-cooptimize --expert` records which expert each member has."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from helpers import make_population, one_line_error, tiny_cooptimize_args

from hrirobust.envs.assistive.reacher2d import AssistiveReacherVecEnv, scripted_robot_action
from hrirobust.humans.mixture import StackedPolicies, batched_partners
from hrirobust.humans.population import load_population
from hrirobust.rl.policies import policy_from_spec
from hrirobust.rl.scripted import ScriptedPolicy, StackedScripted, scripted_expert

REACHER = """
env: hrirobust/AssistiveReacher-v0
env_kwargs: {dynamics: hold, human_step: 0.0}
penalties: [0.0]
seeds: [0]
reacher: {train: 3, test: 2}
"""


def _episodes(n: int, robot, seed: int = 0):
    """(success, return) of n episodes of the thesis' reacher with robot(env, obs)."""
    env = AssistiveReacherVecEnv(n, human_step=0.0, dynamics="hold", autoreset=False)
    obs, _ = env.reset(seed=seed)
    ret = np.zeros(n)
    for _ in range(env.max_episode_steps):
        obs, r, _, _, info = env.step({"robot": robot(env, obs["robot"]), "human": np.zeros((n, 2))})
        ret += r
    return info["success"].astype(float), ret


def test_the_scripted_reacher_expert_succeeds_in_every_episode_and_a_still_robot_does_not():
    s, ret = _episodes(1000, lambda env, o: scripted_robot_action(o, env.alpha, env.k))
    s0, ret0 = _episodes(1000, lambda env, o: np.zeros((len(o), 2)))
    assert s.mean() >= 0.995 and s0.mean() < 0.1
    assert ret.mean() > ret0.mean() + 10


def test_the_controller_needs_the_right_hidden_parameters():
    """Privileged: with the wrong alpha_H it carries the human to the wrong place."""
    s, _ = _episodes(400, lambda env, o: scripted_robot_action(o, env.alpha + np.pi, env.k))
    assert s.mean() < 0.1


def test_scripted_policy_round_trips_through_its_spec_and_refuses_weights():
    p = ScriptedPolicy("assistive-reacher-hold", {"alpha_h": 0.3, "k_h": 1.2})
    spec = json.loads(json.dumps(p.spec()))
    q = policy_from_spec(spec, {})
    obs = AssistiveReacherVecEnv(5, human_step=0.0, dynamics="hold").reset(seed=3)[0]["robot"]
    np.testing.assert_array_equal(p.act(obs), q.act(obs, deterministic=False, rng=np.random.default_rng(0)))
    assert p.state_dict() == {} and q.act(obs).shape == (5, 2) and q.act(obs).dtype == np.float32
    with pytest.raises(Exception, match="no weights"):
        policy_from_spec(spec, {"w": torch.zeros(1)})
    with pytest.raises(Exception, match="needs parameters k_h"):
        ScriptedPolicy("assistive-reacher-hold", {"alpha_h": 0.3})


def test_stacked_scripted_acts_as_each_member_alone():
    pols = [ScriptedPolicy("assistive-reacher-hold", {"alpha_h": a, "k_h": k}) for a, k in [(0.1, 0.6), (2.0, 1.4), (-1.0, 1.0)]]
    stacked = batched_partners(pols, 2)
    assert isinstance(stacked, StackedScripted) and len(stacked) == 3
    obs = AssistiveReacherVecEnv(7, human_step=0.0, dynamics="hold").reset(seed=1)[0]["robot"]
    idx = np.array([0, 2, 1, 1, 0, 2, 2])
    want = np.concatenate([pols[i].act(obs[r:r + 1]) for r, i in enumerate(idx)])
    np.testing.assert_allclose(stacked.act(obs, idx), want, atol=1e-6)
    assert not isinstance(batched_partners(pols, 2), StackedPolicies)


def test_only_the_scripted_human_reacher_and_a_seeing_itch_robot_have_scripted_experts():
    assert scripted_expert("hrirobust/AssistiveReacher-v0", {"dynamics": "hold", "human_step": 0.0})
    assert scripted_expert("hrirobust/AssistiveReacher-v0", {"dynamics": "hold"}) is None  # the human walks
    assert scripted_expert("hrirobust/AssistiveReacher-v0", {"human_step": 0.0}) is None  # carry dynamics
    assert scripted_expert("hrirobust/ItchScratching-v0", {"robot_observes_target": False}) is None
    assert scripted_expert("hrirobust/Feeding-v0", {}) is None


def test_a_scripted_controller_does_not_train():
    from hrirobust.envs.assistive import make_vec
    from hrirobust.rl.policies import make_policies
    from hrirobust.rl.ppo import PPOConfig, train_ppo

    env = make_vec("hrirobust/AssistiveReacher-v0", 2, dynamics="hold", human_step=0.0)
    cfg = PPOConfig(total_steps=40, num_envs=2, n_steps=20, epochs=1, minibatch_size=20, hidden=(8,))
    pols = make_policies(env, cfg, 0)
    pols["robot"] = ScriptedPolicy("assistive-reacher-hold", {"alpha_h": 0.0, "k_h": 1.0})
    with pytest.raises(Exception, match="no weights to train"):
        train_ppo(env, cfg, seed=0, policies=pols)


def test_human_cooptimize_expert_scripted_writes_a_population_of_scripted_experts(tmp_path):
    pop = make_population(tmp_path, REACHER, "--expert", "scripted", "--eval-episodes", "20")
    members, _ = load_population(pop)
    assert len(members) == 5
    for m in members:
        assert m["expert"] == "scripted" and isinstance(m["robot"], ScriptedPolicy)
        assert m["robot"].params == {"alpha_h": m["params"]["alpha_h"], "k_h": m["params"]["k_h"]}
        assert m["metrics"]["eval_success"] == 1.0 and m["metrics"]["train_steps"] == 0
        # the human's mean action is zero: a scripted human's policy does not act
        np.testing.assert_array_equal(m["human"].act(np.random.default_rng(0).normal(size=(4, 7))), 0.0)


def test_human_cooptimize_expert_best_keeps_the_better_and_records_both(tmp_path):
    pop = make_population(tmp_path, REACHER, *tiny_cooptimize_args(80, 20, "--expert", "best"))
    members, _ = load_population(pop)
    for m in members:
        met = m["metrics"]
        assert {"eval_success_cooptimized", "eval_success_scripted", "eval_return_cooptimized",
                "eval_return_scripted"} <= set(met)
        better = (met["eval_success_scripted"], met["eval_return_scripted"]) > (
            met["eval_success_cooptimized"], met["eval_return_cooptimized"])
        assert m["expert"] == ("scripted" if better else "cooptimized")
        assert met["eval_success"] == max(met["eval_success_scripted"], met["eval_success_cooptimized"])
    assert any(m["expert"] == "scripted" for m in members)  # 80 steps of PPO against a controller


def test_expert_best_with_a_base_pair_and_retries_warm_starts_members_from_the_trained_base(tmp_path):
    """The base pair is the members' warm start, never a candidate expert: before 2026-12-25 `best`
    could swap its robot for the scripted one, and every member then refused to train."""
    pop = make_population(tmp_path, REACHER, *tiny_cooptimize_args(
        80, 20, "--expert", "best", "--base-steps", "80", "--min-success", "0.95", "--retries", "1",
        "--set", "on_fail=mark"))
    members, _ = load_population(pop)
    assert all(m["metrics"]["train_steps"] > 0 for m in members)  # each member trained from the base
    assert all(m["expert"] == "scripted" for m in members)  # 80 steps of PPO against a controller


def test_palm_behaviour_clones_the_scripted_experts(tmp_path):
    from hrirobust.palm.envs import build_train_env

    pop = make_population(tmp_path, REACHER, "--expert", "scripted", "--eval-episodes", "4")
    members, meta = load_population(pop)
    train = [m for m in members if m["split"] == "train"]
    env = build_train_env(meta["env_id"], meta["env_kwargs"], train, 6, 4, "palm", 0)
    obs, _ = env.reset(seed=0)
    T, L = env.tail, env.layout
    cur = obs[:, L.current][:, :11]
    idx = env.mixture.partner_index
    want = np.concatenate([train[i]["robot"].act(cur[r:r + 1]) for r, i in enumerate(idx)])
    np.testing.assert_allclose(obs[:, L.dim + T.expert.start:L.dim + T.expert.stop], want, atol=1e-6)


def test_expert_scripted_on_a_task_without_one_is_a_one_line_error(tmp_path, cli):
    (tmp_path / "pop.yaml").write_text(REACHER.replace("{dynamics: hold, human_step: 0.0}", "{dynamics: carry}"))
    code, _, err = cli("human-cooptimize", "--population", str(tmp_path / "pop.yaml"), "--expert", "scripted",
                       "--out", str(tmp_path / "pop"))
    one_line_error(code, err, "no scripted expert", "--expert cooptimized")
    assert not (tmp_path / "pop").exists()


def test_expert_scripted_where_the_human_learns_is_a_one_line_error(tmp_path, cli):
    """Itch has a scripted robot, but its human is a learner: `scripted` (train nothing) is refused,
    `best` is the way to use that robot."""
    (tmp_path / "pop.yaml").write_text("env: hrirobust/ItchScratching-v0\npenalties: [0.0]\nseeds: [0]\n")
    code, _, err = cli("human-cooptimize", "--population", str(tmp_path / "pop.yaml"), "--expert", "scripted",
                       "--out", str(tmp_path / "pop"))
    one_line_error(code, err, "human learns", "--expert best")
    assert not (tmp_path / "pop").exists()


def test_bc_towards_a_scripted_expert_targets_its_actions():
    from hrirobust.rl.bc import bc_aux_loss, bc_loss
    from hrirobust.rl.policies import Policy

    expert = ScriptedPolicy("assistive-reacher-hold", {"alpha_h": 1.0, "k_h": 0.8})
    policy = Policy({"type": "box", "shape": [11]}, expert.spec()["action_space"], (8,))
    raw = AssistiveReacherVecEnv(6, human_step=0.0, dynamics="hold").reset(seed=2)[0]["robot"]
    batch = {"raw_obs": torch.as_tensor(raw, dtype=torch.float32), "obs": policy.norm_obs(raw)}
    want = bc_loss(policy, batch["obs"], torch.from_numpy(expert.act(raw)), "mse")
    assert torch.allclose(bc_aux_loss(expert, 1.0, "mse")(policy, batch), want)


def test_robust_gt_refuses_to_continue_a_scripted_robot():
    from hrirobust.core.errors import UsageError
    from hrirobust.rigid.robustify import RobotConfig, train_robot

    scripted = ScriptedPolicy("assistive-reacher-hold", {"alpha_h": 1.0, "k_h": 0.8})
    with pytest.raises(UsageError, match="no weights to continue"):
        train_robot("hrirobust/AssistiveReacher-v0", {"dynamics": "hold", "human_step": 0.0}, [(None, {})], None,
                    RobotConfig(), init=scripted)
