"""The assistive reacher as PALM uses it (thesis §5.4): a scripted human whose push the robot can
compensate while it holds them, and what PALM's window records as the human's action (the change
of their position; the push with `human_signal="action"`)."""

from __future__ import annotations

import numpy as np
import pytest

from hrirobust.envs.assistive.reacher2d import (
    PUSH,
    ROBOT_STEP,
    AssistiveReacherVecEnv,
    fingertip,
    inverse_kinematics,
    push_direction,
)


def _action_to(env, tip_goal):
    """The robot action whose joint step puts the fingertip at `tip_goal` (clipped to [-1, 1])."""
    dq = inverse_kinematics(tip_goal, env.q[:, 1]) - env.q
    dq[:, 0] = (dq[:, 0] + np.pi) % (2 * np.pi) - np.pi
    return np.clip(dq / ROBOT_STEP["hold"], -1, 1)


def _held(n=4, **kw):
    env = AssistiveReacherVecEnv(n, human_step=0.0, dynamics="hold", **kw)
    env.reset(seed=0)
    env.h[:] = fingertip(env.q) + 0.02  # in contact, with an offset
    return env


def test_a_robot_that_counters_the_push_holds_the_human_and_one_that_does_not_drifts():
    alpha, k = 0.7, 1.3
    still, counter = _held(alpha_h=alpha, k_h=k), _held(alpha_h=alpha, k_h=k)
    h0 = still.h.copy()
    for _ in range(10):
        _, _, _, _, info_s = still.step({"robot": np.zeros((4, 2)), "human": np.ones((4, 2))})
        a = _action_to(counter, fingertip(counter.q) - PUSH * counter.human_force())  # step against the push
        _, _, _, _, info_c = counter.step({"robot": a, "human": np.ones((4, 2))})
        assert info_s["contact"].all() and info_c["contact"].all()  # held: the offset to the tip is kept
        np.testing.assert_allclose(still.h - fingertip(still.q), 0.02)
    drift = still.h - h0
    np.testing.assert_allclose(drift, 10 * PUSH * k * push_direction(np.full(4, alpha)), atol=1e-9)
    assert np.linalg.norm(counter.h - h0, axis=1).max() < 1e-6  # compensated: the human stays put
    np.testing.assert_allclose(info_s["human_force"], k * push_direction(np.full(4, alpha)))


def test_the_scripted_human_does_not_walk_and_pushes_only_in_contact():
    env = AssistiveReacherVecEnv(3, human_step=0.0, dynamics="hold", alpha_h=0.2, k_h=1.0)
    assert env.scripted_human and not AssistiveReacherVecEnv(1).scripted_human
    env.reset(seed=1)
    env.h[:] = fingertip(env.q) + 0.5  # far from the tip
    h0 = env.h.copy()
    _, _, _, _, info = env.step({"robot": np.zeros((3, 2)), "human": np.ones((3, 2))})
    np.testing.assert_array_equal(env.h, h0)
    assert not info["contact"].any() and (info["human_force"] == 0).all() and (env.human_force() == 0).all()
    assert (info["reward_terms"]["reward_reach"] < 0).all()
    walker = AssistiveReacherVecEnv(1, human_step=0.01, dynamics="hold")
    walker.reset(seed=1)
    walker.h[:] = fingertip(walker.q) + 0.5
    h0 = walker.h.copy()
    walker.step({"robot": np.zeros((1, 2)), "human": np.array([[1.0, 0.0]])})
    np.testing.assert_allclose(walker.h - h0, [[0.01, 0.0]])


