"""Population mixtures: a partner and its hidden parameters drawn per row and episode."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hrirobust.envs.assistive.reacher2d import AssistiveReacherVecEnv
from hrirobust.humans.mixture import (
    GroupedPartners,
    MixtureVecEnv,
    StackedPolicies,
    batched_partners,
)
from hrirobust.rl.policies import Policy, space_spec


def _policy(seed: int, obs_dim: int = 7, act_dim: int = 2, hidden=(8, 8)) -> Policy:
    import gymnasium as gym

    torch.manual_seed(seed)
    p = Policy(space_spec(gym.spaces.Box(-np.inf, np.inf, (obs_dim,))), space_spec(gym.spaces.Box(-1, 1, (act_dim,))),
               hidden)
    with torch.no_grad():
        p.obs_mean.uniform_(-0.5, 0.5)
        p.obs_var.uniform_(0.5, 2.0)
        p.log_std.uniform_(-1, 0)
        for m in (*p.actor_net, *p.critic_net):
            if isinstance(m, torch.nn.Linear):
                m.weight.mul_(20.0)  # actions far from zero, so a wrong member shows
    return p


MEMBERS = [{"alpha_h": -2.0, "k_h": 0.6, "human_action_penalty": 0.0},
           {"alpha_h": 0.5, "k_h": 1.4, "human_action_penalty": 3.0},
           {"alpha_h": 1.0, "k_h": 1.0, "human_action_penalty": 4.0}]


def test_stacked_policies_equal_each_members_own_act():
    pols = [_policy(i) for i in range(3)]
    st = StackedPolicies(pols)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(9, 7))
    idx = rng.integers(0, 3, 9)
    got = st.act(obs, idx, deterministic=True)
    want = np.stack([pols[m].act(obs[i:i + 1])[0] for i, m in enumerate(idx)])
    np.testing.assert_allclose(got, want, atol=1e-5)
    # a different architecture is refused, and batched_partners falls back to grouping
    with pytest.raises(ValueError):
        StackedPolicies([pols[0], _policy(5, hidden=(4,))])
    assert isinstance(batched_partners([pols[0], _policy(5, hidden=(4,))], 2), GroupedPartners)
    assert isinstance(batched_partners(pols, 2), StackedPolicies)


def test_mixture_draws_member_per_row_and_episode_and_steps_its_partner():
    pols = [_policy(i) for i in range(3)]
    env = AssistiveReacherVecEnv(8, max_episode_steps=5)
    mix = MixtureVecEnv(env, list(zip(pols, MEMBERS)), weights=[1, 1, 0], rng=np.random.default_rng(1))
    obs, info = mix.reset(seed=3)
    idx = info["partner_index"]
    assert set(idx) <= {0, 1}  # weight 0 is never drawn
    table = {k: np.array([m[k] for m in MEMBERS]) for k in MEMBERS[0]}
    for k in ("alpha_h", "k_h", "human_action_penalty"):
        np.testing.assert_allclose(info[k], table[k][idx])
    seen = set()
    for _ in range(12):
        human_obs = env._observe()["human"]
        expect = np.stack([pols[m].act(human_obs[i:i + 1])[0] for i, m in enumerate(mix.partner_index)])
        np.testing.assert_allclose(mix.next_partner_action, expect, atol=1e-5)
        before = mix.partner_index.copy()
        obs, rew, term, trunc, info = mix.step(np.zeros((8, 2)))
        np.testing.assert_array_equal(info["partner_index"], before)  # the step's own episode
        # the reward's human-action term uses the row's member's c_p
        pen = table["human_action_penalty"][before] * np.square(np.clip(expect, -1, 1)).sum(1)
        np.testing.assert_allclose(info["reward_terms"]["reward_human_action"], -pen, atol=1e-5)
        if trunc.any():
            new = info["reset_params"]["partner_index"]
            np.testing.assert_array_equal(new, mix.partner_index)
            np.testing.assert_allclose(info["reset_params"]["alpha_h"], table["alpha_h"][new])
            assert info["final_obs"].shape == (8, 11)
            seen.add(tuple(new))
    assert len(seen) == 2 and len({tuple(idx), *seen}) >= 2  # redrawn at every autoreset


def test_mixture_fixed_assignment_and_itch_rows():
    from hrirobust.envs.assistive.itch import ItchScratchingVecEnv

    env = ItchScratchingVecEnv(3, max_episode_steps=4)
    members = [(None, {"itch_s": 0.1, "itch_theta": -1.57, "human_action_penalty": 3.0}),
               (None, {"itch_s": 0.9, "itch_theta": 0.0, "human_action_penalty": 4.0})]
    mix = MixtureVecEnv(env, members, assign=[1, 0, 1])
    _, info = mix.reset(seed=0)
    np.testing.assert_allclose(info["itch_s"], [0.9, 0.1, 0.9])
    np.testing.assert_allclose(info["human_action_penalty"], [4.0, 3.0, 4.0])
    for _ in range(4):
        _, _, _, trunc, info = mix.step(np.zeros((3, 7)))
    assert trunc.all()
    np.testing.assert_allclose(info["reset_params"]["itch_s"], [0.9, 0.1, 0.9])
    np.testing.assert_allclose(info["reset_params"]["itch_theta"], [0.0, -1.57, 0.0])
    with pytest.raises(ValueError):
        MixtureVecEnv(ItchScratchingVecEnv(2), members, assign=[0, 2])
