"""Assistive tasks: scenes, the env contract over the registry, reward terms, scratch and food logic."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from hrirobust.envs import make, register_envs
from hrirobust.envs.assistive import ROBOT_ONLY, TWO_AGENT, make_vec
from hrirobust.envs.assistive.core import ASSETS
from hrirobust.envs.assistive.feeding import FeedingVecEnv
from hrirobust.envs.assistive.itch import ItchScratchingVecEnv, place_tool
from hrirobust.envs.assistive.reacher2d import PUSH, AssistiveReacherVecEnv, fingertip
from hrirobust.envs.assistive.wrappers import FixedPartnerVecEnv
from hrirobust.envs.features import TAGS

ALL_IDS = [*TWO_AGENT, *ROBOT_ONLY]


def _warnings(d: mujoco.MjData) -> dict[str, int]:
    return {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(d.warning) if w.number}


@pytest.mark.parametrize("scene", sorted(p.name for p in ASSETS.glob("scene_*.xml")))
def test_scene_compiles_and_steps_one_second_without_warnings(scene):
    m = mujoco.MjModel.from_xml_path(str(ASSETS / scene))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_step(m, d, nstep=int(round(1.0 / m.opt.timestep)))
    assert d.time == pytest.approx(1.0)
    assert _warnings(d) == {}
    assert np.isfinite(d.qpos).all()
    # Menagerie habits: visual and collision geoms in separate groups
    robot_human = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0 and m.geom(g).name not in ("floor",)]
    groups = {int(m.geom_group[g]) for g in robot_human if m.geom_contype[g] or m.geom_conaffinity[g]}
    assert 2 not in groups


@pytest.mark.parametrize("env_id", ["hrirobust/ItchScratching-v0", "hrirobust/Feeding-v0"])
def test_random_actions_for_one_second_raise_no_warnings(env_id):
    env = make_vec(env_id, 2)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(10):  # 10 steps of 0.1 s
        env.step({k: rng.uniform(-1, 1, (2, env.act_dims[k])) for k in ("robot", "human")})
    for d in env.unwrapped.datas:
        assert _warnings(d) == {}


def _rollout(env, seed, steps, rng):
    obs, _ = env.reset(seed=seed)
    out = [obs if isinstance(obs, dict) else {"obs": obs}]
    for _ in range(steps):
        act = _sample(env.single_action_space, env.num_envs, rng)
        obs, rew, term, trunc, info = env.step(act)
        out.append(obs if isinstance(obs, dict) else {"obs": obs})
        out.append({"reward": rew})
    return out


def _sample(space, n, rng):
    if isinstance(space, gym.spaces.Dict):
        return {k: rng.uniform(-1, 1, (n, *s.shape)) for k, s in space.spaces.items()}
    return rng.uniform(-1, 1, (n, *space.shape))


def _flat(obs):
    return np.concatenate([obs[k] for k in sorted(obs)], -1) if isinstance(obs, dict) else obs


def _contact_columns(env):
    """Columns of `_flat(obs)` that are contact forces/flags (zero until something touches)."""
    base = env.env if isinstance(env, FixedPartnerVecEnv) else env
    agents = sorted(base.obs_dims) if not isinstance(env, FixedPartnerVecEnv) else [env.learner]
    cols, off = [], 0
    for a in agents:
        cols += [off + (i % base.obs_dims[a]) for i in base.contact_obs[a]]
        off += base.obs_dims[a]
    return cols


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_env_contract(env_id):
    register_envs()
    env = make_vec(env_id, 3)
    a = _rollout(env, 7, 6, np.random.default_rng(1))
    b = _rollout(env, 7, 6, np.random.default_rng(1))
    for x, y in zip(a, b):  # same seed, same trajectory
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])
    # finite observations inside their spaces, no constant element, randomised starts
    rows = []
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        rows.append(_flat(obs))
        assert env.observation_space.contains(obs) if isinstance(obs, dict) else True
        for _ in range(4):
            obs, rew, term, trunc, info = env.step(_sample(env.single_action_space, 3, np.random.default_rng(seed)))
            rows.append(_flat(obs))
            assert np.isfinite(_flat(obs)).all() and np.isfinite(rew).all()
            names = env.unwrapped.feature_names
            assert info["features"].shape == (3, len(names)) and np.isfinite(info["features"]).all()
    allrows = np.delete(np.concatenate(rows), _contact_columns(env), axis=1)
    assert (allrows.std(0) > 0).all(), np.flatnonzero(allrows.std(0) == 0)
    assert not np.allclose(rows[0], rows[5])  # seed 0 vs seed 1 start
    assert set(env.unwrapped.feature_tags) <= set(TAGS)


@pytest.mark.parametrize("env_id", list(TWO_AGENT))
def test_single_env_api_and_reward_is_sum_of_terms(env_id):
    env = make(env_id)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"robot", "human"}
    assert env.observation_space.contains(obs)
    base = env.unwrapped
    assert len(base.feature_names) == len(base.feature_tags)
    for _ in range(5):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-9)
        assert set(info["reward_terms"]) == set(base.reward_terms)
        assert info["features"].shape == (len(base.feature_names),)
    vec = make_vec(env_id, 4)
    vec.reset(seed=1)
    _, rew, _, _, info = vec.step(_sample(vec.single_action_space, 4, np.random.default_rng(0)))
    np.testing.assert_allclose(rew, np.sum(list(info["reward_terms"].values()), axis=0))


def test_feature_layouts_follow_thesis():
    itch, feed = ItchScratchingVecEnv(1), FeedingVecEnv(1)
    assert len(itch.feature_names) == 43 and itch.feature_tags.count("causal") == 19
    assert itch.feature_tags.count("indicator") == 1 and "scratched" in itch.feature_names
    assert len(feed.feature_names) == 40 and feed.feature_tags.count("causal") == 19
    assert itch.obs_dims == {"robot": 30, "human": 14} and feed.obs_dims == {"robot": 25, "human": 10}
    assert ItchScratchingVecEnv(1, robot_observes_target=False).obs_dims["robot"] == 24


def _still(env):
    return {"robot": np.zeros((env.num_envs, 7)), "human": np.zeros((env.num_envs, env.act_dims["human"]))}


@pytest.mark.parametrize("depth,scores", [(0.004, True), (0.01, True), (0.025, False)])
def test_tool_on_itch_scratches_with_moderate_force_only(depth, scores):
    env = ItchScratchingVecEnv(1, itch_s=0.75, itch_theta=0.0)
    env.reset(seed=0)
    place_tool(env, 0, depth)
    _, rew, _, _, info = env.step(_still(env))
    assert bool(info["scratched"][0]) is scores
    obs = env._observe()  # the contact-force observation elements see the contact
    assert obs["robot"][0, -1] > 0 and obs["human"][0, -1] > 0
    if scores:
        assert 0 < info["force_at_target"][0] < 10 and info["reward_terms"]["reward_scratch"][0] == 5.0
    else:
        assert info["force_at_target"][0] >= 10 and info["reward_terms"]["reward_high_force"][0] < 0
    # the contact has not moved: no second scratch
    _, _, _, _, info = env.step(_still(env))
    assert not info["scratched"][0]


def test_scratch_needs_contact_near_the_itch():
    env = ItchScratchingVecEnv(1, itch_s=0.75, itch_theta=0.0)
    env.reset(seed=0)
    place_tool(env, 0, 0.006)
    env.itch_pt[0, 2] += 0.08  # move the itch 8 cm along the forearm, away from the tool
    env._read_state()
    _, _, _, _, info = env.step(_still(env))
    assert not info["scratched"][0] and info["tool_force"][0] > 0


def test_itch_regions_and_line_mode():
    env = ItchScratchingVecEnv(64, itch_region=["q4"], itch_mode="line")
    _, _ = env.reset(seed=0)
    assert (env.itch_s >= 0.75).all() and np.allclose(env.itch_theta, -np.pi / 2)
    assert (env.itch_limb == 1).all()  # q4 lies on the forearm
    env = ItchScratchingVecEnv(64, itch_mode="exposed")
    env.reset(seed=0)
    assert (env.itch_theta >= -0.7 * np.pi).all() and (env.itch_theta <= 0.3 * np.pi).all()
    assert env.itch_s.min() < 0.25 and env.itch_s.max() > 0.75


def test_particle_in_mouth_counts_as_delivered():
    env = FeedingVecEnv(1)
    env.reset(seed=0)
    d, m = env.datas[0], env.model
    a, v = env.food_qadr[0], env.food_dadr[0]
    d.qpos[a:a + 3] = d.site_xpos[env.mouth_site]
    # thrown up at g t / 2, so that it is back at the mouth at the end of the 0.1 s step
    d.qvel[v:v + 6] = (0, 0, 9.81 * 0.05, 0, 0, 0)
    mujoco.mj_forward(m, d)
    _, _, _, _, info = env.step(_still(env))
    assert info["delivered"][0] == 1
    assert info["features"][0, env.feature_names.index("foods_in_mouth")] == 1
    assert info["reward_terms"]["reward_food"][0] == 20.0
    assert info["reward_terms"]["reward_food_velocity"][0] < 0
    _, _, _, _, info = env.step(_still(env))  # counted once, then out of play
    assert info["delivered"][0] == 1 and info["reward_terms"]["reward_food"][0] == 0.0


def test_spilled_food_is_counted():
    env = FeedingVecEnv(1)
    env.reset(seed=0)
    d = env.datas[0]
    a = env.food_qadr[3]
    d.qpos[a:a + 3] = d.site_xpos[env.tool_site] + (0.0, -0.3, 0.0)
    mujoco.mj_forward(env.model, d)
    _, _, _, _, info = env.step(_still(env))
    assert info["spilled"][0] == 1 and info["reward_terms"]["reward_food"][0] == -5.0


def test_food_stays_on_a_still_spoon():
    env = FeedingVecEnv(2)
    env.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = env.step(_still(env))
    assert (info["spilled"] == 0).all() and (info["delivered"] == 0).all()


def test_reacher_push_reveals_hidden_angle():
    env = AssistiveReacherVecEnv(1, alpha_h=0.5, k_h=1.0)
    env.reset(seed=0)
    env.h[:] = fingertip(env.q)  # in contact
    obs, _, _, _, info = env.step({"robot": np.zeros((1, 2)), "human": np.zeros((1, 2))})
    push = obs["robot"][0, 8:10]
    np.testing.assert_allclose(push, PUSH * np.array([np.cos(0.5 + np.pi / 2), np.sin(0.5 + np.pi / 2)]))
    assert info["alpha_h"][0] == 0.5 and info["k_h"][0] == 1.0


def test_static_and_fixed_partner_wrappers():
    from hrirobust.rl.policies import Policy, space_spec
    from hrirobust.rl.vec import make_vec_env

    env = make_vec_env("hrirobust/ItchScratchingStaticHuman-v0", 2)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, 30)
    q0 = env.env.qpos[:, env.env.h_qadr].copy()
    for _ in range(3):
        obs, rew, term, trunc, info = env.step(np.ones((2, 7)))
    np.testing.assert_allclose(env.env.qpos[:, env.env.h_qadr], q0, atol=0.02)  # the static human holds still
    base = make_vec("hrirobust/Feeding-v0", 2)
    human = Policy(space_spec(base.single_observation_space["human"]), space_spec(base.single_action_space["human"]))
    w = FixedPartnerVecEnv(base, "robot", human)
    obs, _ = w.reset(seed=0)
    obs, rew, term, trunc, info = w.step(np.zeros((2, 7)))
    assert obs.shape == (2, 25) and rew.shape == (2,) and "features" in info
    hw = FixedPartnerVecEnv(make_vec("hrirobust/AssistiveReacher-v0", 2, max_episode_steps=2), "human", None)
    hw.reset(seed=0)
    hw.step(np.zeros((2, 2)))
    obs, _, _, trunc, info = hw.step(np.zeros((2, 2)))
    assert trunc.all() and info["final_obs"].shape == (2, 7)


def test_food_hitting_the_person_costs_once():
    env = FeedingVecEnv(1)
    env.reset(seed=0)
    d = env.datas[0]
    a = env.food_qadr[2]
    head = d.site_xpos[env.model.site("head_center").id]
    top = head + d.xmat[env.head_body].reshape(3, 3) @ np.array([0.0, 0.0, 0.11 + 0.004])
    d.qpos[a:a + 3] = top
    mujoco.mj_forward(env.model, d)
    _, _, _, _, info = env.step(_still(env))
    assert info["hit_human"][0] == 1 and info["reward_terms"]["reward_food_hit"][0] == -1.0
    _, _, _, _, info = env.step(_still(env))
    assert info["hit_human"][0] == 1 and info["reward_terms"]["reward_food_hit"][0] == 0.0


@pytest.mark.slow
def test_cooptimize_on_ray(tmp_path):
    from hrirobust.humans.population import CooptimizeConfig, cooptimize, load_population

    (tmp_path / "p.yaml").write_text("env: hrirobust/AssistiveReacher-v0\nreacher: {train: 1, test: 1}\n")
    cfg = CooptimizeConfig(population=str(tmp_path / "p.yaml"), steps=64, num_envs=2, n_steps=16, epochs=1,
                           eval_episodes=2, executor="ray", jobs=2)
    res = cooptimize(cfg, tmp_path / "pop")
    members, meta = load_population(tmp_path / "pop")
    assert res["members"] == 2 and set(meta["splits"]) == {"train", "test"}


def test_a_scripted_spoon_feeds_without_spilling():
    """Jacobian IK on the servo targets brings the level spoon to the mouth: the task is solvable."""
    env = FeedingVecEnv(2)
    env.reset(seed=0)
    m = env.model
    jdof = m.jnt_dofadr[m.actuator_trnid[env.r_act, 0]]
    for _ in range(45):
        acts = np.zeros((2, 7))
        for i, d in enumerate(env.datas):
            goal = d.site_xpos[env.mouth_site] + np.array([0.025, 0.0, -0.005])
            R = d.xmat[env.tool_body].reshape(3, 3)
            err = np.concatenate([goal - d.site_xpos[env.tool_site], 0.5 * np.cross(R[:, 0], [0, 0, 1])])
            jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jp, jr, env.tool_site)
            J = np.concatenate([jp[:, jdof], 0.5 * jr[:, jdof]])
            acts[i] = np.clip(J.T @ np.linalg.solve(J @ J.T + 1e-3 * np.eye(6), err) / 0.05 * 0.3, -1, 1)
        _, _, _, _, info = env.step({"robot": acts, "human": np.zeros((2, 3))})
    assert (info["delivered"] >= 6).all() and (info["spilled"] == 0).all() and info["success"].all()