@pytest.mark.parametrize("counter", [True, False])
def test_a_controller_that_knows_the_target_carries_the_human_there(counter):
    """A scripted IK controller: reach the human, then carry them towards the target (minus the
    push when `counter`); both beat a random robot by far (the task is solvable in 40 steps)."""
    n = 64
    env = AssistiveReacherVecEnv(n, human_step=0.0, dynamics="hold")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    rand = AssistiveReacherVecEnv(n, human_step=0.0, dynamics="hold")
    rand.reset(seed=0)
    ret, ret_rand = np.zeros(n), np.zeros(n)
    for _ in range(40):
        tip = fingertip(env.q)
        c = env._contact(tip)
        dx = np.where(c[:, None], env.target + (tip - env.h), env.h) - tip
        dx *= np.minimum(1.0, 0.12 / np.maximum(np.linalg.norm(dx, axis=1, keepdims=True), 1e-9))
        if counter:
            dx -= c[:, None] * PUSH * env.human_force()
        _, r, _, _, info = env.step({"robot": _action_to(env, tip + dx), "human": np.zeros((n, 2))})
        _, r2, _, _, info2 = rand.step({"robot": rng.uniform(-1, 1, (n, 2)), "human": np.zeros((n, 2))})
        ret, ret_rand = ret + r, ret_rand + r2
    assert info["success"].mean() > 0.6 and info2["success"].mean() < 0.1
    assert ret.mean() > ret_rand.mean() + 10


def test_palm_window_records_the_human_displacement_as_the_human_action():
    """Thesis §5.3: the human's action is the change of their pose, never the push itself."""
    from hrirobust.palm.history import HistoryVecEnv

    env = HistoryVecEnv(AssistiveReacherVecEnv(8, human_step=0.0, dynamics="hold", alpha_h=-1.0, k_h=0.8), window=4)
    assert env.human_signal == "pose" and env.layout.human_act_dim == 2
    env.reset(seed=0)
    base, L, rng = env.env, env.layout, np.random.default_rng(0)
    held = 0
    for _ in range(39):  # one episode (40 steps) less its last, whose window restarts
        h0 = base.h.copy()
        a = {"robot": rng.uniform(-1, 1, (8, 2)), "human": rng.uniform(-1, 1, (8, 2))}
        obs, _, _, trunc, info = env.step(a)
        assert not trunc.any()
        w = L.unflatten(obs["robot"])
        np.testing.assert_allclose(w[:, -2, L.obs_dim:L.obs_dim + 2], (base.h - h0) / base.human_pose_scale)
        np.testing.assert_allclose(info["human_pose_change"], base.h - h0)
        pushed = (info["human_force"] != 0).any(1)
        held += int(pushed.sum())
        assert not np.isclose(w[pushed, -2, L.obs_dim:L.obs_dim + 2], info["human_force"][pushed]).all(axis=1).any()
    assert held > 0  # some rows were held, so the push moved them


def test_palm_window_records_the_push_with_human_signal_action():
    from hrirobust.palm.history import HistoryVecEnv

    env = HistoryVecEnv(AssistiveReacherVecEnv(2, human_step=0.0, dynamics="hold", alpha_h=-1.0, k_h=0.8), window=4,
                        human_signal="action")
    env.reset(seed=0)
    base = env.env
    base.h[:] = fingertip(base.q)
    expected = base.human_force()
    obs, _, _, _, _ = env.step({"robot": np.zeros((2, 2)), "human": np.full((2, 2), 0.3)})
    L = env.layout
    w = L.unflatten(obs["robot"])
    np.testing.assert_allclose(w[:, -2, L.obs_dim:L.obs_dim + 2], expected)  # not the 0.3 the policy sent
    np.testing.assert_allclose(expected, 0.8 * push_direction(np.full(2, -1.0)))


def test_carry_dynamics_keep_the_first_version_and_lose_contact():
    """The default (RIGID's): the human rides the fingertip plus the push relative to it, so even a
    still robot loses the human within a few steps; no reach term; a bad name is a usage error."""
    from hrirobust.core.errors import UsageError

    env = AssistiveReacherVecEnv(1, alpha_h=0.5, k_h=1.5)
    assert env.dynamics == "carry" and env.weights["reach"] == 0.0
    env.reset(seed=0)
    env.h[:] = fingertip(env.q)
    contact = []
    for _ in range(4):
        _, _, _, _, info = env.step({"robot": np.zeros((1, 2)), "human": np.zeros((1, 2))})
        contact.append(bool(info["contact"][0]))
        assert info["reward_terms"]["reward_reach"][0] == 0.0
    assert contact[0] and not contact[-1]
    with pytest.raises(UsageError, match="dynamics"):
        AssistiveReacherVecEnv(1, dynamics="glue")
