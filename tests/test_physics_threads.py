"""Batched physics (`hrirobust.envs.physics`): the batch steps every env as a loop of `mj_step`
would, bit for bit, at any thread count; contact sensors give `mj_contactForce`'s forces."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from helpers import one_line_error

from hrirobust.core.errors import UsageError
from hrirobust.envs.assistive.core import ASSETS
from hrirobust.envs.assistive.feeding import FeedingVecEnv
from hrirobust.envs.assistive.itch import ItchScratchingVecEnv, place_tool
from hrirobust.envs.physics import (
    ENV_VAR,
    BatchStepper,
    ContactSensors,
    contact_forces,
    physics_threads,
)
from hrirobust.envs.reacher import ReacherVecEnv


def _run(env, actions):
    obs, _ = env.reset(seed=3)
    out = [obs if not isinstance(obs, dict) else obs["robot"]]
    for a in actions:
        obs, rew, *_ = env.step(a)
        out.append(obs if not isinstance(obs, dict) else obs["robot"])
        out.append(rew)
    env.close()
    return out


def test_reacher_threads_change_nothing():
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (7, 2)) for _ in range(60)]  # crosses an autoreset at step 50
    one = _run(ReacherVecEnv(7, physics_threads=1), acts)
    three = _run(ReacherVecEnv(7, physics_threads=3), acts)
    assert all(np.array_equal(a, b) for a, b in zip(one, three))


def test_assistive_threads_change_nothing():
    rng = np.random.default_rng(1)
    acts = [{"robot": rng.uniform(-1, 1, (3, 7)), "human": rng.uniform(-1, 1, (3, 3))} for _ in range(5)]
    one = _run(FeedingVecEnv(3, physics_threads=1), acts)
    two = _run(FeedingVecEnv(3, physics_threads=2), acts)
    assert all(np.array_equal(a, b) for a, b in zip(one, two))


def test_thread_count_resolution(monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert physics_threads(None, 16) == 1
    assert physics_threads(4, 2) == 2  # never more threads than envs
    monkeypatch.setenv(ENV_VAR, "2")
    assert physics_threads(None, 16) == 2
    monkeypatch.setenv(ENV_VAR, "two")
    with pytest.raises(UsageError, match=ENV_VAR):
        physics_threads(None, 16)
    with pytest.raises(UsageError, match="at least 1"):
        physics_threads(0, 16)


def test_bad_thread_env_var_is_a_usage_error(cli, monkeypatch, tmp_path):
    monkeypatch.setenv(ENV_VAR, "many")
    code, _, err = cli("policy-train", "--env", "hrirobust/Reacher-v0", "--steps", "64", "--num-envs", "2",
                       "--out", tmp_path / "p")
    one_line_error(code, err, ENV_VAR)
    assert not (tmp_path / "p").exists()


_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def _loop_copies(env):
    """One MjData per env of the scene as authored (no contact sensors), in the env's state."""
    m = mujoco.MjModel.from_xml_path(str(ASSETS / env.scene))
    state = np.zeros(mujoco.mj_stateSize(m, _STATE))
    out = []
    for i in range(env.num_envs):
        mujoco.mj_getState(env.model, env.datas[i], state, _STATE)
        d = mujoco.MjData(m)
        mujoco.mj_setState(m, d, state, _STATE)
        out.append(d)
    return m, out


def _itch_pressed(threads):
    env = ItchScratchingVecEnv(3, itch_s=0.75, itch_theta=0.0, physics_threads=threads)
    env.reset(seed=0)
    for row, depth in enumerate((0.004, 0.012, 0.02)):  # tool tip into the forearm
        place_tool(env, row, depth)
    return env


