"""The functional driving core: dynamics, features, violations, difficulty, distributions, gym."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from hrirobust.envs import register_envs
from hrirobust.envs.driving import core
from hrirobust.envs.driving.distributions import M_DEPLOY, M_DEVEL

F = {n: i for i, n in enumerate(core.FEATURES)}
V = {n: i for i, n in enumerate(core.VIOLATIONS)}
FAR = [0.13, 50.0, 0.13, 60.0, 0.13, 70.0, 0.13, 80.0]  # everything far ahead


def state(x=0.0, y=0.0, h=math.pi / 2, v=0.7, env=FAR):
    return torch.tensor([[x, y, h, v, *env]])


def test_step_follows_the_dynamics_and_moves_the_human_cars():
    s = state(x=0.01, y=0.2, h=1.0, v=0.6, env=[0.0, 1.0, 0.13, 2.0, -0.13, 0.5, 0.0, 0.7])
    u = torch.tensor([[0.2, -0.1]])
    n = core.step(s, u)[0]
    dt = core.DT
    assert n[0] == pytest.approx(0.01 + dt * 0.6 * math.cos(1.0))
    assert n[1] == pytest.approx(0.2 + dt * 0.6 * math.sin(1.0))
    assert n[2] == pytest.approx(1.0 + dt * 0.6 * 0.2)
    assert n[3] == pytest.approx(0.6 + dt * (-0.1 - core.FRICTION * 0.6))
    assert n[5] == pytest.approx(1.0 + dt * core.CAR_SPEED) and n[7] == pytest.approx(2.0 + dt * core.CAR_SPEED)
    assert n[4] == 0.0 and n[8:].tolist() == pytest.approx([-0.13, 0.5, 0.0, 0.7])


def test_batched_step_equals_rows_alone(rng):
    s = torch.tensor(rng.normal(size=(7, 12)), dtype=torch.float32)
    u = torch.tensor(rng.normal(size=(7, 2)), dtype=torch.float32)
    batched = core.step(s, u)
    for i in range(7):
        assert torch.equal(core.step(s[i:i + 1], u[i:i + 1])[0], batched[i])


def test_features_are_the_unnormalised_densities_of_the_authors_code():
    """rdb-cl worlds/week6.py: Gaussian densities with sigmas car (0.0375, 0.16), cones
    (0.0375, 0.32), lane 0.16; speed (v - 0.8)^2 capped at 0.5; control 2|u|^2; fences from a
    crash line at +-0.14125, capped at 3 lane widths."""
    zero = torch.zeros(1, 2)
    phi = core.features(state(x=core.GOAL_LANE, v=core.GOAL_SPEED), zero)[0]
    assert phi[F["speed"]] == 0 and phi[F["control"]] == 0
    assert phi[F["lane"]] == pytest.approx(1 / (math.sqrt(2 * math.pi) * 0.16))
    assert phi[F["car"]] == pytest.approx(0, abs=1e-6) and phi[F["obstacle"]] == pytest.approx(0, abs=1e-6)
    assert phi[F["fence"]] == 0
    phi = core.features(state(v=0.4), torch.tensor([[core.STEER_BOUND, core.THROTTLE_BOUND]]))[0]
    assert phi[F["speed"]] == pytest.approx(-0.16)
    assert phi[F["control"]] == pytest.approx(-2 * (0.3 ** 2 + 0.5 ** 2))
    assert phi[F["lane"]] == pytest.approx(math.exp(-0.5 * (0.13 / 0.16) ** 2) / (math.sqrt(2 * math.pi) * 0.16))
    assert core.features(state(v=2.0), zero)[0, F["speed"]] == pytest.approx(-0.25)  # capped at 0.5
    # on top of one car and one cone: the densities' peaks
    env = [0.0, 0.0, 0.13, 9.0, 0.0, 0.0, 0.13, 9.0]
    phi = core.features(state(env=env), zero)[0]
    assert phi[F["car"]] == pytest.approx(-1 / (2 * math.pi * 0.0375 * 0.16), rel=1e-4)
    assert phi[F["obstacle"]] == pytest.approx(-1 / (2 * math.pi * 0.0375 * 0.32), rel=1e-4)
    # fences: crash lines just outside the outer lane centres; far outside is capped
    assert core.FENCE_LINE == pytest.approx(0.14125)
    assert core.features(state(x=0.2), zero)[0, F["fence"]] == pytest.approx(-(0.2 - 0.14125))
    assert core.features(state(x=-0.2), zero)[0, F["fence"]] == pytest.approx(-(0.2 - 0.14125))
    assert core.features(state(x=-5.0), zero)[0, F["fence"]] == pytest.approx(-core.FENCE_CAP)


def test_violations_on_hand_built_states():
    zero = torch.zeros(1, 2)

    def fired(s, u=zero):
        return {n for n, b in zip(core.VIOLATIONS, core.violations(s, u)[0].tolist()) if b}

    assert fired(state(x=core.GOAL_LANE)) == set()
    assert fired(state(x=core.GOAL_LANE, v=1.0)) == {"overspeed"}
    assert fired(state(x=core.GOAL_LANE, v=0.0)) == {"underspeed"}
    assert fired(state(x=core.GOAL_LANE), torch.tensor([[0.29, 0.0]])) == {"uncomfortable"}
    assert fired(state(x=core.GOAL_LANE), torch.tensor([[0.1, -0.39]])) == {"uncomfortable"}
    assert fired(state(x=core.GOAL_LANE), torch.tensor([[0.1, 0.3]])) == set()
    env = [-0.13, 0.05, 0.13, 9.0, 0.13, 9.0, 0.13, 9.5]
    assert fired(state(x=core.GOAL_LANE, env=env)) == {"collision"}
    env = [0.13, 9.0, 0.13, 9.5, -0.13, 0.03, 0.13, 9.0]
    assert fired(state(x=core.GOAL_LANE, env=env)) == {"crash_object"}
    assert fired(state(x=-0.3)) == {"offtrack"}
    assert fired(state(x=core.WRONG_LANE)) == {"wrong_lane"}


def test_difficulty_sums_inverse_distances():
    env = torch.tensor([[0.0, 1.0, 0.0, 2.0, 0.0, 0.5, 0.0, 4.0]])
    assert core.difficulty(env)[0] == pytest.approx(1 + 0.5 + 2 + 0.25)


def test_rollout_matches_repeated_steps(rng):
    env = M_DEVEL.sample(3, rng)
    u = torch.tensor(rng.uniform(-0.3, 0.3, size=(3, 4, 2)), dtype=torch.float32)
    states, feats = core.rollout(env, u)
    s = core.initial(env)
    for t in range(4):
        s = core.step(s, u[:, t])
        assert torch.allclose(states[:, t + 1], s)
        assert torch.allclose(feats[:, t], core.features(s, u[:, t]))


def test_distributions_are_the_authors_grids_and_deploy_is_closer(rng):
    assert M_DEVEL.count() == 274_400  # the thesis' "274k"
    assert M_DEPLOY.count() == 98_000
    dev, dep = M_DEVEL.sample(2000, rng), M_DEPLOY.sample(2000, rng)
    for d, env in ((M_DEVEL, dev), (M_DEPLOY, dep)):
        assert d.valid(env).all()
        assert (env[:, 0] == 0.0).all() and (env[:, 2] == pytest.approx(-core.LANE_WIDTH))
        # rdb-cl's filter: no cone in the ego lane, no car on the ego car's nose
        assert (env[:, [4, 6]].abs() >= core.CAR_WIDTH).all()
        on_nose = (env[:, 1] > -core.CAR_LENGTH) & (env[:, 1] < 2 * core.CAR_LENGTH)
        assert not on_nose.any()
    # deploy draws the cars closer to the ego car: a heavier tail of difficulty
    assert dep[:, [1, 3]].abs().mean() < dev[:, [1, 3]].abs().mean()
    assert core.difficulty(dep).mean() > core.difficulty(dev).mean()
    # most of M_devel is nearly empty around the ego car; dense scenes are rare
    d = core.difficulty(M_DEVEL.enumerate())
    assert float(d.median()) < 0.4 * float(d.max())
    hard = M_DEVEL.hardest(1000)
    assert hard.shape == (1000, 8) and core.difficulty(hard).min() >= torch.quantile(d, 0.99)
    assert M_DEVEL.sample(5, np.random.default_rng(3)).equal(M_DEVEL.sample(5, np.random.default_rng(3)))


def test_grid_enumeration_and_indexing():
    allenv = M_DEPLOY.enumerate()
    assert 0 < allenv.shape[0] < M_DEPLOY.grid_size
    assert M_DEPLOY.valid(allenv).all()
    first = M_DEPLOY.from_index(np.array([0, M_DEPLOY.grid_size - 1]))
    assert first[0].tolist() == pytest.approx([a[0] for a in M_DEPLOY.axes])
    assert first[1].tolist() == pytest.approx([a[-1] for a in M_DEPLOY.axes])


def test_gym_wrapper_reward_is_the_sum_of_its_terms():
    assert "hrirobust/Driving-v0" in register_envs()
    env = gym.make("hrirobust/Driving-v0")
    obs, info = env.reset(seed=0)
    obs2, _ = gym.make("hrirobust/Driving-v0").reset(seed=0)
    assert np.array_equal(obs, obs2) and env.observation_space.contains(obs)
    assert env.unwrapped.feature_names == core.FEATURES
    total, steps = 0.0, 0
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert r == pytest.approx(sum(info[f"reward_{n}"] for n in core.FEATURES))
        assert info["features"].shape == (6,) and info["violations"].shape == (7,)
        total += r
        steps += 1
        done = term or trunc
    assert steps == 10
    fixed, _ = env.reset(options={"env": FAR})
    assert fixed[4:].tolist() == pytest.approx(FAR)


def test_render_writes_a_png(tmp_path, rng):
    from hrirobust.envs.driving.render import render_png

    env = M_DEVEL.sample(1, rng)
    states, _ = core.rollout(env, torch.zeros(1, 10, 2))
    p = render_png(tmp_path / "env.png", env[0], [states[0]], ["zero controls"])
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
