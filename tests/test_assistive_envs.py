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
        assert env.observation_space.contains(obs)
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
    # the thesis' 43 (19 causal) in its order, then the two forces the reward reads (EPIC's closed form)
    assert len(itch.feature_names) == 45 and itch.feature_tags.count("causal") == 21
    assert itch.feature_names[42] == "scratched" and itch.feature_names[43:] == ("force_at_target", "force_nonarm")
    assert itch.feature_tags.count("indicator") == 1 and "scratched" in itch.feature_names
    assert len(feed.feature_names) == 40 and feed.feature_tags.count("causal") == 19
    assert itch.obs_dims == {"robot": 30, "human": 34} and feed.obs_dims == {"robot": 25, "human": 10}
    assert ItchScratchingVecEnv(1, robot_observes_target=False).obs_dims["robot"] == 24


def _still(env):
    return {"robot": np.zeros((env.num_envs, 7)), "human": np.zeros((env.num_envs, env.act_dims["human"]))}


def _robot(env, a):
    return {"robot": np.asarray(a, float).reshape(1, 7), "human": np.zeros((1, env.act_dims["human"]))}


def _skin_normal(env, row=0):
    return env.limb_mat[row] @ np.array([np.cos(env.itch_theta[row]), np.sin(env.itch_theta[row]), 0.0])


def _tip_action(env, delta, row=0, gain=1 / 0.05):
    """Robot action moving the tool tip by `delta` (m): Jacobian pseudo-inverse, clipped to [-1, 1]."""
    m, d = env.model, env.datas[row]
    jdof = m.jnt_dofadr[m.actuator_trnid[env.r_act, 0]]
    jp = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, None, env.tool_site)
    J = jp[:, jdof]
    return np.clip(gain * J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), delta), -1, 1)


def _press_action(env, row=0):
    """The full action (largest element 1) that drives the tool tip straight into the skin."""
    a = _tip_action(env, -_skin_normal(env, row), row, gain=1.0)
    return a / np.abs(a).max()


@pytest.mark.parametrize("depth", [0.004, 0.01])
def test_a_light_touch_on_the_itch_scratches(depth):
    env = ItchScratchingVecEnv(1, itch_s=0.75, itch_theta=0.0)
    env.reset(seed=0)
    place_tool(env, 0, depth)
    _, rew, _, _, info = env.step(_still(env))
    assert info["scratched"][0]
    assert 0 < info["force_at_target"][0] < 10 and info["reward_terms"]["reward_scratch"][0] == 5.0
    obs = env._observe()  # the contact-force observation elements see the contact
    assert obs["robot"][0, -1] > 0 and obs["human"][0, -1] > 0 and obs["human"][0, -2] > 0
    # the contact has not moved: no second scratch
    _, _, _, _, info = env.step(_still(env))
    assert not info["scratched"][0]


def test_pressing_hard_is_penalised_and_scores_no_scratch():
    env = ItchScratchingVecEnv(1, itch_s=0.75, itch_theta=0.0)
    env.reset(seed=0)
    place_tool(env, 0, 0.01)
    _, _, _, _, info = env.step(_robot(env, _press_action(env)))
    assert info["force_at_target"][0] >= 10 and not info["scratched"][0]
    assert info["reward_terms"]["reward_high_force"][0] == pytest.approx(-0.05 * info["force_at_target"][0])


@pytest.mark.parametrize("static_human", [False, True])
def test_pressing_then_zero_action_does_not_wind_up_force(static_human):
    """Drive the tool into the forearm (towards a point 3 cm under the skin at the itch) for 1 s,
    then zero action for 2 s (20 steps): servo targets follow the measured joint angles, so the
    force falls away instead of staying (accumulated targets held 90-315 N; docs/assistive.md)."""
    env = ItchScratchingVecEnv(1, itch_s=0.75, itch_theta=0.0)
    if static_human:
        env.hold_still("human")
    env.reset(seed=0)
    place_tool(env, 0, 0.0)
    for _ in range(10):
        goal = env.target[0] + _skin_normal(env) * (0.015 - 0.03)
        _, _, _, _, info = env.step(_robot(env, _tip_action(env, goal - env.tool_pos[0])))
    assert info["tool_force"][0] > 10  # still pressing into the arm when the action stops
    held = []
    for _ in range(20):
        _, _, _, _, info = env.step(_still(env))
        held.append(info["tool_force"][0])
    assert max(held) < 30 and held[-1] < 1, held