@pytest.mark.parametrize("task,threads", [("itch", 1), ("itch", 2), ("feeding", 2)])
def test_batch_steps_as_an_mj_step_loop_with_contacts(task, threads):
    """The batch (with its contact sensors) against one MjData per env and mj_step, from the same
    states with the same controls: trajectories bit-identical, contact forces mj_contactForce's."""
    env = _itch_pressed(threads) if task == "itch" else FeedingVecEnv(3, physics_threads=threads)
    if task == "feeding":
        env.reset(seed=0)  # food resting in the spoon: contacts from the start
    m, loop = _loop_copies(env)
    physics, rng = env._stepper, np.random.default_rng(0)
    everything = np.ones(m.ngeom, dtype=bool)
    pairs = {"robot_human": (env.geom_is_robot, env.geom_is_human)}
    if task == "itch":
        pairs.update(tool=(env.geom_is_tool, everything), tool_arm=(env.geom_is_tool, env.geom_is_arm),
                     robot_nonarm=(env.geom_is_robot, env.geom_is_nonarm))
    else:
        pairs.update(spoon_human=(env.geom_is_tool, env.geom_is_human))
    touched = 0.0
    for _ in range(6):
        ctrl = physics.view("ctrl") + rng.uniform(-0.02, 0.02, (env.num_envs, m.nu))
        physics.step(ctrl, env.substeps)
        for d, c in zip(loop, ctrl):
            d.ctrl[:] = c
            mujoco.mj_step(m, d, nstep=env.substeps)
        for name in ("qpos", "qvel", "qacc_warmstart"):
            assert np.array_equal(physics.view(name), np.stack([getattr(d, name) for d in loop])), name
        assert np.array_equal(physics.view("xpos"), np.stack([d.xpos for d in loop]))  # one sub-step behind, as mj_step
        got = env.contact_sensors.read(physics)
        for name, (a, b) in pairs.items():
            want = [contact_forces(m, d, a, b) for d in loop]
            np.testing.assert_allclose(got[name].total, [f.sum() for f, _, _ in want], rtol=1e-12, atol=1e-12)
            assert list(got[name].count) == [len(f) for f, _, _ in want]
            touched += got[name].total.sum()
        assert (physics.view("ncon") > 0).any()  # the tool in the arm, the food in the spoon
    assert touched > 0 or task == "feeding"  # the itch comparison saw contact forces
    env.close()


def test_contact_sensor_overflow_is_read_exactly():
    """More contacts than sensor slots: the surplus envs are read from their MjData."""
    scene = ContactSensors({"spoon": ("body:tool", None)}, slots=1)
    spec = mujoco.MjSpec.from_file(str(ASSETS / "scene_feeding.xml"))
    scene.add_to(spec)
    env = FeedingVecEnv(2)
    env.reset(seed=0)
    physics = BatchStepper(spec.compile(), 2)
    for i in range(2):
        physics.datas[i].qpos[:] = env.datas[i].qpos
    physics.sync()
    physics.step(np.tile(env.datas[0].ctrl, (2, 1)), 10)
    got = scene.read(physics)["spoon"]
    tool = physics.model.geom_bodyid == physics.model.body("tool").id
    for i in range(2):
        f, p, _ = contact_forces(physics.model, physics.datas[i], tool, np.ones(physics.model.ngeom, dtype=bool))
        assert got.count[i] == len(f) > 1  # the food in the bowl
        assert np.array_equal(got.force[i, :len(f)], f) and np.array_equal(got.pos[i, :len(f)], p)
        assert got.valid[i].sum() == len(f) and got.total[i] == pytest.approx(f.sum(), rel=1e-12)


def test_datas_are_copies_written_back():
    """datas[i] is env i's MjData: changes reach the batch at its next call, or at sync()."""
    m = mujoco.MjModel.from_xml_path(str(ASSETS / "scene_itch.xml"))
    physics = BatchStepper(m, 2)
    key = m.key("home").id
    for d in physics.datas:
        mujoco.mj_resetDataKeyframe(m, d, key)
    physics.sync()
    d = physics.datas[1]
    d.qpos[0] += 0.1
    mujoco.mj_forward(m, d)
    assert physics.qpos[1, 0] == d.qpos[0] and physics.qpos[0, 0] != d.qpos[0]  # state views see it
    physics.sync()
    assert np.array_equal(physics.view("xpos")[1], d.xpos)  # and derived fields after sync()
    ref = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, ref, key)
    ref.qpos[0] += 0.1
    physics.step(physics.view("ctrl").copy(), 3)
    ref.ctrl[:] = physics.view("ctrl")[1]
    mujoco.mj_step(m, ref, nstep=3)
    assert np.array_equal(physics.datas[1].qpos, ref.qpos)  # indexed again after the step: its new state
    assert len(physics.datas) == 2 and [x.time for x in physics.datas] == [ref.time] * 2


