"""`hrirobust pair-rollout` and `hrirobust.rl.pair_rollout`: a robot and a human acting together,
written as a "pair-trajectories" artifact (RIGID's canonical dataset), on tiny budgets."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import make_population, one_line_error, tiny_cooptimize_args

from hrirobust.core.trajectories import (
    PairTrajectories,
    load_pair_trajectories,
    load_trajectories,
    save_trajectories,
)
from hrirobust.rl.pair_rollout import pair_rollout

ITCH = "hrirobust/ItchScratching-v0"
POP = """
env: hrirobust/ItchScratching-v0
env_kwargs: {max_episode_steps: 12}
penalties: [3.0]
seeds: [0]
itch: {mode: line, per_region: 1, regions: [q3, q4]}
splits: {train: [q3], test: [q4]}
"""
MEMBER = "q3-0-cp3-s0"


@pytest.fixture(scope="module")
def population(tmp_path_factory):
    return make_population(tmp_path_factory.mktemp("pair-pop"), POP, *tiny_cooptimize_args(48, 12))


@pytest.fixture(scope="module")
def canonical(population, tmp_path_factory):
    """A member's human with its robot: 5 episodes of the member's own length, sampled actions."""
    from hrirobust.cli.main import run

    out = tmp_path_factory.mktemp("pair") / "canonical"
    spec = f"{population}#{MEMBER}"
    assert run(["pair-rollout", "--robot", spec, "--human", spec, "--episodes", "5", "--sample", "--seed", "3",
                "--out", str(out)]) == 0
    return out


class Uniform:
    """A partner with `act(obs, deterministic, rng)` that acts at random."""

    def __init__(self, dim: int):
        self.dim = dim

    def act(self, obs, deterministic=True, rng=None):
        return rng.uniform(-1, 1, (len(obs), self.dim))


def test_shapes_and_contents(canonical):
    from hrirobust.envs.assistive.itch import FEATURES, REWARD_TERMS, ItchScratchingVecEnv

    t = load_pair_trajectories(canonical)
    assert isinstance(t, PairTrajectories) and len(t) == 5 and t.env_id == ITCH
    assert t.robot_obs.shape == t.robot_next_obs.shape == (5, 12, 30) and t.robot_actions.shape == (5, 12, 7)
    assert t.human_obs.shape == t.human_next_obs.shape == (5, 12, 34) and t.human_actions.shape == (5, 12, 10)
    assert t.features.shape == (5, 12, len(FEATURES)) and t.rewards.shape == (5, 12)
    assert list(t.reward_terms) == list(REWARD_TERMS)
    assert list(t.forces) == list(ItchScratchingVecEnv.force_keys)
    assert all(v.shape == (5, 12) and (v >= 0).all() for v in t.forces.values())
    assert t.lengths.tolist() == [12] * 5 and t.success.shape == (5,) and t.success.dtype == bool
    assert np.abs(t.robot_actions).max() <= 1.0 and np.abs(t.human_actions).max() > 0
    # next_obs of a step is the obs of the next one within an episode
    np.testing.assert_array_equal(t.robot_next_obs[:, :-1], t.robot_obs[:, 1:])


def test_reward_is_the_sum_of_its_terms(canonical):
    t = load_pair_trajectories(canonical)
    np.testing.assert_allclose(t.rewards, np.sum(list(t.reward_terms.values()), axis=0), atol=1e-9)


def test_member_env_and_hidden_parameters_are_the_members(canonical, population):
    from hrirobust.humans.population import load_member

    m = load_member(population, MEMBER)
    t = load_pair_trajectories(canonical)
    assert t.env_kwargs == m["env_kwargs"]  # itch, c_p and the member's episode length (12)
    np.testing.assert_allclose(t.params["itch_s"], m["params"]["itch_s"])
    np.testing.assert_allclose(t.params["itch_theta"], m["params"]["itch_theta"])
    np.testing.assert_allclose(t.params["human_action_penalty"], 3.0)
    assert t.params["itch_pos"].shape == (5, 3)


def test_same_seed_same_artifact(population, canonical, tmp_path, cli):
    spec = f"{population}#{MEMBER}"
    a = load_pair_trajectories(canonical).arrays()
    code, _, err = cli("pair-rollout", "--robot", spec, "--human", spec, "--episodes", "5", "--sample",
                       "--seed", "3", "--out", tmp_path / "again")
    assert code == 0, err
    b = load_pair_trajectories(tmp_path / "again").arrays()
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    code, _, err = cli("pair-rollout", "--robot", spec, "--human", spec, "--episodes", "5", "--sample",
                       "--seed", "4", "--out", tmp_path / "other")
    assert code == 0, err
    assert not np.array_equal(load_pair_trajectories(tmp_path / "other").human_actions, a["human_actions"])


def test_steps_and_static_human(population, tmp_path, cli):
    code, _, err = cli("pair-rollout", "--robot", f"{population}#{MEMBER}", "--human", "static",
                       "--episodes", "3", "--steps", "4", "--format", "json", "--out", tmp_path / "s")
    assert code == 0, err
    t = load_pair_trajectories(tmp_path / "s")
    assert t.rewards.shape == (3, 4) and t.env_kwargs["max_episode_steps"] == 4
    assert not t.human_actions.any()
    np.testing.assert_allclose(t.params["itch_s"], t.env_kwargs["itch_s"])  # the robot's member's person


def test_for_agent_view_round_trips(canonical, tmp_path):
    t = load_pair_trajectories(canonical)
    for agent in ("robot", "human"):
        view = t.for_agent(agent)
        np.testing.assert_array_equal(view.obs, getattr(t, f"{agent}_obs"))
        np.testing.assert_array_equal(view.actions, getattr(t, f"{agent}_actions"))
        np.testing.assert_array_equal(view.returns, t.returns)
        save_trajectories(tmp_path / agent, view)
        back = load_trajectories(tmp_path / agent)
        a, b = back.arrays(), view.arrays()
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
        assert back.env_id == ITCH and back.feature_names == t.feature_names
    with pytest.raises(ValueError, match="agent"):
        t.for_agent("dog")


def test_params_follow_each_episode_through_autoresets(rng):
    """More episodes than envs: the reacher's target, read off the human's observation, is the one
    of the recorded alpha_H in every step of every episode."""
    t = pair_rollout("hrirobust/AssistiveReacher-v0", Uniform(2), Uniform(2), 7, rng, max_steps=5, num_envs=2)
    assert len(t) == 7 and len(np.unique(t.params["alpha_h"])) == 7
    target = t.human_obs[..., 0:2] + t.human_obs[..., 2:4]  # own position + (target - position)
    alpha = t.params["alpha_h"]
    expected = 0.6 * np.stack([np.cos(alpha), np.sin(alpha)], -1)[:, None]
    np.testing.assert_allclose(target, np.broadcast_to(expected, target.shape), atol=1e-5)
    assert list(t.forces) == ["contact"]


@pytest.mark.parametrize("env_id", ["hrirobust/ItchScratching-v0", "hrirobust/Feeding-v0",
                                    "hrirobust/AssistiveReacher-v0"])
def test_declared_force_keys_are_in_step_info(env_id):
    from hrirobust.envs.assistive import make_vec

    env = make_vec(env_id, 1)
    env.reset(seed=0)
    _, _, _, _, info = env.step({a: np.zeros((1, d)) for a, d in env.act_dims.items()})
    env.close()
    assert env.force_keys and all(np.asarray(info[k]).shape == (1,) for k in env.force_keys)


def test_bad_input_is_one_line(population, tmp_path, cli):
    spec = f"{population}#{MEMBER}"
    code, _, err = cli("pair-rollout", "--robot", f"{population}#nobody", "--human", spec, "--out", tmp_path / "o")
    one_line_error(code, err, "nobody")
    code, _, err = cli("pair-rollout", "--env", "hrirobust/Feeding-v0", "--robot", spec, "--human", spec,
                       "--out", tmp_path / "o")
    one_line_error(code, err, "--env hrirobust/Feeding-v0", ITCH)
    code, _, err = cli("pair-rollout", "--robot", spec, "--human", spec, "--episodes", "0", "--out", tmp_path / "o")
    one_line_error(code, err, "--episodes 0")
    code, _, err = cli("pair-rollout", "--robot", "static", "--human", "static", "--out", tmp_path / "o")
    one_line_error(code, err, "--env")
    code, _, err = cli("pair-rollout", "--env", "hrirobust/Reacher-v0", "--robot", "static", "--human", "static",
                       "--out", tmp_path / "o")
    one_line_error(code, err, "two-agent")
    assert not (tmp_path / "o").exists()


def test_a_policy_of_other_spaces_is_one_line(tmp_path, cli):
    import gymnasium as gym

    from hrirobust.rl.policies import Policy, save_policy, space_spec

    obs = gym.spaces.Box(-np.inf, np.inf, (10,), np.float64)
    act = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    save_policy(tmp_path / "p", Policy(space_spec(obs), space_spec(act), (8,)), "hrirobust/Reacher-v0")
    code, _, err = cli("pair-rollout", "--env", ITCH, "--robot", tmp_path / "p", "--human", "static",
                       "--episodes", "1", "--steps", "2", "--out", tmp_path / "o")
    one_line_error(code, err, "--robot", "10 observations")


def test_load_partner_takes_a_single_agent_robot_only_when_asked(tmp_path):
    from hrirobust.core.errors import UsageError
    from hrirobust.humans.partners import load_partner
    from hrirobust.rl.policies import Policy, save_policy

    box = {"type": "box", "shape": [30], "low": [-1.0] * 30, "high": [1.0] * 30}
    act = {"type": "box", "shape": [7], "low": [-1.0] * 7, "high": [1.0] * 7}
    save_policy(tmp_path / "robot", Policy(box, act, (8,)), "hrirobust/ItchScratchingStaticHuman-v0")
    assert load_partner(str(tmp_path / "robot"), "robot", single_agent_ok=True).act(np.zeros((2, 30))).shape == (2, 7)
    with pytest.raises(UsageError, match="has no agent 'robot'"):
        load_partner(str(tmp_path / "robot"), "robot")


def test_a_policy_artifact_that_recorded_its_env_is_rolled_out_there(population, tmp_path, cli):
    """A RIGID adversary (a plain policy artifact) recorded the env it was trained in
    (`meta.rigid.env_kwargs`); `pair-rollout --human ADV` must use it, not the env's defaults."""
    from hrirobust.humans.partners import load_partner, recorded_env
    from hrirobust.humans.population import load_member
    from hrirobust.rl.policies import save_policy

    m = load_member(population, MEMBER)
    kwargs = {**m["env_kwargs"], "max_episode_steps": 7}
    human = load_partner(f"{population}#{MEMBER}", "human")
    save_policy(tmp_path / "adv", {"human": human}, ITCH, meta={"rigid": {"env_kwargs": kwargs}})
    assert recorded_env(str(tmp_path / "adv")) == (ITCH, kwargs)
    assert recorded_env("static") is None and recorded_env(str(tmp_path / "missing")) is None
    code, _, err = cli("pair-rollout", "--robot", f"{population}#{MEMBER}", "--human", tmp_path / "adv",
                       "--episodes", "2", "--sample", "--out", tmp_path / "roll")
    assert code == 0, err
    t = load_pair_trajectories(tmp_path / "roll")
    assert t.env_kwargs == kwargs and t.rewards.shape == (2, 7)