@pytest.mark.parametrize("itch,static_human", [((0.75, 0.0), False), ((0.25, 0.0), True)])
def test_a_scripted_scratcher_succeeds(itch, static_human):
    """Stroking the skin around the itch (±1.2 cm along the limb, 6 mm deep) scores >= 25 scratches in
    100 steps: the scratch rule and its force limit work with the measured-angle control."""
    env = ItchScratchingVecEnv(1, itch_s=itch[0], itch_theta=itch[1])
    if static_human:
        env.hold_still("human")
    env.reset(seed=0)
    place_tool(env, 0, 0.0)
    forces = []
    for t in range(100):
        side = 1 if (t // 2) % 2 else -1
        goal = env.target[0] + _skin_normal(env) * (0.015 - 0.006) + env.limb_mat[0][:, 2] * 0.012 * side
        _, _, _, _, info = env.step(_robot(env, _tip_action(env, goal - env.tool_pos[0])))
        forces.append(info["force_at_target"][0])
    assert info["scratches"][0] >= 25 and info["success"][0]
    assert np.median([f for f in forces if f > 0]) < 10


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
    from hrirobust.humans.cooptimize import CooptimizeConfig, cooptimize
    from hrirobust.humans.population import load_population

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


def test_human_action_penalty_is_on_the_action_the_policy_outputs():
    """Thesis eq. 5.3: -c_p |a_H|^2 on the human's action, clipped to [-1, 1] (not on the applied delta)."""
    itch = ItchScratchingVecEnv(2, human_action_penalty=3.0)
    itch.reset(seed=0)
    _, _, _, _, info = itch.step({"robot": np.zeros((2, 7)), "human": np.array([[0.5] * 10, [2.0] * 10])})
    np.testing.assert_allclose(info["reward_terms"]["reward_human_action"], [-3.0 * 10 * 0.25, -3.0 * 10])
    feed = FeedingVecEnv(1, human_action_penalty=3.5)
    feed.reset(seed=0)
    _, _, _, _, info = feed.step({"robot": np.zeros((1, 7)), "human": np.ones((1, 3))})
    assert info["reward_terms"]["reward_human_action"][0] == pytest.approx(-3.5 * 3)
    reach = AssistiveReacherVecEnv(1, human_action_penalty=4.0)
    reach.reset(seed=0)
    _, _, _, _, info = reach.step({"robot": np.zeros((1, 2)), "human": np.array([[1.0, 0.0]])})
    assert info["reward_terms"]["reward_human_action"][0] == pytest.approx(-4.0)


def _rollout_terms(env, steps=5):
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    out = []
    for _ in range(steps):
        _, _, _, _, info = env.step(_sample(env.single_action_space, env.num_envs, rng))
        out.append(info["reward_terms"])
    return out


def test_reward_weights_presets_and_overrides():
    from hrirobust.core.errors import UsageError
    from hrirobust.envs.assistive.itch import PRESETS, WEIGHTS

    assert ItchScratchingVecEnv(1).weights == WEIGHTS and WEIGHTS["contact_nonarm"] == 0.0
    assert PRESETS["rigid"]["distance"] > WEIGHTS["distance"] and PRESETS["rigid"]["contact_nonarm"] > 0
    base = _rollout_terms(ItchScratchingVecEnv(2))
    custom = _rollout_terms(ItchScratchingVecEnv(2, reward_weights={"distance": 3.0, "velocity": 0.0}))
    rigid = _rollout_terms(ItchScratchingVecEnv(2, reward_weights="rigid"))
    for b, c, r in zip(base, custom, rigid):
        np.testing.assert_allclose(c["reward_distance"], 3.0 * b["reward_distance"])
        np.testing.assert_allclose(r["reward_distance"], 2.0 * b["reward_distance"])
        assert (c["reward_velocity"] == 0).all() and (b["reward_velocity"] < 0).all()
        np.testing.assert_array_equal(c["reward_action"], b["reward_action"])
    feed = _rollout_terms(FeedingVecEnv(1, reward_weights={"distance": 0.5}))
    assert feed[0]["reward_distance"][0] < 0
    for cls, bad, needle in [(ItchScratchingVecEnv, {"distanse": 1.0}, "distanse"), (ItchScratchingVecEnv, "rigd", "rigd"),
                             (FeedingVecEnv, {"scratch": 1.0}, "scratch"), (AssistiveReacherVecEnv, {"food": 1.0}, "food")]:
        with pytest.raises(UsageError, match=needle):
            cls(1, reward_weights=bad)


def _put_tip(env, goal, row=0):
    """Test helper: set the robot's joints so that the tool tip is at `goal` (position IK)."""
    m, d = env.model, env.datas[row]
    for _ in range(300):
        mujoco.mj_forward(m, d)
        err = goal - d.site_xpos[env.tool_site]
        if np.linalg.norm(err) < 1e-6:
            break
        d.qpos[env.r_qadr] += 0.5 * _tip_action(env, err, row, gain=1.0)
    env.ctrl[row, env.r_act] = d.qpos[env.r_qadr]
    d.qvel[:] = 0
    mujoco.mj_forward(m, d)
    env._read_state()
    env.prev_tool[row] = env.tool_pos[row]


def test_contact_off_the_arms_costs_in_the_rigid_preset():
    """Thesis §6.6: robot contact anywhere but the arms is penalised (RIGID's preset only)."""
    for weights in (None, "rigid"):
        env = ItchScratchingVecEnv(1, reward_weights=weights)
        env.hold_still("human")
        env.reset(seed=0)
        thigh = env.datas[0].geom_xpos[env.model.geom("thigh_right").id]
        _put_tip(env, thigh + (0.1, 0.0, 0.07 + 0.015 - 0.005))  # 5 mm into the top of the right thigh
        _, _, _, _, info = env.step(_still(env))
        f = info["force_nonarm"][0]
        assert f > 1 and f == pytest.approx(info["force_on_human"][0])
        want = 0.0 if weights is None else -0.05 * f
        assert info["reward_terms"]["reward_contact_nonarm"][0] == pytest.approx(want)
    env = ItchScratchingVecEnv(1, reward_weights="rigid", itch_s=0.75, itch_theta=0.0)
    env.reset(seed=0)
    place_tool(env, 0, 0.004)
    _, _, _, _, info = env.step(_still(env))
    assert info["force_on_human"][0] > 0 and info["force_nonarm"][0] == 0  # the forearm is an arm


def test_two_point_itches():
    from hrirobust.core.errors import UsageError
    from hrirobust.envs.assistive.itch import FORE_LEN, TWO_POINTS, UPPER_LEN

    env = ItchScratchingVecEnv(64, itch_mode="two_point")
    env.reset(seed=0)
    np.testing.assert_allclose(np.sort(np.unique(env.itch_s)), TWO_POINTS)
    assert np.allclose(env.itch_theta, -np.pi / 2) and 10 < env.itch_limb.sum() < 54  # both drawn
    np.testing.assert_allclose(env.itch_pt[:, 2], np.where(env.itch_limb == 1, -FORE_LEN / 2, -UPPER_LEN / 2))
    env.step(_still(env))
    env = ItchScratchingVecEnv(8, itch_mode="two_point", itch_region="q4")
    env.reset(seed=0)
    assert (env.itch_limb == 1).all()
    with pytest.raises(UsageError, match="two_point"):
        ItchScratchingVecEnv(1, itch_mode="two_point", itch_region="q1")


@pytest.mark.parametrize("mode", ["around", "line", "exposed", "two_point"])
def test_the_human_observes_its_itch_and_the_robot_only_when_told(mode):
    for robot_sees in (False, True):
        env = ItchScratchingVecEnv(3, itch_mode=mode, robot_observes_target=robot_sees)
        obs, info = env.reset(seed=0)
        for _ in range(2):
            h, r, target = obs["human"], obs["robot"], info["itch_pos"]
            np.testing.assert_allclose(h[:, 10:13], target)
            np.testing.assert_allclose(h[:, 7:10], h[:, 0:3] - target)
            windows = [np.allclose(r[:, j:j + 3], target) for j in range(r.shape[1] - 2)]
            assert any(windows) is robot_sees
            obs, _, _, _, info = env.step(_still(env))


def test_hidden_parameters_in_reset_info_and_after_autoreset():
    env = ItchScratchingVecEnv(3, max_episode_steps=2, human_action_penalty=3.0)
    obs, info = env.reset(seed=0)
    first = {k: info[k].copy() for k in ("itch_s", "itch_theta", "itch_pos")}
    assert (info["human_action_penalty"] == 3.0).all()
    _, _, _, trunc, info = env.step(_still(env))
    assert not trunc.any() and "reset_params" not in info
    np.testing.assert_array_equal(info["itch_s"], first["itch_s"])
    obs, _, _, trunc, info = env.step(_still(env))
    assert trunc.all()
    # info describes the step just taken (the finished episodes) ...
    np.testing.assert_array_equal(info["itch_s"], first["itch_s"])
    np.testing.assert_array_equal(info["itch_theta"], first["itch_theta"])
    # ... and reset_params the episodes the returned observations begin
    new = info["reset_params"]
    np.testing.assert_array_equal(new["itch_s"], env.itch_s)
    assert not np.allclose(new["itch_s"], first["itch_s"])
    np.testing.assert_allclose(obs["human"][:, 10:13], new["itch_pos"])
    reach = AssistiveReacherVecEnv(2, max_episode_steps=1)
    _, info = reach.reset(seed=0)
    alpha = info["alpha_h"].copy()
    _, _, _, _, info = reach.step({"robot": np.zeros((2, 2)), "human": np.zeros((2, 2))})
    np.testing.assert_array_equal(info["alpha_h"], alpha)
    assert not np.allclose(info["reset_params"]["alpha_h"], alpha) and "k_h" in info["reset_params"]


def test_single_envs_truncate_at_their_own_episode_length_and_report_reset_info():
    from hrirobust.envs.assistive.itch import ItchScratchingEnv
    from hrirobust.envs.assistive.wrappers import make_robot_env

    for env in (ItchScratchingEnv(max_episode_steps=3, itch_s=0.3, itch_theta=0.0),
                make_robot_env("itch", max_episode_steps=3, itch_s=0.3, itch_theta=0.0)):
        _, info = env.reset(seed=0)
        assert info["itch_s"] == pytest.approx(0.3) and info["itch_pos"].shape == (3,)
        truncs = [env.step(env.action_space.sample() if not isinstance(env.action_space, gym.spaces.Dict)
                           else {k: np.zeros(s.shape) for k, s in env.action_space.spaces.items()})[3]
                  for _ in range(3)]
        assert truncs == [False, False, True]
        _, info = env.reset()
        assert info["itch_s"] == pytest.approx(0.3)


def _fresh_python(code: str, **env_vars) -> str:
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"} | env_vars
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout


def test_importing_the_envs_registers_every_env_without_loading_simulators():
    import json

    out = _fresh_python("""import hrirobust.envs
import json, sys
import gymnasium as gym
ids = sorted(k for k in gym.registry if k.startswith("hrirobust/"))
heavy = [m for m in ("torch", "mujoco", "Box2D") if m in sys.modules]
gym.make("hrirobust/AssistiveReacher-v0").reset(seed=0)
print(json.dumps({"ids": ids, "heavy": heavy}))""")
    res = json.loads(out.strip().splitlines()[-1])
    assert res["ids"] == register_envs() and len(res["ids"]) >= 8 and res["heavy"] == []


def test_mujoco_gl_is_chosen_before_mujoco_is_imported():
    code = ("import hrirobust.envs.assistive.itch, os\nfrom mujoco.rendering.classic import gl_context\n"
            "print(os.environ['MUJOCO_GL'], gl_context._MUJOCO_GL)")
    assert _fresh_python(code).split() == ["egl", "egl"]
    assert _fresh_python(code, MUJOCO_GL="osmesa").split() == ["osmesa", "osmesa"]  # the user's choice wins


def test_the_presenting_posture_turns_an_inner_itch_towards_the_robot():
    """itch_posture: an itch on the inner side (facing the body at home) faces the tool's home
    position in its presenting posture, within the joints' ranges and without the arm in the body;
    an itch that already faces the robot keeps the home posture; the same posture every call."""
    from hrirobust.envs.assistive import itch_posture as ip

    k = ip._scene()
    home = k["home"][k["qadr"]]
    for s, theta in ((0.28, 1.39), (0.86, 2.86), (0.61, 1.86)):
        assert ip.facing(s, theta) < 0  # faces away at home
        q = ip.presenting_posture(s, theta)
        assert ip.facing(s, theta, q) > ip.KEEP_FACING
        assert (q >= k["lo"]).all() and (q <= k["hi"]).all() and not ip._penetrates(k, q)
        assert np.array_equal(q[~k["moved"]], home[~k["moved"]])  # pecs and wrist stay at home
        ip._posture_of_cell.cache_clear()
        assert np.array_equal(ip.presenting_posture(s, theta), q)
    assert np.array_equal(ip.presenting_posture(0.2, -np.pi / 2), home)  # the lateral line faces it


def test_human_start_present_starts_each_row_in_its_itchs_posture():
    from hrirobust.core.errors import UsageError
    from hrirobust.envs.assistive.itch_posture import facing, presenting_posture

    with pytest.raises(UsageError, match="human_start"):
        ItchScratchingVecEnv(1, human_start="turned")
    a = ItchScratchingVecEnv(8, itch_mode="around", max_episode_steps=5)
    b = ItchScratchingVecEnv(8, itch_mode="around", max_episode_steps=5, human_start="present")
    a.reset(seed=3)
    b.reset(seed=3)
    # the same draws (itches, noise): only the human's posture differs
    assert np.array_equal(a.itch_s, b.itch_s) and np.array_equal(a._q_robot, b._q_robot)
    home = a.model.key_qpos[a.home][a.h_qadr]
    for i in range(8):
        q = presenting_posture(b.itch_s[i], b.itch_theta[i])
        assert np.allclose(b._q_human[i] - q, a._q_human[i] - home, atol=1e-9) or (
            np.abs(b._q_human[i] - q).max() <= b.human_noise + 1e-9)  # same noise, or clipped at a limit
        assert facing(b.itch_s[i], b.itch_theta[i], b._q_human[i]) > 0 or facing(b.itch_s[i], b.itch_theta[i]) > 0
    # the human holds still there: servo targets where its joints are
    assert np.allclose(b.ctrl[:, b.h_act], b._q_human)
    a.close()
    b.close()