def test_bench_sets_the_vector_env_beside_raw_mujoco(monkeypatch):
    import hrirobust.bench.envs as bench

    monkeypatch.setattr(bench, "REPEATS", 1)
    got = bench._vector_and_raw("hrirobust/Feeding-v0", 2, 2, np.random.default_rng(0), 1, loop=True)
    assert set(got) == {"vector", "raw", "raw_loop"} and min(got.values()) > 0


def test_itch_contact_sensors_match_the_task_geom_groups():
    env = ItchScratchingVecEnv(1)
    m = env.model
    collide = (m.geom_contype > 0) | (m.geom_conaffinity > 0)

    def sides(pair, k):  # geoms matched by side k of a pair's sensors
        return np.any([ContactSensors._mask(m, s[k]) for s in env.contact_sensors.pairs[pair]], axis=0) & collide

    assert np.array_equal(sides("robot_nonarm", 1), env.geom_is_nonarm)
    assert np.array_equal(sides("robot_human", 0), env.geom_is_robot)
    assert np.array_equal(sides("robot_human", 1), env.geom_is_human)
    assert np.array_equal(sides("tool_arm", 1), env.geom_is_arm)
    assert np.array_equal(sides("tool", 0), env.geom_is_tool)


def test_sync_of_envs_touched_out_of_order():
    """Envs changed in any order (feeding parks food of row 5, then of row 0) sync in one call."""
    m = mujoco.MjModel.from_xml_path(str(ASSETS / "scene_itch.xml"))
    physics = BatchStepper(m, 6)
    for i in (5, 0, 3):
        d = physics.datas[i]
        d.qpos[0] += 0.01 * (i + 1)
    physics.sync()
    for i in (5, 0, 3):
        ref = mujoco.MjData(m)
        mujoco.mj_setState(m, ref, np.asarray(physics.batch.state[i]), mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(m, ref)
        assert np.array_equal(physics.view("xpos")[i], ref.xpos)


def test_feeding_vector_env_runs_through_autoresets():
    from hrirobust.envs.assistive.feeding import FeedingVecEnv

    env = FeedingVecEnv(6, max_episode_steps=3)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(7):
        act = {a: rng.uniform(-1, 1, (6, env.act_dims[a])) for a in ("robot", "human")}
        obs, rew, term, trunc, info = env.step(act)
        assert np.isfinite(rew).all()
    env.close()


def test_collision_free_models_skip_collision_detection_bit_identically(monkeypatch):
    from hrirobust.envs import physics, reacher
    from hrirobust.envs.physics import never_collides, skip_collisions

    contact = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    fast = ReacherVecEnv(8)
    assert fast.model.opt.disableflags & contact  # no Reacher geom can touch another
    monkeypatch.setattr(reacher, "skip_collisions", lambda m: False)
    full = ReacherVecEnv(8)
    assert not full.model.opt.disableflags & contact
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (8, 2)) for _ in range(120)]  # over two episodes, joint limits and resets included
    for a, b in zip(_run(fast, acts), _run(full, acts), strict=True):
        np.testing.assert_array_equal(a, b)
    monkeypatch.undo()

    touching = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom type='plane' size='1 1 .1'/><body><freejoint/><geom size='.1'/></body>"
        "</worldbody></mujoco>")
    assert not never_collides(touching) and not skip_collisions(touching)
    assert not touching.opt.disableflags & contact
    assert physics.never_collides(mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom type='plane' size='1 1 .1' contype='0' conaffinity='0'/>"
        "<body><freejoint/><geom size='.1' contype='0' conaffinity='0'/></body></worldbody></mujoco>"))
